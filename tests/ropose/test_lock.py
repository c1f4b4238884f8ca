"""Two runs never write into one folder: a live owner's lock is refused by name, a dead owner's taken over."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ropose import lock
from ropose.lock import LOCK_FILE, FolderLocked, folder_lock
from ropose.sim.recorder import generate
from tests.helpers import small_sim_config


def _lock(folder: Path, pid: int, host: str | None = None) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / LOCK_FILE).write_text(json.dumps({"pid": pid, "host": host or socket.gethostname(), "what": "sim"}))


def test_a_folder_held_by_a_live_run_is_refused_naming_it(tmp_path: Path) -> None:
    owner = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        _lock(tmp_path / "out", owner.pid)
        with pytest.raises(FolderLocked, match=rf"out: in use by sim \(pid {owner.pid} on "):
            generate(small_sim_config(splits={"train": 1}, sequences={"count": 0}), tmp_path / "out")
        assert not (tmp_path / "out" / "train").exists()  # nothing was written
    finally:
        owner.kill()
        owner.wait()


def test_a_dead_runs_lock_is_taken_over_and_released(tmp_path: Path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    _lock(tmp_path / "out", dead.pid)
    generate(small_sim_config(splits={"train": 1}, sequences={"count": 0}), tmp_path / "out")
    assert (tmp_path / "out/train/manifest.json").is_file() and not (tmp_path / "out" / LOCK_FILE).exists()


def test_a_lock_of_another_host_is_refused_while_its_heartbeat_is_fresh(tmp_path: Path) -> None:
    _lock(tmp_path, 1, host="elsewhere")
    with pytest.raises(FolderLocked, match="on elsewhere"), folder_lock(tmp_path, "composite"):
        pass
    old = time.time() - lock.STALE_S - 1  # its owner stopped touching it: that run is gone
    os.utime(tmp_path / LOCK_FILE, (old, old))
    with folder_lock(tmp_path, "composite"):
        assert json.loads((tmp_path / LOCK_FILE).read_text())["host"] == socket.gethostname()


def test_the_owner_keeps_its_lock_fresh(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(lock, "HEARTBEAT_S", 0.05)
    with folder_lock(tmp_path, "sim"):
        old = time.time() - 1000
        os.utime(tmp_path / LOCK_FILE, (old, old))
        deadline = time.time() + 10
        while (tmp_path / LOCK_FILE).stat().st_mtime < time.time() - 100 and time.time() < deadline:
            time.sleep(0.05)
        assert (tmp_path / LOCK_FILE).stat().st_mtime > time.time() - 100  # touched again by the heartbeat
    assert not (tmp_path / LOCK_FILE).exists()


def test_a_split_rewritten_by_another_run_is_not_marked_complete(tmp_path: Path) -> None:
    from ropose.dataset import SplitWriter, open_split
    from ropose.errors import DataError

    generate(small_sim_config(splits={"train": 1}, sequences={"count": 0}), tmp_path / "a")
    meta = open_split(tmp_path / "a/train").metadata
    writer = SplitWriter(tmp_path / "a/train", meta.model_copy(update={"config_hash": "another-run"}))
    with pytest.raises(DataError, match=r"metadata\.json: field 'config_hash': the split was rewritten"):
        writer.write_manifest([])


def test_a_lock_whose_pid_now_names_another_process_is_taken_over(tmp_path: Path) -> None:
    # a live PID, but the lock says its process started at another time: the PID was given to another process
    owner = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        reused = {"pid": owner.pid, "host": socket.gethostname(), "what": "sim", "started": "1"}
        (tmp_path / LOCK_FILE).write_text(json.dumps(reused))
        with folder_lock(tmp_path, "composite"):
            assert json.loads((tmp_path / LOCK_FILE).read_text())["pid"] == os.getpid()
        live = {**reused, "started": lock._started(owner.pid)}  # the same PID with its real start time: alive
        (tmp_path / LOCK_FILE).write_text(json.dumps(live))
        with pytest.raises(FolderLocked, match=f"pid {owner.pid}"), folder_lock(tmp_path, "composite"):
            pass
    finally:
        owner.kill()
        owner.wait()


def test_a_take_over_never_removes_a_lock_another_run_made_meanwhile(tmp_path: Path) -> None:
    path = tmp_path / LOCK_FILE
    fresh = {"pid": os.getpid(), "host": socket.gethostname(), "what": "other run", "started": None}
    path.write_text(json.dumps(fresh))  # the dead lock was already replaced by a live run's
    lock._take_over(path, {"pid": 1, "host": "gone", "what": "sim"})
    assert json.loads(path.read_text()) == fresh and sorted(p.name for p in tmp_path.iterdir()) == [LOCK_FILE]
