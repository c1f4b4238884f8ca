"""The camera's pose relative to the robot base from 2D-3D keypoint correspondences (thesis 3.4).

Correspondences from any number of frames of a static camera: the keypoints' pixels (from the pose
network with its heatmap confidences, hand-clicked, or a marker) and their 3D positions in the base
frame (forward kinematics of the recorded joint angles). The best-rated are kept with a minimum 3D
spacing (thesis: 50, at least 0.05 m apart); of several candidate poses (RANSAC EPnP, SQPnP, and on a plane
both of IPPE's) the one with the most inliers wins, Levenberg-Marquardt refines on them, each weighted by the
residual spread of its confidence band, and a bootstrap over the inliers' distinct 3D places gives the
uncertainty. Lens distortion is
the intrinsics' own (OpenCV's coefficient order). Degenerate input is an error, never a silent pose.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TypeVar

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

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
    """Refuse points that cannot fix a pose: fewer than 4, or all on one line. Points on a plane are solved
    (`solve` tries both of a plane's poses and reports whether they fit about equally)."""
    if len(points) < 4:
        raise CalibrationError(f"{len(points)} usable correspondences: a camera pose needs at least 4")
    spread = _extents(points)
    if spread[1] < 1e-3 * max(spread[0], 1e-12):
        raise CalibrationError("the correspondences' 3D points lie on one line: the pose is not determined "
                               "(move the arm between frames)")


PLANAR_RATIO = 0.1  # thinner than this (smallest / largest RMS extent): a plane, whose mirrored pose may fit too
AMBIGUOUS_RMSE_RATIO = 1.5  # a plane's other pose reprojecting within this factor of the best: both fit
SAME_PLACE_M = 1e-3  # correspondences closer in the base frame are one place seen again (a static arm's repeats)


def is_planar(points: F64) -> bool:
    """Whether the points lie (nearly) on one plane, where IPPE's two poses both need trying."""
    spread = _extents(points)
    return bool(spread[2] < PLANAR_RATIO * max(spread[0], 1e-12))


def _extents(points: F64) -> np.ndarray:
    """The points' spread along their principal axes, largest first (singular values of the centred points)."""
    return np.linalg.svd(points - points.mean(axis=0), compute_uv=False)


def distinct_places(points: F64, tol: float = SAME_PLACE_M) -> np.ndarray:
    """(N,) labels: correspondences whose 3D points lie within ``tol`` of each other (chained) share one."""
    pairs = cKDTree(points).query_pairs(tol, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points), len(points)))
    return connected_components(graph, directed=False)[1]


@dataclass(frozen=True)
class Calibration:
    """camera_from_base (4, 4); its reprojection RMSE over the inliers (px); inliers (correspondences) of the used
    points and the distinct 3D places among them (a static arm's frames repeat the same places); the bootstrap's 3D
    RMS spread of the camera position (m) and rotation angle (deg); where the points are (near-)planar, the RMSE of
    the plane's other pose on the same inliers (NaN: not planar)."""

    camera_from_base: F64
    rmse_px: float
    inliers: int
    used: int
    distinct_points: int
    position_std_m: float
    rotation_std_deg: float
    alternative_rmse_px: float = float("nan")

    @property
    def base_from_camera(self) -> F64:
        return np.linalg.inv(self.camera_from_base)

    @property
    def ambiguous(self) -> bool:
        """Two poses (a plane's and its mirror's) fit the inliers about equally: either may be the camera."""
        return bool(self.alternative_rmse_px <= AMBIGUOUS_RMSE_RATIO * self.rmse_px)


def _matrix(rvec: np.ndarray, tvec: np.ndarray) -> F64:
    t = np.eye(4)
    t[:3, :3] = cv2.Rodrigues(rvec)[0]
    t[:3, 3] = tvec.reshape(3)
    return t


_Pose = tuple[np.ndarray, np.ndarray]  # OpenCV's rvec, tvec
_T = TypeVar("_T")


