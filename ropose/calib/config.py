"""Calibration settings (`params.yaml: calibrate`), apart from the solver so that reading params imports
neither OpenCV's solver nor pybullet."""

from __future__ import annotations

from pydantic import Field

from ropose.structures import Strict


class PnPConfig(Strict):
    """`params.yaml: calibrate.pnp`."""

    max_points: int = Field(50, ge=4, description="best-rated correspondences kept (the thesis: 50)")
    min_spacing_m: float = Field(0.05, ge=0, description="kept points at least this far apart in 3D")
    min_confidence: float = Field(0.0, ge=0, le=1, description="correspondences rated under this are dropped")
    ransac_px: float = Field(8.0, gt=0, description="RANSAC's reprojection threshold")
    ransac_iterations: int = Field(500, ge=1)
    bootstrap: int = Field(50, ge=0, description="refits on resampled inliers for the uncertainty (0: none)")
    seed: int = 0


class CalibrateConfig(Strict):
    """`params.yaml: calibrate`."""

    pnp: PnPConfig = PnPConfig()
    frames: list[int] = Field(default_factory=lambda: [1, 5, 10, 20, 50, 100], min_length=1)
    noise_px: list[float] = Field(default_factory=lambda: [0.5, 1.0, 2.0, 4.0], min_length=1)
    trials: int = Field(5, ge=1, description="random frame subsets (and noise draws) per setting")
    flag_rmse_px: float = Field(5.0, gt=0, description="a calibration reprojecting worse than this is flagged")
