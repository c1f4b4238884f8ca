"""Errors that name what is wrong: the file, and the field inside it."""

from __future__ import annotations

from pathlib import Path


class RoposeError(Exception):
    """Base of every error ropose raises on purpose (the CLI prints these as one line)."""


class DataError(RoposeError):
    """A file on disk is missing, unreadable or does not match its schema."""

    def __init__(self, path: Path | str, message: str | None = None, field: str | None = None) -> None:
        if message is None:  # rebuilt from one string: torch re-raises a DataLoader worker's error as type(text)
            path, message = _from_worker(str(path))
        self.path = Path(path)
        self.field = field
        self.message = message
        where = f"{self.path}" + (f": field '{field}'" if field else "")
        super().__init__(f"{where}: {message}")

    def __reduce__(self) -> tuple[type[DataError], tuple[Path, str, str | None]]:
        # rebuilt from its parts: a DataLoader worker pickles the error to the main process
        return (type(self), (self.path, self.message, self.field))


def _from_worker(text: str) -> tuple[str, str]:
    """(path, message) from a worker's formatted traceback, whose last line is ``ropose.errors.DataError: PATH: ...``
    (the path and the rest are kept together as the message's first part)."""
    last = text.strip().splitlines()[-1] if text.strip() else text
    prefix = f"{__name__}.DataError: "
    last = last[len(prefix):] if last.startswith(prefix) else last
    path, _, rest = last.partition(": ")
    return path, rest or "error in a data loader worker"


class ConfigError(RoposeError):
    """A configuration value is invalid; the message names the key."""