@dataclass(frozen=True)
class _Problem:
    """The selected correspondences and the camera, as OpenCV takes them."""

    pts: F64
    px: F64
    k: F64
    dist: np.ndarray
    ransac_px: float
    weights: F64 | None = None  # (N,) per correspondence, 1 / its band's residual spread; None: all alike

    def residuals(self, pose: _Pose) -> F64:
        """(N,) reprojection error (px); infinite for points not in front of the camera."""
        rvec, tvec = pose
        depth = (self.pts @ cv2.Rodrigues(rvec)[0].T + tvec.reshape(1, 3))[:, 2]
        projected = cv2.projectPoints(self.pts, rvec, tvec, self.k, self.dist)[0].reshape(-1, 2)
        err = np.linalg.norm(projected - self.px, axis=1)
        return np.where((depth > 0) & np.isfinite(err), err, np.inf)

    def inliers(self, pose: _Pose) -> np.ndarray:
        return np.flatnonzero(self.residuals(pose) <= self.ransac_px)

    def rmse(self, pose: _Pose, idx: np.ndarray) -> float:
        err = self.residuals(pose)[idx]
        return float(np.sqrt(np.mean(err ** 2))) if len(idx) else float("inf")

    def refine(self, pose: _Pose, idx: np.ndarray) -> _Pose:
        """Levenberg-Marquardt on the points ``idx``, each residual times its weight (OpenCV's projection
        Jacobian; OpenCV's own refinement takes no weights)."""
        if self.weights is None:
            rvec, tvec = cv2.solvePnPRefineLM(self.pts[idx], self.px[idx], self.k, self.dist,
                                              pose[0].reshape(3, 1).copy(), pose[1].reshape(3, 1).copy())
            return rvec, tvec
        pts, px, w = self.pts[idx], self.px[idx], np.repeat(self.weights[idx], 2)

        def residuals(x: np.ndarray) -> np.ndarray:
            projected = cv2.projectPoints(pts, x[:3], x[3:], self.k, self.dist)[0].reshape(-1)
            return (projected - px.reshape(-1)) * w

        def jacobian(x: np.ndarray) -> np.ndarray:
            return cv2.projectPoints(pts, x[:3], x[3:], self.k, self.dist)[1][:, :6] * w[:, None]

        x0 = np.concatenate([np.ravel(pose[0]), np.ravel(pose[1])]).astype(np.float64)
        x = least_squares(residuals, x0, jac=jacobian, method="lm").x
        return x[:3].reshape(3, 1), x[3:].reshape(3, 1)

    def weighted(self, confidence: F64, pose: _Pose, idx: np.ndarray, bands: int) -> _Problem:
        """This problem with each correspondence weighted by 1 / the median residual of the inliers in its
        confidence band (``bands`` quantile bands of the inliers' confidences): the network's error at 0.95 is a
        third of that at 0.75, and the residuals say so without a ground truth. Equal confidences (given
        pixels, a tag): unweighted."""
        if np.ptp(confidence[idx]) == 0:
            return self
        edges = np.quantile(confidence[idx], np.linspace(0, 1, bands + 1)[1:-1])
        band = np.searchsorted(edges, confidence)
        err = self.residuals(pose)
        overall = float(np.median(err[idx]))
        spread = np.array([np.median(err[idx][band[idx] == b]) if np.any(band[idx] == b) else overall
                           for b in range(bands)])
        floor = max(0.1 * overall, 1e-6)  # exact pixels: no weight unbounded
        return replace(self, weights=1.0 / np.maximum(spread, floor)[band])


def _candidates(p: _Problem, cfg: PnPConfig) -> list[_Pose]:
    """Poses to choose from: OpenCV 5.0's EPnP alone is wrong on planar points (2.8 m off on 20 exact ones),
    so RANSAC's EPnP, RANSAC refitted by SQPnP, SQPnP on all points and, on a plane, both IPPE poses."""
    out: list[_Pose] = []
    for flags in (cv2.SOLVEPNP_EPNP, cv2.SOLVEPNP_SQPNP):
        found = _attempt(lambda f=flags: cv2.solvePnPRansac(p.pts, p.px, p.k, p.dist,  # type: ignore[misc]
                                                             iterationsCount=cfg.ransac_iterations,
                                                             reprojectionError=cfg.ransac_px, flags=f))
        if found is not None and found[0]:
            out.append((found[1], found[2]))
    found = _attempt(lambda: cv2.solvePnP(p.pts, p.px, p.k, p.dist, flags=cv2.SOLVEPNP_SQPNP))
    if found is not None and found[0]:
        out.append((found[1], found[2]))
    if is_planar(p.pts):
        out += _attempt(lambda: _ippe(p, np.arange(len(p.pts)))) or []
    return [c for c in out if np.isfinite(c[0]).all() and np.isfinite(c[1]).all()]


