"""The camera's pose relative to the robot base from 2D-3D keypoint correspondences (thesis 3.4).

Correspondences from any number of frames of a static camera: the keypoints' pixels (from the pose
network with its heatmap confidences, hand-clicked, or a marker) and their 3D positions in the base
frame (forward kinematics of the recorded joint angles). The best-rated are kept with a minimum 3D
spacing (thesis: 50, at least 0.05 m apart), EPnP inside RANSAC finds the inliers, Levenberg-Marquardt
refines on them (OpenCV), and a bootstrap over the inliers gives the uncertainty. Lens distortion is
the intrinsics' own (OpenCV's coefficient order). Degenerate input is an error, never a silent pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ropose.calib.config import PnPConfig
from ropose.errors import RoposeError
from ropose.geometry import F64, rotation_angle_between
from ropose.structures import CameraIntrinsics


class CalibrationError(RoposeError):
    """The correspondences cannot determine a camera pose (too few, degenerate, no consensus)."""


@dataclass(frozen=True)
class Correspondences:
    """N 2D-3D pairs: (N, 3) base-frame points, (N, 2) pixels, (N,) confidences in [0, 1], (N,) frame."""

    points: F64
    pixels: F64
    confidence: F64
    frame: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.points)
        if self.points.shape != (n, 3) or self.pixels.shape != (n, 2) or len(self.confidence) != n:
            raise ValueError(f"correspondences: shapes {self.points.shape}, {self.pixels.shape}, "
                             f"{np.shape(self.confidence)}")

    def __len__(self) -> int:
        return len(self.points)

    def __getitem__(self, index: np.ndarray) -> Correspondences:
        return Correspondences(self.points[index], self.pixels[index], self.confidence[index], self.frame[index])

    @classmethod
    def of_frames(cls, points: list[F64], keypoints: list[np.ndarray]) -> Correspondences:
        """From per frame (K, 3) base-frame points and (K, 3) keypoints (x, y, confidence); non-finite ones out."""
        p, k = np.concatenate(points), np.concatenate(keypoints)
        frame = np.concatenate([np.full(len(a), i) for i, a in enumerate(points)])
        ok = np.isfinite(p).all(axis=1) & np.isfinite(k).all(axis=1)
        return cls(p[ok], k[ok, :2], np.clip(k[ok, 2], 0, 1), frame[ok])


def select(corr: Correspondences, cfg: PnPConfig) -> Correspondences:
    """The best-rated correspondences above ``min_confidence``, at most ``max_points``, each at least
    ``min_spacing_m`` from every one kept before it (greedy in falling confidence)."""
    order = np.argsort(-corr.confidence, kind="stable")
    order = order[corr.confidence[order] >= cfg.min_confidence]
    if cfg.min_spacing_m == 0:
        return corr[order[:cfg.max_points]]
    kept: list[int] = []
    chosen = np.empty((cfg.max_points, 3))
    for i in order.tolist():
        p = corr.points[i]
        if not kept or np.min(np.sum((chosen[:len(kept)] - p) ** 2, axis=1)) >= cfg.min_spacing_m ** 2:
            chosen[len(kept)] = p
            kept.append(i)
            if len(kept) == cfg.max_points:
                break
    return corr[np.array(kept, dtype=np.int64)]


def check_geometry(points: F64) -> None:
    """Refuse points that cannot fix a pose: fewer than 4, or all on one line (a plane is fine for EPnP
    with 4 or more points, but is reported by the caller's inlier count)."""
    if len(points) < 4:
        raise CalibrationError(f"{len(points)} usable correspondences: a camera pose needs at least 4")
    spread = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if spread[1] < 1e-3 * max(spread[0], 1e-12):
        raise CalibrationError("the correspondences' 3D points lie on one line: the pose is not determined "
                               "(move the arm between frames)")


@dataclass(frozen=True)
class Calibration:
    """camera_from_base (4, 4); its reprojection RMSE over the inliers (px); inliers of the used points;
    the bootstrap's standard deviation of the camera position (m) and rotation (deg)."""

    camera_from_base: F64
    rmse_px: float
    inliers: int
    used: int
    position_std_m: float
    rotation_std_deg: float

    @property
    def base_from_camera(self) -> F64:
        return np.linalg.inv(self.camera_from_base)


def _matrix(rvec: np.ndarray, tvec: np.ndarray) -> F64:
    t = np.eye(4)
    t[:3, :3] = cv2.Rodrigues(rvec)[0]
    t[:3, 3] = tvec.reshape(3)
    return t


def _refine(points: F64, pixels: F64, k: F64, dist: np.ndarray, rvec: np.ndarray, tvec: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    rvec, tvec = cv2.solvePnPRefineLM(points, pixels, k, dist, rvec.copy(), tvec.copy())
    return rvec, tvec


def solve(corr: Correspondences, intrinsics: CameraIntrinsics, cfg: PnPConfig) -> Calibration:
    """The refined pose of the selected correspondences (`select`), with its error and uncertainty."""
    chosen = select(corr, cfg)
    check_geometry(chosen.points)
    k, dist = intrinsics.matrix(), np.asarray(intrinsics.distortion, dtype=np.float64)
    pts, px = np.ascontiguousarray(chosen.points), np.ascontiguousarray(chosen.pixels)
    ok, rvec, tvec, inliers = cv2.solvePnPRansac(pts, px, k, dist, iterationsCount=cfg.ransac_iterations,
                                                 reprojectionError=cfg.ransac_px, flags=cv2.SOLVEPNP_EPNP)
    if not ok or inliers is None or len(inliers) < 4:
        raise CalibrationError(f"no pose agrees with 4 or more of the {len(chosen)} correspondences within "
                               f"{cfg.ransac_px} px")
    idx = inliers.reshape(-1)
    rvec, tvec = _refine(pts[idx], px[idx], k, dist, rvec, tvec)
    depth = (pts[idx] @ cv2.Rodrigues(rvec)[0].T + tvec.reshape(1, 3))[:, 2]
    if np.mean(depth <= 0) > 0.5:  # the mirror solution of a flat or wrong set: a camera that looks away
        raise CalibrationError(f"the best pose puts {int(np.sum(depth <= 0))} of {len(idx)} inliers behind the "
                               "camera: the keypoints do not fix the pose")
    projected = cv2.projectPoints(pts[idx], rvec, tvec, k, dist)[0].reshape(-1, 2)
    rmse = float(np.sqrt(np.mean(np.sum((projected - px[idx]) ** 2, axis=1))))
    pose = _matrix(rvec, tvec)
    pos_std, rot_std = _bootstrap(pts[idx], px[idx], k, dist, rvec, tvec, cfg)
    return Calibration(pose, rmse, len(idx), len(chosen), pos_std, rot_std)


def _bootstrap(pts: F64, px: F64, k: F64, dist: np.ndarray, rvec: np.ndarray, tvec: np.ndarray, cfg: PnPConfig
               ) -> tuple[float, float]:
    """Spread of the camera position (m) and rotation (deg) over refits on inliers drawn with replacement."""
    if cfg.bootstrap == 0 or len(pts) < 5:
        return float("nan"), float("nan")
    rng = np.random.default_rng(cfg.seed)
    base = _matrix(rvec, tvec)
    centre = -base[:3, :3].T @ base[:3, 3]
    positions, angles = [], []
    for _ in range(cfg.bootstrap):
        pick = rng.integers(0, len(pts), len(pts))
        if len(np.unique(pick)) < 4:
            continue
        r, t = _refine(pts[pick], px[pick], k, dist, rvec, tvec)
        m = _matrix(r, t)
        positions.append(-m[:3, :3].T @ m[:3, 3] - centre)
        angles.append(np.degrees(rotation_angle_between(m[:3, :3], base[:3, :3])))
    if not positions:
        return float("nan"), float("nan")
    return _axis_sigma(np.linalg.norm(np.array(positions), axis=1)), _axis_sigma(np.array(angles))


CHI2_3_MEDIAN = 2.365974  # median of chi-square with 3 degrees of freedom (scipy.stats.chi2.median(3))


def _axis_sigma(deviations: np.ndarray) -> float:
    """The per-axis standard deviation of a 3D spread from the lengths of its deviations, robustly: a median, so a
    refit that falls into another minimum is one draw. For isotropic Gaussian deviations |d|^2 / sigma^2 is
    chi-square with 3 degrees of freedom (1.4826 x the median length would overstate sigma 2.3x)."""
    return float(np.sqrt(np.median(np.asarray(deviations, np.float64) ** 2) / CHI2_3_MEDIAN))


def pose_errors(camera_from_base: F64, truth_camera_from_base: F64) -> tuple[float, float]:
    """(camera position error in mm, rotation error in degrees) of an estimate against the truth."""
    def centre(m: F64) -> F64:
        return -m[:3, :3].T @ m[:3, 3]

    error_m = float(np.linalg.norm(centre(camera_from_base) - centre(truth_camera_from_base)))
    return 1000.0 * error_m, float(np.degrees(rotation_angle_between(camera_from_base[:3, :3],
                                                                     truth_camera_from_base[:3, :3])))
