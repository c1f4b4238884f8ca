"""Errors that name what is wrong: the file, and the field inside it."""

from __future__ import annotations

from pathlib import Path


class RoposeError(Exception):
    """Base of every error ropose raises on purpose (the CLI prints these as one line)."""


class DataError(RoposeError):
    """A file on disk is missing, unreadable or does not match its schema."""

    def __init__(self, path: Path | str, message: str, field: str | None = None) -> None:
        self.path = Path(path)
        self.field = field
        where = f"{self.path}" + (f": field '{field}'" if field else "")
        super().__init__(f"{where}: {message}")


class ConfigError(RoposeError):
    """A configuration value is invalid; the message names the key."""
