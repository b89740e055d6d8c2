"""Library functions behind the CLI commands (each returns data or writes files; no printing)."""
