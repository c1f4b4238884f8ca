"""Checkpoint files: atomic, and the same state gives the same bytes wherever it is written (DVC hashes
bytes; train_pose depends on the detector's backbone.pt). The CPU settings: bf16 and threads."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import torch

from ropose.runtime import auto_threads, bf16_supported, save_state


def test_same_state_gives_same_bytes_under_any_name(tmp_path: Path) -> None:
    state = {"conv1.weight": torch.arange(6.0).reshape(2, 3), "epoch": 3}
    save_state(tmp_path / "a" / "model.pt", state)
    save_state(tmp_path / "b" / "other.pt", {k: (v.clone() if torch.is_tensor(v) else v) for k, v in state.items()})
    assert (tmp_path / "a" / "model.pt").read_bytes() == (tmp_path / "b" / "other.pt").read_bytes()
    loaded = torch.load(tmp_path / "b" / "other.pt", weights_only=True)
    assert torch.equal(loaded["conv1.weight"], state["conv1.weight"]) and loaded["epoch"] == 3


def test_save_replaces_the_old_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "model.pt"
    save_state(path, {"w": torch.zeros(2)})
    save_state(path, {"w": torch.ones(2)})
    assert torch.equal(torch.load(path, weights_only=True)["w"], torch.ones(2))
    assert [p.name for p in tmp_path.iterdir()] == ["model.pt"]


def test_an_isa_cap_below_bf16_turns_bf16_off(monkeypatch: pytest.MonkeyPatch) -> None:
    cpu = torch.device("cpu")
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")
    assert not bf16_supported(cpu)
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "ALL")
    assert bf16_supported(cpu) == bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def test_auto_threads_counts_the_cores_this_process_may_use(monkeypatch: pytest.MonkeyPatch) -> None:
    assert 1 <= auto_threads() <= (os.cpu_count() or 1)
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)  # as `taskset -c 0` leaves it
    assert auto_threads() == 1
