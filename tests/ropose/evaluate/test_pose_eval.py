"""PCK split by the reference length: the bins partition the counted instances, shortest first; OKS ground truth."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ropose.evaluate.pose import left_right, pck_by_reference, true_poses
from ropose.metrics.keypoints import KeypointErrors
from ropose.skeleton import ARM_7
from ropose.structures import Category, InstanceLabel, KeypointLabel, Visibility


def test_bins_partition_the_instances_and_show_the_short_references() -> None:
    ref = np.array([2.0, 4.0, 10.0, 20.0, 40.0, 80.0, 0.0, 30.0])
    # every joint 3 px off: within 0.2 x ref only where ref >= 15; instance 6 has no reference
    dist = np.full((8, 3), 3.0)
    dist[7] = np.nan  # no joint counts
    rows = pck_by_reference(KeypointErrors(dist, ref), alphas=(0.2,), bins=2)
    assert [r["instances"] for r in rows] == [3, 3]  # ref 2, 4, 10 | 20, 40, 80
    assert rows[0]["pck_0.2"] == 0.0 and rows[1]["pck_0.2"] == 1.0
    assert rows[0]["ref_min_px"] == 2.0 and rows[1]["ref_max_px"] == 80.0
    assert rows[0]["px_median"] == 3.0
    assert pck_by_reference(KeypointErrors(np.full((2, 3), np.nan), np.ones(2))) == []


def test_a_wholly_hidden_instance_gets_its_box_area_as_oks_scale() -> None:
    # clutter pasted over the whole robot: its mask has no pixel, its joints are occluded but in the image
    names = ARM_7.keypoints
    kps = [KeypointLabel(name=n, u=20.0 + 5 * i, v=30.0 + 4 * i, visibility=Visibility.OCCLUDED)
           for i, n in enumerate(names)]
    hidden = InstanceLabel(instance_id=1, category=Category.ROBOT, model="ur10", skeleton="arm7", box=None,
                           keypoints=kps)
    frame = SimpleNamespace(label=SimpleNamespace(instances=[hidden]), mask=lambda: np.zeros((120, 160), np.uint8))
    reader = SimpleNamespace(cameras=["cam0"], indices=lambda camera: [0], frame=lambda camera, index: frame,
                             metadata=SimpleNamespace(cameras={"cam0": SimpleNamespace(width=160, height=120)}))
    (truth,) = true_poses([reader], "robot", min_visible=1).values()  # type: ignore[list-item]
    pose = truth.poses[0]
    assert not pose.ignore and pose.area == (pose.box[2] - pose.box[0]) * (pose.box[3] - pose.box[1]) > 0


def test_left_right_tells_a_collapsed_pair_from_a_swapped_one() -> None:
    gt = np.array([[[0.0, 0.0], [10.0, 0.0], [5.0, 20.0]]] * 4)  # joints: right, left, a middle one
    valid = np.ones((4, 3), dtype=bool)
    pred = gt.copy()
    pred[1, 1] = pred[1, 0] + 1.0  # both on the right joint's spot
    pred[2, [0, 1]] = gt[2, [1, 0]]  # swapped
    valid[3, 1] = False  # the pair not both labelled: not counted
    out = left_right(pred, gt, valid, [(0, 1)], ["right_hand", "left_hand", "chest"])
    assert out["lr.hand.collapsed"] == pytest.approx(1 / 3, abs=1e-5) and out["lr.hand.swapped"] == 0.5
    assert out["lr.collapsed"] == out["lr.hand.collapsed"] and out["lr.swapped"] == out["lr.hand.swapped"]
    assert left_right(gt, gt, valid, [(0, 1)], ["right_hand", "left_hand", "chest"])["lr.collapsed"] == 0.0
