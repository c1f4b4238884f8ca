"""Instances: arrays of one image's findings, converting to and from the pydantic label types."""

from __future__ import annotations

import numpy as np
import pytest

from ropose.instances import Instances
from ropose.structures import Box, Category, Detection, InstanceLabel, KeypointLabel, Visibility


def _dets() -> list[Detection]:
    return [Detection(box=Box(x0=1, y0=2, x1=30, y1=40), category=Category.ROBOT, score=0.9),
            Detection(box=Box(x0=5, y0=5, x1=9, y1=20), category=Category.PERSON, score=0.4)]


def test_detections_round_trip_and_select_by_category() -> None:
    inst = Instances.from_detections(_dets())
    assert len(inst) == 2 and inst.boxes.shape == (2, 4)
    assert inst.to_detections() == _dets()
    robots = inst.of(Category.ROBOT)
    assert len(robots) == 1 and robots.scores[0] == 0.9 and robots.categories[0] == "robot"
    assert len(inst[inst.scores > 0.5]) == 1 and len(inst[1]) == 1


def test_labels_give_boxes_keypoints_and_ids() -> None:
    kps = [KeypointLabel(name=f"J{i}", u=float(i), v=2.0 * i,
                         visibility=Visibility.VISIBLE if i else Visibility.OUTSIDE) for i in range(3)]
    label = InstanceLabel(instance_id=4, category=Category.ROBOT, model="ur10", skeleton="arm7",
                          box=Box(x0=0, y0=0, x1=10, y1=10), keypoints=kps)
    hidden = label.model_copy(update={"box": None, "instance_id": 5})
    inst = Instances.from_labels([label, hidden])
    assert len(inst) == 1 and inst.track_ids.tolist() == [4]  # type: ignore[union-attr]
    assert inst.keypoints.shape == (1, 3, 3) and inst.keypoints[0, :, 2].tolist() == [0, 1, 1]  # type: ignore[union-attr]
    assert inst.to_json()[0]["keypoints"][2] == [2.0, 4.0, 1.0]


def test_cat_keeps_keypoints_only_where_every_part_has_them() -> None:
    a = Instances.from_detections(_dets()).with_keypoints(np.zeros((2, 7, 3)))
    b = Instances.from_detections(_dets()[:1])
    assert Instances.cat([a, a]).keypoints.shape == (4, 7, 3)  # type: ignore[union-attr]
    assert Instances.cat([a, b]).keypoints is None and len(Instances.cat([a, b])) == 3
    assert len(Instances.cat([])) == 0


def test_inconsistent_arrays_are_refused() -> None:
    with pytest.raises(ValueError, match="scores"):
        Instances(np.zeros((2, 4)), np.zeros(3), np.array(["robot", "robot"]))
    with pytest.raises(ValueError, match="keypoints"):
        Instances(np.zeros((2, 4)), np.zeros(2), np.array(["robot", "robot"]), keypoints=np.zeros((2, 7)))
    with pytest.raises(ValueError, match="non-finite"):
        Instances(np.full((1, 4), np.nan), np.zeros(1), np.array(["robot"]))