def _attempt(solver: Callable[[], _T]) -> _T | None:
    """A solver's result, or None where OpenCV refuses the points (e.g. SQPnP asserts on points nearly on one
    spot): the other candidates decide, and with none left `solve` says no pose agrees."""
    try:
        return solver()
    except cv2.error:
        return None


def _ippe(p: _Problem, idx: np.ndarray) -> list[_Pose]:
    """IPPE's two poses of the points ``idx``, solved in their own plane's frame (OpenCV 5.0's IPPE is 130 px off
    for a plane off the origin, and refuses points 1 % out of plane) and brought back to the base frame."""
    pts = p.pts[idx]
    centre = pts.mean(axis=0)
    axes = np.linalg.svd(pts - centre)[2]
    axes[2] *= np.linalg.det(axes)  # a proper rotation: rows are the plane's x, y and normal
    flat = (pts - centre) @ axes.T
    flat[:, 2] = 0.0
    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(flat, p.px[idx], p.k, p.dist, flags=cv2.SOLVEPNP_IPPE)
    plane_from_base = np.eye(4)
    plane_from_base[:3, :3], plane_from_base[:3, 3] = axes, -axes @ centre
    out = []
    for rvec, tvec in zip(rvecs, tvecs, strict=True) if n else ():
        m = _matrix(rvec, tvec) @ plane_from_base
        out.append((cv2.Rodrigues(m[:3, :3])[0], m[:3, 3].reshape(3, 1).copy()))
    return out


def _best(p: _Problem, poses: list[_Pose]) -> _Pose:
    """The pose with the most inliers within ransac_px, then the lowest RMSE over them."""
    def score(pose: _Pose) -> tuple[int, float]:
        idx = p.inliers(pose)
        return len(idx), -p.rmse(pose, idx)

    return max(poses, key=score)


def _refined(p: _Problem, pose: _Pose) -> tuple[_Pose, np.ndarray]:
    """LM on the pose's inliers, the inliers recomputed, until they stop changing (a few rounds)."""
    idx = p.inliers(pose)
    for _ in range(3):
        if len(idx) < 4:
            break
        pose = p.refine(pose, idx)
        new = p.inliers(pose)
        if np.array_equal(new, idx):
            break
        idx = new
    return pose, idx


def _mirror(p: _Problem, pose: _Pose, idx: np.ndarray) -> tuple[_Pose, float]:
    """On planar inliers: the better of the chosen pose and IPPE's two (each refined on ``idx``), and the RMSE
    of the best other pose more than 1 deg away from it (inf where there is none)."""
    poses = [pose, *(p.refine(c, idx) for c in _attempt(lambda: _ippe(p, idx)) or [])]
    rmse = [p.rmse(c, idx) for c in poses]
    best = int(np.argmin(rmse))
    rot = cv2.Rodrigues(poses[best][0])[0]
    others = [r for c, r in zip(poses, rmse, strict=True)
              if np.degrees(rotation_angle_between(cv2.Rodrigues(c[0])[0], rot)) > 1.0]
    return poses[best], min(others, default=float("inf"))


WEIGHT_ROUNDS = 2  # weights from the unweighted fit's residuals, then once more from the weighted fit's


