"""train_pose's starting weights: resolved from the repository root, hashed into the resume fingerprint,
and a missing file is a clear error naming it."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from ropose.errors import DataError
from ropose.pose.config import PoseModelConfig
from stages.train_pose import _start_weights


def test_no_start_weights() -> None:
    cfg, digest = _start_weights(PoseModelConfig(), Path("/nowhere"))
    assert cfg.pretrained_weights is None and digest == ""


def test_relative_path_from_root_and_content_hash(tmp_path: Path) -> None:
    (tmp_path / "models").mkdir()
    weights = tmp_path / "models" / "backbone.pt"
    torch.save({"w": torch.zeros(2)}, weights)
    cfg, first = _start_weights(PoseModelConfig(pretrained_weights="models/backbone.pt"), tmp_path)
    assert cfg.pretrained_weights == str(weights)
    torch.save({"w": torch.ones(2)}, weights)  # a retrained detector: same path, other weights
    _, second = _start_weights(PoseModelConfig(pretrained_weights="models/backbone.pt"), tmp_path)
    assert first and second and first != second


def test_missing_start_weights_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(DataError, match=r"backbone\.pt"):
        _start_weights(PoseModelConfig(pretrained_weights="models/detector/backbone.pt"), tmp_path)
