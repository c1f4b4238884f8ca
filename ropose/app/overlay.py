"""The calibration overlay of `ropose run --calibration`: the robot base frame (x red, y green, z blue) drawn into
every frame of the calibrated camera, so a user sees at a glance whether the calibration fits the image."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ropose.geometry import F64
from ropose.structures import CameraIntrinsics

AXIS_COLOURS = ((230, 40, 40), (40, 200, 40), (40, 90, 240))  # x, y, z in RGB


@dataclass(frozen=True)
class BaseFrame:
    """The base frame's axes, ``length_m`` long, seen by a camera at ``camera_from_base`` with ``intrinsics``."""

    camera_from_base: F64
    intrinsics: CameraIntrinsics
    length_m: float = 0.3

    def segments(self) -> np.ndarray | None:
        """(3, 2, 2) pixel segments origin -> x, y, z tip (lens distortion applied); None where the origin or a
        tip is behind the camera."""
        pts = np.vstack([np.zeros(3), np.eye(3) * self.length_m])
        cam = pts @ self.camera_from_base[:3, :3].T + self.camera_from_base[:3, 3]
        if (cam[:, 2] <= 1e-3).any():
            return None
        dist = np.asarray(self.intrinsics.distortion, dtype=np.float64)
        uv = cv2.projectPoints(cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.intrinsics.matrix(),
                               dist if len(dist) else None)[0].reshape(-1, 2)
        return np.stack([np.stack([uv[0], uv[i]]) for i in (1, 2, 3)])

    def fits(self, image: np.ndarray) -> bool:
        return (image.shape[1], image.shape[0]) == (self.intrinsics.width, self.intrinsics.height)

    def draw(self, rgb: np.ndarray, thickness: int = 2) -> np.ndarray:
        """The axes drawn in place, where the image is the calibrated camera's size."""
        segs = self.segments() if self.fits(rgb) else None
        if segs is None:
            return rgb
        for (a, b), colour, name in zip(segs, AXIS_COLOURS, "xyz", strict=True):
            p, q = tuple(round(float(v)) for v in a), tuple(round(float(v)) for v in b)
            cv2.arrowedLine(rgb, p, q, colour, thickness, cv2.LINE_AA, tipLength=0.15)
            cv2.putText(rgb, name, q, cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1, cv2.LINE_AA)
        return rgb