def solve(corr: Correspondences, intrinsics: CameraIntrinsics, cfg: PnPConfig) -> Calibration:
    """The refined pose of the selected correspondences (`select`), with its error and uncertainty."""
    chosen = select(corr, cfg)
    check_geometry(chosen.points)
    p = _Problem(np.ascontiguousarray(chosen.points), np.ascontiguousarray(chosen.pixels), intrinsics.matrix(),
                 np.asarray(intrinsics.distortion, dtype=np.float64), cfg.ransac_px)
    candidates = _candidates(p, cfg)
    pose, idx = _refined(p, _best(p, candidates)) if candidates else (None, np.empty(0, int))
    if pose is None or len(idx) < 4:
        raise CalibrationError(f"no pose agrees with 4 or more of the {len(chosen)} correspondences within "
                               f"{cfg.ransac_px} px, in front of the camera")
    for _ in range(WEIGHT_ROUNDS if cfg.confidence_bands > 1 else 0):
        weighted = p.weighted(chosen.confidence, pose, idx, cfg.confidence_bands)
        if weighted is p:  # all rated alike
            break
        p = weighted
        pose, idx = _refined(p, pose)
    alternative = float("nan")
    if is_planar(p.pts[idx]):
        pose, alternative = _mirror(p, pose, idx)
        idx = p.inliers(pose)
    places = distinct_places(p.pts[idx])
    pos_std, rot_std = _bootstrap(p, idx, places, pose, cfg)
    return Calibration(_matrix(*pose), p.rmse(pose, idx), len(idx), len(chosen), int(places.max()) + 1,
                       pos_std, rot_std, alternative)


def _bootstrap(p: _Problem, idx: np.ndarray, places: np.ndarray, pose: _Pose, cfg: PnPConfig
               ) -> tuple[float, float]:
    """3D RMS spread of the camera position (m) and rotation angle (deg) over refits on the inliers resampled by
    distinct place: a place seen in many frames is drawn with all its repeats (their errors are one error)."""
    n = int(places.max()) + 1 if len(places) else 0
    if cfg.bootstrap == 0 or n < 5:
        return float("nan"), float("nan")
    rng = np.random.default_rng(cfg.seed)
    members = [idx[places == u] for u in range(n)]
    base = _matrix(*pose)
    centre = -base[:3, :3].T @ base[:3, 3]
    positions, angles = [], []
    for _ in range(cfg.bootstrap):
        units = rng.integers(0, n, n)
        if len(np.unique(units)) < 4:
            continue
        m = _matrix(*p.refine(pose, np.concatenate([members[u] for u in units])))
        positions.append(-m[:3, :3].T @ m[:3, 3] - centre)
        angles.append(np.degrees(rotation_angle_between(m[:3, :3], base[:3, :3])))
    if not positions:
        return float("nan"), float("nan")
    return _rms_spread(np.linalg.norm(np.array(positions), axis=1)), _rms_spread(np.array(angles))


CHI2_3_MEDIAN = 2.365974  # median of chi-square with 3 degrees of freedom (scipy.stats.chi2.median(3))


def _rms_spread(deviations: np.ndarray) -> float:
    """The 3D RMS (sqrt(3) x the per-axis sigma) of a spread from the lengths of its deviations, robustly: from the
    median, so a refit that falls into another minimum is one draw. For isotropic Gaussian deviations
    |d|^2 / sigma^2 is chi-square with 3 degrees of freedom, so E|d|^2 = 3 median|d|^2 / 2.366."""
    return float(np.sqrt(3.0 * np.median(np.asarray(deviations, np.float64) ** 2) / CHI2_3_MEDIAN))


def pose_errors(camera_from_base: F64, truth_camera_from_base: F64) -> tuple[float, float]:
    """(camera position error in mm, rotation error in degrees) of an estimate against the truth."""
    def centre(m: F64) -> F64:
        return -m[:3, :3].T @ m[:3, 3]

    error_m = float(np.linalg.norm(centre(camera_from_base) - centre(truth_camera_from_base)))
    return 1000.0 * error_m, float(np.degrees(rotation_angle_between(camera_from_base[:3, :3],
                                                                     truth_camera_from_base[:3, :3])))


def base_translation_error(camera_from_base: F64, truth_camera_from_base: F64) -> float:
    """How far (mm) the estimate puts the robot base from where the camera truly sees it: the translation of
    camera_from_base, the usual PnP translation error. A rotation error about the base moves the camera centre
    (`pose_errors`) by the angle times the distance, but not this."""
    return 1000.0 * float(np.linalg.norm(camera_from_base[:3, 3] - truth_camera_from_base[:3, 3]))
