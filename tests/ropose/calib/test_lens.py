"""A pinhole image seen through a lens: a point of the pinhole image lands where the lens moves its pixel, and
that is where OpenCV projects the 3D point with the coefficients."""

from __future__ import annotations

import cv2
import numpy as np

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
