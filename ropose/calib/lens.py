"""Lens distortion both ways between a pinhole image and a distorted camera's (OpenCV's coefficients): where
each distorted pixel looks in a pinhole image, a pinhole image seen through the lens, and pixels moved so."""

from __future__ import annotations

import cv2
import numpy as np

from ropose.geometry import F64
from ropose.structures import CameraIntrinsics


def distortion_maps(k: CameraIntrinsics, pinhole: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """(H, W) float32 maps for cv2.remap: where each pixel of ``k``'s distorted image looks in the image of the
    pinhole camera ``pinhole`` (same camera centre and axes). cv2.initUndistortRectifyMap maps the other way."""
    grid = np.stack(np.meshgrid(np.arange(k.width, dtype=np.float64), np.arange(k.height, dtype=np.float64)), axis=-1)
    ideal = undistorted(grid.reshape(-1, 2), k, pinhole).reshape(k.height, k.width, 2)
    return ideal[..., 0].astype(np.float32), ideal[..., 1].astype(np.float32)


# OpenCV's default is 5 fixed-point rounds: up to 0.3 px off for the default lens, 4.2 px for a strong one
UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 500, 1e-6)  # the epsilon is in pixels


def undistorted(uv: F64, k: CameraIntrinsics, pinhole: CameraIntrinsics) -> F64:
    """(N, 2) pixels of ``k``'s distorted image -> where the pinhole camera ``pinhole`` sees the same rays,
    iterated to convergence."""
    return cv2.undistortPoints(np.ascontiguousarray(uv, dtype=np.float64).reshape(-1, 1, 2), k.matrix(),
                               np.asarray(k.distortion, dtype=np.float64), P=pinhole.matrix(),
                               criteria=UNDISTORT_CRITERIA).reshape(-1, 2)


class Lens:
    """A pinhole camera's images and pixels as a camera of the same matrix with ``coefficients`` sees them: the
    rays outside the pinhole image are black."""

    def __init__(self, pinhole: CameraIntrinsics, coefficients: list[float]) -> None:
        self.pinhole = pinhole.model_copy(update={"distortion": []})
        self.camera = pinhole.model_copy(update={"distortion": list(coefficients)})
        self.map_x, self.map_y = distortion_maps(self.camera, self.pinhole)
        # which distorted pixels see the pinhole image: once, `inside` is asked per frame
        self.seen = cv2.remap(np.ones((pinhole.height, pinhole.width), np.float32), self.map_x, self.map_y,
                              cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0) > 0

    def image(self, rgb: np.ndarray) -> np.ndarray:
        return cv2.remap(rgb, self.map_x, self.map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    def pixels(self, uv: F64) -> F64:
        """(N, 2) pinhole pixels -> the distorted camera's (NaN stays NaN)."""
        k = self.pinhole
        rays = np.stack([(uv[:, 0] - k.cx) / k.fx, (uv[:, 1] - k.cy) / k.fy, np.ones(len(uv))], axis=1)
        ok = np.isfinite(rays).all(axis=1)
        out = np.full((len(uv), 2), np.nan)
        if ok.any():
            out[ok] = cv2.projectPoints(rays[ok].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k.matrix(),
                                        np.asarray(self.camera.distortion, dtype=np.float64))[0].reshape(-1, 2)
        return out

    def inside(self, uv: F64) -> np.ndarray:
        """Which distorted pixels see the pinhole image (the rest of the distorted image is black)."""
        u, v = np.round(np.nan_to_num(uv, nan=-1)).astype(int).T
        ok = (u >= 0) & (v >= 0) & (u < self.camera.width) & (v < self.camera.height)
        out = np.zeros(len(uv), bool)
        out[ok] = self.seen[v[ok], u[ok]]
        return out
