"""Error types for user mistakes.

Every error a user can cause (a malformed scenario, a corrupt log, an unknown anchor id) is raised
as a :class:`ForktrackError` subclass carrying the file, the field path and the reason. The CLI
prints ``str(err)`` on one line and exits with status 2; it never shows a traceback for these.
"""

from __future__ import annotations

from pathlib import Path


class ForktrackError(Exception):
    """A user-facing error: ``<file>: <field>: <reason>`` (file and field optional)."""

    exit_code = 2

    def __init__(self, reason: str, *, file: str | Path | None = None, field: str | None = None):
        self.reason = reason
        self.file = str(file) if file is not None else None
        self.field = field
        super().__init__(self.message)

    @property
    def message(self) -> str:
        parts = [p for p in (self.file, self.field) if p]
        parts.append(self.reason)
        return ": ".join(parts)

    def __str__(self) -> str:
        return self.message


class ScenarioError(ForktrackError):
    """A scenario file (or built-in name) that cannot be read or does not validate."""


class RouteError(ForktrackError):
    """A route (DSL line or command log) that cannot be parsed or leaves the building."""


class DataError(ForktrackError):
    """A measurement log, data set or profile file that is missing, malformed or inconsistent."""


class ProfileError(DataError):
    """A channel profile that is unknown, unreadable or invalid."""


class ConfigError(ForktrackError):
    """A configuration file (e.g. ``--locator-config``) that cannot be read or does not validate."""
