"""A pinhole image seen through a lens: a point of the pinhole image lands where the lens moves its pixel, and
that is where OpenCV projects the 3D point with the coefficients."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from ropose.calib.lens import Lens
from ropose.structures import CameraIntrinsics

K = CameraIntrinsics(width=320, height=240, fx=262.5, fy=262.5, cx=159.5, cy=119.5)
BARREL = [-0.3, 0.08, 0.0, 0.0, 0.0]


def test_pixels_are_where_opencv_projects_with_the_coefficients() -> None:
    rng = np.random.default_rng(0)
    cam = np.column_stack([rng.uniform(-0.5, 0.5, (20, 2)), rng.uniform(1, 3, 20)])
    pinhole = cam[:, :2] / cam[:, 2:] * K.fx + [K.cx, K.cy]
    expected = cv2.projectPoints(cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K.matrix(), np.array(BARREL))[0]
    moved = Lens(K, BARREL).pixels(pinhole)
    assert np.abs(moved - expected.reshape(-1, 2)).max() < 1e-6
    assert np.isnan(Lens(K, BARREL).pixels(np.array([[np.nan, 1.0]]))).all()


def test_a_spot_of_the_pinhole_image_lands_on_its_moved_pixel() -> None:
    lens = Lens(K, BARREL)
    image = np.zeros((K.height, K.width, 3), np.uint8)
    spot = np.array([[40.0, 30.0]])
    cv2.circle(image, (40, 30), 3, (255, 255, 255), -1)
    seen = lens.image(image)[..., 0].astype(np.float64)
    ys, xs = np.nonzero(seen > 0)
    centre = np.array([np.average(xs, weights=seen[ys, xs]), np.average(ys, weights=seen[ys, xs])])
    moved = lens.pixels(spot)[0]
    assert np.linalg.norm(centre - moved) < 0.5 and np.linalg.norm(moved - spot[0]) > 5  # barrel: pulled inwards
    assert lens.inside(np.array([moved]))[0] and not lens.inside(np.array([[1.0, 1.0]]))[0]  # corners: black


@pytest.mark.parametrize("coefficients", [BARREL, [-0.4, 0.15, 0.001, -0.001, -0.03]])
def test_the_maps_distort_back_onto_their_own_pixels(coefficients: list[float]) -> None:
    """Where each distorted pixel looks in the pinhole image, distorted again, is that pixel (before: OpenCV's
    default 5 rounds missed by up to 0.30 px for the default lens and 4.19 px for the strong one, at 640x480)."""
    k = CameraIntrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5)
    lens = Lens(k, coefficients)
    ys, xs = np.mgrid[0:k.height, 0:k.width]
    back = lens.pixels(np.stack([lens.map_x.ravel(), lens.map_y.ravel()], axis=1).astype(np.float64))
    assert np.linalg.norm(back - np.stack([xs.ravel(), ys.ravel()], axis=1), axis=1).max() < 0.01
