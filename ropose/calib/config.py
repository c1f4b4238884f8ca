"""Calibration settings (`params.yaml: calibrate`), apart from the solver so that reading params imports
neither OpenCV's solver nor pybullet."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from ropose.errors import DataError
from ropose.geometry import F64
from ropose.structures import CameraIntrinsics, Strict


class PnPConfig(Strict):
    """`params.yaml: calibrate.pnp`."""

    max_points: int = Field(1000, ge=4, description="best-rated correspondences kept (the thesis: 50; measured: "
                            "all of them halve the error, docs/stages/calibrate.md)")
    min_spacing_m: float = Field(0.0, ge=0, description="kept points at least this far apart in 3D (the thesis: 0.05)")
    min_confidence: float = Field(0.0, ge=0, le=1, description="correspondences rated under this are dropped")
    ransac_px: float = Field(8.0, gt=0, description="RANSAC's reprojection threshold")
    confidence_bands: int = Field(4, ge=1, description="the refinement weights each correspondence by 1 / the "
                                  "residual spread of its confidence band (quantiles of the inliers'); 1: unweighted")
    ransac_iterations: int = Field(500, ge=1)
    bootstrap: int = Field(50, ge=0, description="refits on inliers resampled by distinct 3D place for the "
                           "uncertainty (0: none)")
    seed: int = 0


class TagConfig(Strict):
    """`params.yaml: calibrate.tag`: an AprilTag on a square plate fixed to the flange (OpenCV's aruco)."""

    family: Literal["16h5", "25h9", "36h10", "36h11"] = "36h11"
    id: int = Field(0, ge=0, description="the tag's id in its family")
    size_m: float = Field(0.2, gt=0, description="edge of the tag's black square (what detectors report)")
    margin_m: float = Field(0.025, ge=0, description="white plate around the black square, each side")
    link: str = Field("tool0", description="the URDF link the plate is fixed to: its xy plane, centred")
    offset_m: float = Field(0.004, ge=0, description="the plate's face this far along the link's z axis")


class DistortionConfig(Strict):
    """`params.yaml: calibrate.distortion`: the seq_* frames seen again through a lens with these OpenCV
    coefficients (k1 k2 p1 p2 k3), to show the solve handles a distorted camera."""

    coefficients: list[float] = Field(default_factory=lambda: [-0.3, 0.08, 0.0, 0.0, 0.0], min_length=4,
                                      max_length=5)


class CalibrateConfig(Strict):
    """`params.yaml: calibrate`."""

    pnp: PnPConfig = PnPConfig()
    frames: list[int] = Field(default_factory=lambda: [1, 5, 10, 20, 50, 100], min_length=1)
    noise_px: list[float] = Field(default_factory=lambda: [0.5, 1.0, 2.0, 4.0], min_length=1)
    trials: int = Field(5, ge=1, description="random frame subsets (and noise draws) per setting")
    flag_rmse_px: float = Field(5.0, gt=0, description="a calibration reprojecting worse than this is flagged")
    flag_position_std_m: float = Field(0.05, gt=0, description="a calibration whose camera position spreads more "
                                       "than this over the bootstrap (3D RMS, m) is flagged")
    tag: TagConfig = TagConfig()
    distortion: DistortionConfig = DistortionConfig()


class LabelConfig(Strict):
    """`ropose label-recording`'s settings."""

    robot: str = "ur10"
    max_gap_s: float = Field(0.02, ge=0, description="an image takes the joint sample nearest its time, if "
                             "this close; farther ones are skipped and counted")
    near: float = Field(0.05, gt=0, description="m: points closer to the camera count as outside")
    far: float = Field(50.0, gt=0)
    occlusion_tolerance_m: float = Field(0.12, ge=0, description="as the simulator's labels")
    occlusion_window_px: int = Field(2, ge=0)


class CameraCalibration(Strict):
    """A calibration file: the camera's pose relative to the robot base (camera_from_base, 4x4, metres), and,
    where `ropose calibrate-camera` wrote it, how it was found and how good it is."""

    camera_from_base: list[list[float]] = Field(min_length=4, max_length=4)
    source: str | None = Field(None, description="network | clicked | a user's own")
    frames: int | None = Field(None, ge=0, description="frames whose keypoints were used")
    rmse_px: float | None = Field(None, ge=0, description="reprojection RMSE over the inliers")
    inliers: int | None = Field(None, ge=0, description="correspondences within ransac_px of the pose")
    distinct_points: int | None = Field(None, ge=0, description="distinct 3D places among the inliers (a static "
                                        "arm's frames repeat them; null: not counted)")
    used: int | None = Field(None, ge=0, description="correspondences the solver kept (selection)")
    position_std_m: float | None = Field(None, description="bootstrap spread of the camera position, m: the 3D RMS "
                                         "(sqrt(3) x the per-axis sigma), as calibrate.flag_position_std_m (null: "
                                         "not measured)")
    rotation_std_deg: float | None = Field(None, description="bootstrap spread of the rotation angle, deg: 3D RMS")
    flagged: str | None = Field(None, description="why this calibration should not be trusted, if it should not")
    intrinsics: CameraIntrinsics | None = Field(None, description="the camera it was found for")

    def matrix(self, source: Path) -> F64:
        m = np.asarray(self.camera_from_base, dtype=np.float64)
        if m.shape != (4, 4) or not np.allclose(m[3], [0, 0, 0, 1]):
            raise DataError(source, "camera_from_base must be a 4x4 rigid transform (last row 0 0 0 1)",
                            field="camera_from_base")
        r = m[:3, :3]
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0:
            raise DataError(source, "camera_from_base's rotation is not a proper rotation", field="camera_from_base")
        return m
