"""A lock on an output folder, so two runs never write into one: a lock file names its owner (PID, host); it is
refused while the owner lives and taken over when the owner is gone (a run killed with SIGKILL)."""

from __future__ import annotations

import json
import os
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ropose.errors import RoposeError

LOCK_FILE = ".ropose.lock"


class FolderLocked(RoposeError):
    """Another live run holds the folder."""


def _owner(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None  # half-written or unreadable: its writer died between create and write
    return data if isinstance(data, dict) else None


def _alive(owner: dict[str, Any]) -> bool:
    """Whether the lock's owner still runs; an owner on another host cannot be checked, so it counts as alive."""
    if owner.get("host") != socket.gethostname():
        return True
    try:
        os.kill(int(owner.get("pid", -1)), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, OverflowError):
        return True
    return True


@contextmanager
def folder_lock(folder: Path, what: str) -> Iterator[None]:
    """Hold ``folder`` for ``what`` (e.g. "sim") until the block ends."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    me = {"pid": os.getpid(), "host": socket.gethostname(), "what": what}
    for _ in range(3):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            owner = _owner(path)
            if owner is not None and _alive(owner) and owner.get("pid") != os.getpid():
                raise FolderLocked(f"{folder}: in use by {owner.get('what', 'another run')} (pid {owner.get('pid')} "
                                   f"on {owner.get('host')}); wait for it to end, or remove {path} if it is "
                                   "gone") from None
            path.unlink(missing_ok=True)  # its owner is gone: take the folder over
            continue
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(me, fh)
        break
    else:
        raise FolderLocked(f"{folder}: could not take {path} (another run keeps taking it)")
    try:
        yield
    finally:
        if _owner(path) == me:
            path.unlink(missing_ok=True)
