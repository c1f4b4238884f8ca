"""The calibration overlay: the base frame's axes land where OpenCV projects them, and are drawn only into
frames of the calibrated camera's size."""

from __future__ import annotations

import cv2
import numpy as np

from ropose.app.overlay import AXIS_COLOURS, BaseFrame
from ropose.geometry import look_at_rotation
from ropose.structures import CameraIntrinsics

K = CameraIntrinsics(width=160, height=120, fx=131.25, fy=131.25, cx=79.5, cy=59.5)


def _camera_from_base() -> np.ndarray:
    eye = np.array([2.0, -1.5, 1.2])
    r = look_at_rotation(eye, np.zeros(3), np.array([0.0, 0.0, 1.0]))  # world_from_camera rotation
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = r.T, -r.T @ eye
    return t


def test_the_axes_start_at_the_projected_base_and_are_drawn() -> None:
    overlay = BaseFrame(_camera_from_base(), K, 0.5)
    segs = overlay.segments()
    assert segs is not None and segs.shape == (3, 2, 2)
    cam = _camera_from_base()
    expected = cv2.projectPoints(np.zeros((1, 1, 3)), cv2.Rodrigues(cam[:3, :3])[0], cam[:3, 3], K.matrix(),
                                 None)[0].reshape(2)
    assert np.allclose(segs[:, 0], expected, atol=1e-6)
    image = overlay.draw(np.zeros((120, 160, 3), np.uint8))
    for (a, b), colour in zip(segs, AXIS_COLOURS, strict=True):
        mid = np.round((a + b) / 2).astype(int)
        patch = image[mid[1] - 1:mid[1] + 2, mid[0] - 1:mid[0] + 2].reshape(-1, 3)
        assert any(np.abs(p.astype(int) - colour).max() < 60 for p in patch), (colour, patch)


def test_nothing_is_drawn_into_another_size_or_behind_the_camera() -> None:
    overlay = BaseFrame(_camera_from_base(), K)
    assert not overlay.draw(np.zeros((240, 320, 3), np.uint8)).any()
    behind = _camera_from_base()
    behind[:3, 3] *= -1  # the base now behind the camera
    assert BaseFrame(behind, K).segments() is None
