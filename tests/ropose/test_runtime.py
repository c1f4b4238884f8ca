"""Checkpoint files: atomic, and the same state gives the same bytes wherever it is written (DVC hashes
bytes; train_pose depends on the detector's backbone.pt)."""

from __future__ import annotations

from pathlib import Path

import torch

from ropose.runtime import save_state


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
