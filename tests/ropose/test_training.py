"""The shared training loop's checkpoint format: one format for every kind, another kind refused by name."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from ropose.errors import RoposeError
from ropose.runtime import save_state
from ropose.training import EpochResult, load_checkpoint, save_checkpoint, summary_line


def test_a_checkpoint_of_another_kind_is_refused(tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "a.pt", torch.nn.Linear(2, 1), None, 0, "pose", {"width": 2})
    assert load_checkpoint(tmp_path / "a.pt", "pose")["model_config"] == {"width": 2}
    with pytest.raises(RoposeError, match=r"a\.pt: a pose checkpoint, not a detector one"):
        load_checkpoint(tmp_path / "a.pt", "detector")


def test_a_detector_checkpoint_of_the_older_format_still_loads(tmp_path: Path) -> None:
    save_state(tmp_path / "old.pt", {"model": {}, "epoch": 3, "detector_config": {"family": "fcos_resnet18"}})
    state = load_checkpoint(tmp_path / "old.pt", "detector")
    assert state["model_config"] == {"family": "fcos_resnet18"} and state["kind"] == "detector"
    with pytest.raises(RoposeError, match="model_config"):
        load_checkpoint(tmp_path / "old.pt", "pose")


def test_the_epoch_summary_names_the_score_and_the_best() -> None:
    e = EpochResult(2, 0.5, {}, {"pck_0.2": 0.61}, 1e-3, 12.0, 40.0)
    line = summary_line(e, 20, "pck_0.2", best=True)
    assert line.startswith("epoch 3/20: loss 0.5, val pck_0.2 0.6100 (best)") and "40.0 img/s" in line
