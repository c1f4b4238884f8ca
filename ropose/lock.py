"""A lock on an output folder, so two runs never write into one: a lock file names its owner (PID, host); it is
refused while the owner lives and taken over when the owner is gone (a run killed with SIGKILL).

On the owner's host, liveness is its PID and that process's start time (a PID the system gave to another
process since is not the owner). A run on another host (a folder on a shared disk) cannot be asked, so the
owner touches its lock file every HEARTBEAT_S: a foreign lock untouched for STALE_S is a dead run's.

The lock file appears whole (written beside it, then hard-linked into place, which fails if one exists), and a
dead owner's lock is taken over by renaming it aside and checking it was the one judged dead, so two runs that
both find a dead lock never both hold the folder."""

from __future__ import annotations

import contextlib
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


def _started(pid: int) -> str | None:
    """A process's start time in clock ticks since boot (Linux /proc), or None where it cannot be read."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def _alive(owner: dict[str, Any], path: Path) -> bool:
    """Whether the lock's owner still runs: its PID (and start time) on this host, its heartbeat (the file's
    mtime) on another."""
    if owner.get("host") != socket.gethostname():
        try:
            return time.time() - path.stat().st_mtime < STALE_S
        except OSError:
            return False
    try:
        pid = int(owner.get("pid", -1))
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, OverflowError):
        return True
    started = owner.get("started")
    return started is None or _started(pid) in (None, started)  # the PID reused by another process: gone


def _create(path: Path, me: dict[str, Any]) -> bool:
    """Create the lock file whole, only if none exists; whether it was created."""
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_text(json.dumps(me), encoding="utf-8")
    try:
        os.link(tmp, path)
        return True
    except FileExistsError:
        return False
    finally:
        tmp.unlink(missing_ok=True)


def _take_over(path: Path, dead: dict[str, Any] | None) -> None:
    """Remove the lock judged dead: renamed aside first, so only one run removes it; one that is not the lock
    judged (another run took the folder meanwhile) is put back."""
    aside = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.stale")
    try:
        os.rename(path, aside)
    except FileNotFoundError:
        return  # another run removed it first
    if _owner(aside) != dead:
        with contextlib.suppress(FileExistsError):
            os.link(aside, path)  # a live run's fresh lock: back where it was
    aside.unlink(missing_ok=True)


@contextmanager
def folder_lock(folder: Path, what: str) -> Iterator[None]:
    """Hold ``folder`` for ``what`` (e.g. "sim") until the block ends."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_FILE
    me = {"pid": os.getpid(), "host": socket.gethostname(), "what": what, "started": _started(os.getpid())}
    for _ in range(3):
        if _create(path, me):
            break
        owner = _owner(path)
        mine = owner is not None and (owner.get("host"), owner.get("pid")) == (me["host"], me["pid"])
        if owner is not None and _alive(owner, path) and not mine:
            raise FolderLocked(f"{folder}: in use by {owner.get('what', 'another run')} (pid {owner.get('pid')} "
                               f"on {owner.get('host')}); wait for it to end, or remove {path} if it is "
                               "gone") from None
        _take_over(path, owner)  # its owner is gone: take the folder over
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
