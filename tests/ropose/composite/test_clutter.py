"""Pasted clutter robots: occlusion flips covered keypoints, masks and boxes follow, instances are added."""

from __future__ import annotations

import numpy as np
import pytest

from ropose.composite.clutter import Cutout, Placement, cut_instance, paste
from ropose.structures import Box, Category, FrameLabel, InstanceLabel, KeypointLabel, Pose, Visibility


def _robot(instance_id: int, points: list[tuple[float, float]], box: Box | None) -> InstanceLabel:
    kps = [KeypointLabel(name=f"J{i}", u=u, v=v, visibility=Visibility.VISIBLE, world=[0, 0, 0], camera=[0, 0, 1])
           for i, (u, v) in enumerate(points)]
    return InstanceLabel(instance_id=instance_id, category=Category.ROBOT, model="ur10", skeleton="arm7", box=box,
                         keypoints=kps)


def _frame() -> tuple[np.ndarray, np.ndarray, FrameLabel]:
    """A 100x100 frame: a robot occupying the row band y 40..59, keypoints along it."""
    image = np.full((100, 100, 3), 30, np.uint8)
    mask = np.zeros((100, 100), np.uint8)
    mask[40:60, 10:90] = 1
    image[mask == 1] = (200, 10, 10)
    points = [(15.0 + 11 * i, 50.0) for i in range(7)]
    label = FrameLabel(frame=0, camera="cam0", image="rgb/000000.png", camera_pose=Pose.from_matrix(np.eye(4)),
                       instances=[_robot(1, points, Box.from_mask(mask == 1))])
    return image, mask, label


def _square_cut() -> Cutout:
    """An opaque 20x20 blue robot cut with keypoints on its diagonal."""
    inst = _robot(1, [(2.0 + 2.5 * i, 2.0 + 2.5 * i) for i in range(7)], Box(x0=0, y0=0, x1=20, y1=20))
    return Cutout(np.full((20, 20, 3), (10, 10, 220), np.uint8), np.ones((20, 20), np.float32), inst, "donor/cam0/3")


def test_front_paste_occludes_covered_keypoints() -> None:
    image, mask, label = _frame()
    out, out_mask, out_label = paste(image, mask, label, _square_cut(), Placement(1.0, 30.0, 35.0, front=True))
    target, pasted = out_label.instances
    vis = [k.visibility for k in target.keypoints]
    covered = [30 <= k.u < 50 for k in target.keypoints]
    assert [v == Visibility.OCCLUDED for v in vis] == covered and any(covered) and not all(covered)
    assert (out_mask[35:55, 30:50] == 2).all() and (out[40, 40] == (10, 10, 220)).all()
    assert target.box == Box.from_mask(out_mask == 1)
    assert pasted.instance_id == 2 and pasted.box == Box(x0=30, y0=35, x1=50, y1=55)
    assert pasted.keypoints[0].u == 32.0 and pasted.keypoints[0].world is None
    assert all(k.visibility == Visibility.VISIBLE for k in pasted.keypoints)
    assert out_label.provenance["clutter"][0]["source"] == "donor/cam0/3"


def test_behind_paste_hides_the_clutter_not_the_target() -> None:
    image, mask, label = _frame()
    out, out_mask, out_label = paste(image, mask, label, _square_cut(), Placement(1.0, 30.0, 35.0, front=False))
    target, pasted = out_label.instances
    assert target == label.instances[0]  # nothing of the target is hidden
    assert (out[45, 40] == image[45, 40]).all() and (out[36, 40] == (10, 10, 220)).all()
    assert (out_mask[40:60, 10:90] == 1).all()
    # the pasted robot's keypoints behind the target are occluded, the others stay visible
    for k in pasted.keypoints:
        behind = mask[int(k.v), int(k.u)] > 0
        assert k.visibility == (Visibility.OCCLUDED if behind else Visibility.VISIBLE)


def test_paste_outside_the_image_marks_keypoints_outside_and_scales() -> None:
    image, mask, label = _frame()
    _, _, out_label = paste(image, mask, label, _square_cut(), Placement(2.0, 80.0, 80.0, front=True))
    pasted = out_label.instances[1]
    assert pasted.keypoints[0].u == 84.0
    assert pasted.keypoints[-1].visibility == Visibility.OUTSIDE  # 2 + 15 -> 80 + 34 = 114 > 100


def test_cut_instance_crops_to_the_box() -> None:
    image, mask, label = _frame()
    cut = cut_instance(image, mask, label.instances[0], "x")
    assert cut is not None and cut.alpha.shape == (20, 80) and cut.alpha.min() == 1.0
    assert cut.instance.keypoints[0].u == 5.0 and cut.instance.keypoints[0].v == 10.0


def test_a_pasted_id_never_reuses_one_the_label_holds_and_a_sequence_can_fix_it() -> None:
    image, mask, label = _frame()
    hidden = _robot(3, [(5.0, 5.0)] * 7, None)  # in the label, no pixel in the mask
    label = label.model_copy(update={"instances": [*label.instances, hidden]})
    _, out_mask, out_label = paste(image, mask, label, _square_cut(), Placement(1.0, 30.0, 35.0, front=True))
    assert out_label.instances[-1].instance_id == 4 and (out_mask == 4).any()  # not 2, not the hidden robot's 3
    _, fixed_mask, fixed = paste(image, mask, label, _square_cut(), Placement(1.0, 30.0, 35.0, front=True),
                                 instance_id=200)
    assert fixed.instances[-1].instance_id == 200 and (fixed_mask == 200).any()
    with pytest.raises(ValueError, match="taken"):
        paste(image, mask, label, _square_cut(), Placement(1.0, 30.0, 35.0, front=True), instance_id=3)


def test_a_joint_off_the_donors_image_but_inside_this_one_is_occluded_not_outside() -> None:
    image, mask, label = _frame()
    cut = _square_cut()
    kps = list(cut.instance.keypoints)
    kps[0] = kps[0].model_copy(update={"visibility": Visibility.OUTSIDE})  # off the donor's image, in front
    kps[1] = kps[1].model_copy(update={"visibility": Visibility.OUTSIDE, "camera": [0, 0, -1]})  # behind it
    cut = Cutout(cut.rgb, cut.alpha, cut.instance.model_copy(update={"keypoints": kps}), cut.source)
    _, _, out_label = paste(image, mask, label, cut, Placement(1.0, 30.0, 35.0, front=True))
    pasted = out_label.instances[-1]
    assert pasted.keypoints[0].visibility == Visibility.OCCLUDED
    assert pasted.keypoints[1].visibility == Visibility.OUTSIDE
