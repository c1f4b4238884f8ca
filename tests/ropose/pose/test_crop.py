"""The crop's affine map: exact inverse, no distortion, zero padding, the pixel-centre convention, flips."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ropose.pose.crop import (
    AugmentConfig,
    augmented_transform,
    crop_transform,
    enlarge_box,
    flip_keypoints,
    heatmap_to_input,
    input_to_heatmap,
    joints_boxes,
    keypoint_box,
)
from ropose.skeleton import ARM_7, HUMANOID_15
from ropose.structures import Box, Category, InstanceLabel, KeypointLabel, Visibility

INPUT = (256, 192)  # (H, W)


def _instance(points: list[tuple[float, float]], vis: list[Visibility], box: Box | None) -> InstanceLabel:
    kps = [KeypointLabel(name=f"J{i}", u=u, v=v, visibility=s)
           for i, ((u, v), s) in enumerate(zip(points, vis, strict=True))]
    return InstanceLabel(instance_id=1, category=Category.ROBOT, model="ur10", skeleton="arm7", box=box,
                         keypoints=kps)


def test_round_trip_plain_and_augmented() -> None:
    rng = np.random.default_rng(0)
    uv = rng.uniform(-50, 700, size=(100, 2))
    box = Box(x0=120.5, y0=80.25, x1=300.0, y1=190.0)
    plain = crop_transform(box, INPUT)
    assert np.abs(plain.to_image(plain.to_input(uv)) - uv).max() < 1e-9
    for seed in range(20):
        tf, _ = augmented_transform(box, INPUT, np.random.default_rng(seed), AugmentConfig())
        assert np.abs(tf.to_image(tf.to_input(uv)) - uv).max() < 1e-9
        assert np.abs(tf.to_input(tf.to_image(uv)) - uv).max() < 1e-9


def test_box_fills_input_with_one_scale() -> None:
    box = Box(x0=100, y0=50, x1=200, y1=150)  # square into 3:4 (W:H): padded top and bottom
    tf = crop_transform(box, INPUT)
    a = tf.matrix[:, :2]
    assert np.allclose(a, np.diag([a[0, 0], a[0, 0]]))  # one scale, no shear
    assert tf.crop_size == pytest.approx((100.0, 100.0 * 256 / 192))
    # the box's left and right edges land on the input's edges, its centre on the input's centre
    edges = tf.to_input(np.array([[box.x0 - 0.5, 100.0], [box.x1 - 0.5, 100.0], [149.5, 99.5]]))
    assert edges[0, 0] == pytest.approx(-0.5) and edges[1, 0] == pytest.approx(191.5)
    assert edges[2] == pytest.approx([95.5, 127.5])


def test_circle_stays_a_circle() -> None:
    image = np.zeros((200, 300, 3), np.uint8)
    cv2.circle(image, (150, 100), 40, (255, 255, 255), -1)
    tf = crop_transform(Box(x0=100.5, y0=50.5, x1=200.5, y1=150.5), INPUT)
    out = tf.warp(image)
    assert out.shape == (256, 192, 3) and out.dtype == np.uint8
    ys, xs = np.nonzero(out[..., 0] > 127)
    width, height = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
    assert abs(width - height) <= 1
    assert width == pytest.approx(81 * 1.92, abs=2)  # diameter 81 px at scale 192/100
    centre = tf.to_input(np.array([[150.0, 100.0]]))[0]
    assert [xs.mean(), ys.mean()] == pytest.approx(centre, abs=0.5)


def test_border_box_pads_with_zeros() -> None:
    image = np.full((120, 160, 3), 200, np.uint8)
    tf = crop_transform(Box(x0=0, y0=0, x1=60, y1=40), INPUT)  # wide box at the corner: padded above
    out = tf.warp(image)
    # in input rows: the centres of the padding's last row (image row -1) and the image's first row;
    # bilinear sampling blends the two in between
    pad, first = tf.to_input(np.array([[0.0, -1.0], [0.0, 0.0]]))[:, 1]
    assert pad > 10
    assert (out[: int(np.floor(pad)) + 1] == 0).all()
    assert (out[int(np.ceil(first)) :, 5:-5] == 200).all()


def test_single_bright_pixel_lands_on_brightest_input_pixel() -> None:
    image = np.zeros((120, 160, 3), np.uint8)
    for seed, (x, y) in enumerate([(37, 61), (80, 20), (121, 99)]):
        image[:] = 0
        image[y, x] = 255
        box = Box(x0=x - 20.3, y0=y - 14.1, x1=x + 15.7, y1=y + 17.2)
        for tf in (crop_transform(box, INPUT),
                   augmented_transform(box, INPUT, np.random.default_rng(seed), AugmentConfig())[0]):
            out = tf.warp(image)[..., 0].astype(float)
            peak = np.unravel_index(np.argmax(out), out.shape)
            expected = tf.to_input(np.array([[x, y]], float))[0]
            # ~5 input px per image px: a half-pixel convention error would be off by ~2.7
            assert np.hypot(peak[1] - expected[0], peak[0] - expected[1]) <= 1.0


def test_flip_mirrors_about_the_input() -> None:
    box = Box(x0=10, y0=10, x1=110, y1=110)
    aug = AugmentConfig(scale=0, rotation_deg=0, translation=0, flip=1.0)
    tf, flipped = augmented_transform(box, INPUT, np.random.default_rng(0), aug)
    plain = crop_transform(box, INPUT)
    uv = np.array([[20.0, 30.0], [90.0, 70.0]])
    assert flipped
    mirrored = plain.to_input(uv) * [-1, 1] + [INPUT[1] - 1, 0]
    assert np.allclose(tf.to_input(uv), mirrored)


def test_disabled_augmentation_is_the_plain_crop() -> None:
    box = Box(x0=10, y0=10, x1=110, y1=60)
    tf, flipped = augmented_transform(box, INPUT, np.random.default_rng(0), AugmentConfig(enabled=False))
    assert not flipped and np.array_equal(tf.matrix, crop_transform(box, INPUT).matrix)


def test_enlarge_box_moves_sides_by_diagonal_and_clips() -> None:
    box = Box(x0=40, y0=40, x1=70, y1=80)  # diagonal 50
    assert enlarge_box(box, 0.2, 1000, 1000).as_xyxy() == pytest.approx((30, 30, 80, 90))
    assert enlarge_box(box, 1.0, 100, 120).as_xyxy() == pytest.approx((0, 0, 100, 120))


def test_joints_boxes_take_the_seen_joints_grown_by_their_diagonal_and_clipped() -> None:
    kp = np.array([[[39.5, 39.5, 1], [69.5, 79.5, 1], [300, 300, 0]],  # seen: 40..70 x 40..80, diagonal 50
                   [[-10.5, 5, 1], [20, 10, 1], [0, 0, 0]],  # cut by the left border before growing
                   [[5, 5, 0], [6, 6, 0], [7, 7, 0]]])  # none seen
    seen = kp[..., 2] > 0
    boxes = joints_boxes(kp, seen, 0.2, 100, 120)
    assert boxes[0] == pytest.approx([30, 30, 80, 90])
    assert boxes[1] == pytest.approx(enlarge_box(Box(x0=0, y0=5.5, x1=20.5, y1=10.5), 0.2, 100, 120).as_xyxy())
    assert (boxes[2] == 0).all()


def test_keypoint_box_uses_inside_joints_and_falls_back() -> None:
    out, vis = Visibility.OUTSIDE, Visibility.VISIBLE
    inst = _instance([(10, 20), (30, 5), (500, 500)], [vis, Visibility.OCCLUDED, out], Box(x0=0, y0=0, x1=5, y1=5))
    assert keypoint_box(inst, 160, 120).as_xyxy() == pytest.approx((10.5, 5.5, 30.5, 20.5))
    one = _instance([(10, 20), (500, 500)], [vis, out], Box(x0=1, y0=2, x1=3, y1=4))
    assert keypoint_box(one, 160, 120) == one.box
    assert keypoint_box(_instance([(10, 20), (500, 500)], [vis, out], None), 160, 120) is None


def test_flip_permutation_swaps_humans_not_robots() -> None:
    k = HUMANOID_15.num_keypoints
    uv, vis = np.arange(2 * k, dtype=float).reshape(k, 2), np.arange(k)
    fuv, fvis = flip_keypoints(uv, vis, HUMANOID_15)
    left, right = HUMANOID_15.index("left_wrist"), HUMANOID_15.index("right_wrist")
    assert fvis[left] == right and fvis[right] == left and np.array_equal(fuv[left], uv[right])
    assert fvis[HUMANOID_15.index("neck")] == HUMANOID_15.index("neck")
    assert sorted(fvis.tolist()) == list(range(k))
    ruv, rvis = flip_keypoints(uv[:7], vis[:7], ARM_7)
    assert np.array_equal(ruv, uv[:7]) and np.array_equal(rvis, vis[:7])


def test_heatmap_coordinates() -> None:
    uv = np.array([[-0.5, 1.5], [191.5, 255.5]])
    assert np.allclose(input_to_heatmap(uv, 4), [[-0.5, -0.0], [47.5, 63.5]])
    assert np.allclose(heatmap_to_input(input_to_heatmap(uv, 4), 4), uv)
    tf = crop_transform(Box(x0=3, y0=4, x1=50, y1=90), INPUT)
    img = np.array([[20.0, 30.0]])
    hm = img @ tf.heatmap_matrix(4)[:, :2].T + tf.heatmap_matrix(4)[:, 2]
    assert np.allclose(hm, input_to_heatmap(tf.to_input(img), 4))


def test_rotated_crop_is_fitted_to_the_rotated_joints() -> None:
    # a long diagonal arm: an upright crop turned by 45 degrees would cut off its ends
    uv = np.array([[100.0, 100.0], [200.0, 180.0], [300.0, 260.0], [400.0, 340.0]])
    box = Box.from_points(uv + 0.5)
    aug = AugmentConfig(scale=0.0, translation=0.0, flip=0.0)
    for seed in range(30):
        fitted, _ = augmented_transform(box, INPUT, np.random.default_rng(seed), aug, points=uv, enlarge=0.1)
        p = fitted.to_input(uv)
        h, w = INPUT
        assert (p[:, 0] > 0).all() and (p[:, 0] < w - 1).all() and (p[:, 1] > 0).all() and (p[:, 1] < h - 1).all()
        # and it is tight: along one axis the joints span the input minus the margins
        span = (p.max(axis=0) - p.min(axis=0)) / np.array([w, h])
        assert span.max() > 0.75


def test_rotation_fit_without_rotation_is_the_enlarged_box() -> None:
    uv = np.array([[100.0, 100.0], [160.0, 220.0]])
    box = Box.from_points(uv + 0.5)
    aug = AugmentConfig(scale=0.0, rotation_deg=0.0, translation=0.0, flip=0.0)
    fitted, _ = augmented_transform(box, INPUT, np.random.default_rng(0), aug, points=uv, enlarge=0.2)
    plain = crop_transform(enlarge_box(box, 0.2, 10_000, 10_000), INPUT)
    np.testing.assert_allclose(fitted.matrix, plain.matrix, atol=1e-9)
