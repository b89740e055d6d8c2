"""Deployment planning: accuracy maps of an anchor layout and anchor placement (docs/planning.md)."""
