"""A lock on an output folder, so two runs never write into one: a lock file names its owner (PID, host); it is
refused while the owner lives and taken over when the owner is gone (a run killed with SIGKILL).

On the owner's host, liveness is its PID. A run on another host (a folder on a shared disk) cannot be asked,
so the owner touches its lock file every HEARTBEAT_S: a foreign lock untouched for STALE_S is a dead run's."""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ropose.errors import RoposeError

LOCK_FILE = ".ropose.lock"
HEARTBEAT_S = 30.0
STALE_S = 300.0  # ten missed heartbeats: a paused or slow disk is not a dead run


class FolderLocked(RoposeError):
    """Another live run holds the folder."""


def _owner(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None  # half-written or unreadable: its writer died between create and write
    return data if isinstance(data, dict) else None


def _alive(owner: dict[str, Any], path: Path) -> bool:
    """Whether the lock's owner still runs: its PID on this host, its heartbeat (the file's mtime) on another."""
    if owner.get("host") != socket.gethostname():
        try:
            return time.time() - path.stat().st_mtime < STALE_S
        except OSError:
            return False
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
            if owner is not None and _alive(owner, path) and owner.get("pid") != os.getpid():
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
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeat, args=(path, me, stop), daemon=True, name="ropose-lock-heartbeat")
    beat.start()
    try:
        yield
    finally:
        stop.set()
        beat.join()
        if _owner(path) == me:
            path.unlink(missing_ok=True)


def _heartbeat(path: Path, me: dict[str, Any], stop: threading.Event) -> None:
    """Touch the lock while it is ours, so runs on other hosts see this one alive."""
    while not stop.wait(HEARTBEAT_S):
        if _owner(path) != me:
            return
        try:
            os.utime(path)
        except OSError:
            return
