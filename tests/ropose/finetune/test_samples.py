"""Mined frames as a dataset split: the detector's loader reads their boxes, each label says where it came
from, nothing half-written stays behind."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ropose.dataset import open_split
from ropose.detect.config import DetectDataConfig
from ropose.detect.data import DetectionDataset
from ropose.finetune.mine import DETECTOR_RULE, MINED_RULE, MinedFrame, MinedInstance
from ropose.finetune.samples import _keypoints, write_mined
from ropose.structures import Box, Visibility

SKELETONS = {"robot": "arm7", "person": "humanoid15"}


def _frame(stream: str, index: int) -> MinedFrame:
    kp = np.stack([np.linspace(50, 90, 7), np.linspace(40, 70, 7), np.full(7, 0.9)], axis=1)
    kp[6, 2] = 0.2
    image = np.full((120, 160, 3), index, np.uint8)
    return MinedFrame(stream, f"cam0/{index:06d}", index, image, [
        MinedInstance("person", Box(x0=0, y0=0, x1=30, y1=100), DETECTOR_RULE, 0.7, 0, np.zeros((0, 3))),
        MinedInstance("robot", Box(x0=45, y0=35, x1=95, y1=75), MINED_RULE, 0.85, 6, kp)])


def test_the_detector_trains_on_what_was_written(tmp_path: Path) -> None:
    out = tmp_path / "mined"
    frames = [_frame("seq_0/cam0", 3), _frame("seq_1/cam0", 3), _frame("seq_1/cam0", 9)]
    assert write_mined(frames, out, "ur10", SKELETONS, 0.5, {"parent_model": "abc"}, "h1") == 3
    reader = open_split(out)
    assert len(reader) == 3 and not (tmp_path / "mined.partial").exists()
    labels = [f.label for f in reader]
    assert labels[0].provenance["source"] == "seq_0/cam0" and labels[0].provenance["parent_model"] == "abc"
    assert [i["rule"] for i in labels[0].provenance["instances"]] == [DETECTOR_RULE, MINED_RULE]
    robot = labels[0].instances_of("robot")[0]  # type: ignore[arg-type]
    assert [int(k.visibility) for k in robot.keypoints] == [2] * 6 + [0]  # the weak joint is not claimed
    dataset = DetectionDataset([reader], DetectDataConfig(), (96, 128), train=False, seed=0)
    boxes, classes = dataset.targets[0]
    assert np.allclose(boxes, [[0, 0, 30, 100], [45, 35, 95, 75]]) and classes.tolist() == [2, 1]


def test_rewriting_replaces_the_split_and_an_unknown_skeleton_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "mined"
    write_mined([_frame("a", 1), _frame("a", 2)], out, "ur10", SKELETONS, 0.5, {}, "h1")
    write_mined([_frame("b", 5)], out, "ur10", SKELETONS, 0.5, {}, "h2")
    assert len(open_split(out)) == 1
    with pytest.raises(ValueError, match="person"):
        write_mined([_frame("a", 1)], tmp_path / "other", "ur10", {"robot": "arm7"}, 0.5, {}, "h3")
    assert not (tmp_path / "other").exists()


def test_no_frames_write_an_empty_split(tmp_path: Path) -> None:
    write_mined([], tmp_path / "mined", "ur10", SKELETONS, 0.5, {}, "h0")
    assert len(open_split(tmp_path / "mined")) == 0


def test_a_joint_with_nan_coordinates_is_never_labelled_visible() -> None:
    kp = np.array([[10.0, 12.0, 0.9], [np.nan, 20.0, 0.95], [30.0, 32.0, 0.2]] + [[40.0, 42.0, 0.9]] * 4)
    inst = MinedInstance("robot", Box(x0=0, y0=0, x1=50, y1=50), MINED_RULE, 0.9, 5, kp)
    labels = _keypoints(inst, {"robot": "arm7"}, 0.5)
    assert [kp.visibility for kp in labels][:3] == [Visibility.VISIBLE, Visibility.OUTSIDE, Visibility.OUTSIDE]
    assert labels[1].u == 0.0 and all(np.isfinite([kp.u, kp.v]).all() for kp in labels)
