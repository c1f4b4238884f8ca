"""Two-peak decoding of a left/right pair: a union map with two blobs gives both spots, one blob gives one spot
for both, and the side of the body axis picks the right joint."""

from __future__ import annotations

import numpy as np
import torch

from benchmarks.left_right import by_body_axis, chained, union_peaks, with_sides
from ropose.pose.targets import gaussian_heatmaps


def blobs(points: list[tuple[float, float]], size: tuple[int, int] = (32, 24)) -> torch.Tensor:
    """(1, len(points), h, w) Gaussian maps at the points (x, y); size is (h, w)."""
    pts = torch.tensor(points, dtype=torch.float32)
    return gaussian_heatmaps(pts, torch.ones(len(points), dtype=torch.bool), size, 2.0)[None]


def test_a_collapsed_pair_gives_both_spots() -> None:
    # both channels carry both blobs: the union map of a network that cannot tell front from back
    union = blobs([(5, 10), (18, 12)]).sum(1, keepdim=True) / 2
    maps = union.repeat(1, 2, 1, 1)
    peaks, parts = union_peaks(maps, [(0, 1)], radius=5.0, rel=0.25)
    assert sorted(map(tuple, peaks[0, 0].tolist())) == [(5.0, 10.0), (18.0, 12.0)]
    sided = with_sides(maps, [(0, 1)], parts, np.array([[1]]))
    at = [divmod(int(sided[0, c].flatten().argmax()), 24) for c in (0, 1)]  # (y, x)
    assert {at[0], at[1]} == {(10, 5), (12, 18)} and at[0] != at[1]


def test_one_blob_is_one_spot_for_both() -> None:
    maps = blobs([(9, 9), (9, 9)])
    peaks, _ = union_peaks(maps, [(0, 1)], radius=5.0, rel=0.25)
    assert peaks[0, 0, 0].tolist() == peaks[0, 0, 1].tolist() == [9.0, 9.0]


def test_the_side_of_the_body_axis_picks_the_right_joint() -> None:
    up = np.array([[0.0, -1.0]])  # the neck above the pelvis, image y down
    peaks = np.array([[[[4.0, 0.0], [10.0, 0.0]]]])  # peak 0 at image-left
    # right joints on side -1 of the axis (up x offset < 0 for an offset to the image-left): peak 0 is right
    assert by_body_axis(peaks, up, np.array([-1.0])).tolist() == [[0]]
    assert by_body_axis(peaks, up, np.array([1.0])).tolist() == [[1]]


def test_a_limbs_joints_follow_the_joint_above_them_on_their_own_limb() -> None:
    # joints: 0 right hip, 1 left hip, 2 right knee, 3 left knee, 4 right ankle, 5 left ankle
    plain = np.array([[[10, 0], [20, 0], [15, 10], [15, 10], [15, 20], [15, 20]]], dtype=float)  # collapsed legs
    first = plain.copy()
    first[0, 2:] = [[21, 10], [9, 10], [8, 20], [22, 20]]  # the knees' peaks the wrong way round, the ankles right
    second = first.copy()
    second[0, 2:] = first[0, [3, 2, 5, 4]]
    out = chained(plain, first, second, [((2, 3), (0, 1)), ((4, 5), (2, 3))])
    assert out[0, 2:].tolist() == [[9, 10], [21, 10], [8, 20], [22, 20]]
    assert out[0, :2].tolist() == plain[0, :2].tolist()
