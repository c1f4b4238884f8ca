"""Calibration from keypoints: the true pose back from exact correspondences, noise bounded, distortion
handled, degenerate input refused by name."""

from __future__ import annotations

import contextlib

import cv2
import numpy as np
import pytest

from ropose.calib.config import PnPConfig
from ropose.calib.kinematics import ForwardKinematics
from ropose.calib.pnp import (
    CalibrationError,
    Correspondences,
    _rms_spread,
    base_translation_error,
    distinct_places,
    pose_errors,
    select,
    solve,
)
from ropose.errors import RoposeError
from ropose.geometry import look_at_rotation
from ropose.structures import CameraIntrinsics

K = CameraIntrinsics(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)


def camera_from_base(eye: tuple[float, float, float]) -> np.ndarray:
    world_from_camera = np.eye(4)
    world_from_camera[:3, :3] = look_at_rotation(np.array(eye), np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 1.0]))
    world_from_camera[:3, 3] = eye
    return np.linalg.inv(world_from_camera)


def project(points: np.ndarray, pose: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
    rvec = cv2.Rodrigues(pose[:3, :3])[0]
    dist = np.asarray(k.distortion, dtype=np.float64)
    return cv2.projectPoints(points, rvec, pose[:3, 3], k.matrix(), dist)[0].reshape(-1, 2)


@pytest.fixture(scope="module")
def arm_points() -> list[np.ndarray]:
    fk = ForwardKinematics("ur10")
    rng = np.random.default_rng(0)
    return [fk.points(rng.uniform(-1.5, 1.5, fk.dof)) for _ in range(30)]


def correspondences(arm_points: list[np.ndarray], pose: np.ndarray, k: CameraIntrinsics, noise: float = 0.0,
                    seed: int = 0) -> Correspondences:
    rng = np.random.default_rng(seed)
    kps = [np.concatenate([project(p, pose, k) + rng.normal(0, noise, (len(p), 2)), np.ones((len(p), 1))], axis=1)
           for p in arm_points]
    return Correspondences.of_frames(arm_points, kps)


def test_forward_kinematics_has_seven_keypoints_from_the_base() -> None:
    fk = ForwardKinematics("ur10")
    p = fk.points(np.zeros(fk.dof))
    assert p.shape == (7, 3) and np.allclose(p[0], 0) and np.linalg.norm(p[-1]) > 1.0
    with pytest.raises(ValueError, match="6 finite joint angles"):
        fk.points(np.zeros(5))
    with pytest.raises(RoposeError, match="unknown robot"):
        ForwardKinematics("kuka")


@pytest.mark.parametrize("distortion", [[], [-0.25, 0.08, 0.001, -0.001, 0.0]])
def test_exact_correspondences_give_the_true_pose(arm_points: list[np.ndarray], distortion: list[float]) -> None:
    k = K.model_copy(update={"distortion": distortion})
    truth = camera_from_base((3.0, -2.0, 1.8))
    cal = solve(correspondences(arm_points, truth, k), k, PnPConfig())
    mm, deg = pose_errors(cal.camera_from_base, truth)
    assert mm < 0.1 and deg < 0.01 and cal.rmse_px < 1e-3 and cal.inliers == cal.used == 30 * 7  # all kept


def test_noise_is_bounded_and_reported_and_more_frames_help(arm_points: list[np.ndarray]) -> None:
    truth = camera_from_base((2.5, 1.5, 1.2))
    errors = {}
    for frames in (2, 30):
        trials = [pose_errors(solve(correspondences(arm_points[:frames], truth, K, 1.0, s), K,
                                    PnPConfig(bootstrap=0)).camera_from_base, truth)[0] for s in range(5)]
        errors[frames] = float(np.median(trials))
    assert errors[30] < errors[2] and errors[30] < 30.0  # mm, at 1 px
    cal = solve(correspondences(arm_points, truth, K, 1.0), K, PnPConfig())
    assert 0.5 < cal.rmse_px < 2.0 and np.isfinite(cal.position_std_m) and cal.position_std_m > 0


def test_the_bootstrap_spread_is_the_3d_rms_spread_over_noise_draws(arm_points: list[np.ndarray]) -> None:
    """The 3D RMS, as every other error here is a 3D norm and flag_position_std_m is compared with it (the per-axis
    sigma it was made the flag fire at twice the spread)."""
    truth = camera_from_base((2.5, 1.5, 1.2))
    centres = []
    for s in range(40):
        m = solve(correspondences(arm_points, truth, K, 1.0, s), K, PnPConfig(bootstrap=0)).camera_from_base
        centres.append(-m[:3, :3].T @ m[:3, 3])
    rms_3d = float(np.sqrt(np.sum(np.var(np.array(centres), axis=0))))
    reported = solve(correspondences(arm_points, truth, K, 1.0), K, PnPConfig()).position_std_m
    assert 0.6 * rms_3d < reported < 1.6 * rms_3d, (reported, rms_3d)


def test_rms_spread_recovers_a_gaussian_3d_rms() -> None:
    deviations = np.random.default_rng(0).normal(0, 0.01, (20000, 3))
    assert _rms_spread(np.linalg.norm(deviations, axis=1)) == pytest.approx(0.01 * np.sqrt(3), rel=0.03)


def test_repeats_of_one_place_are_one_place() -> None:
    pts = np.array([[0, 0, 0], [0.0004, 0, 0], [1, 0, 0], [0, 0, 0.0003], [1, 0.0002, 0]])
    labels = distinct_places(pts)
    assert len(set(labels.tolist())) == 2 and labels[0] == labels[1] == labels[3] and labels[2] == labels[4]


def test_a_static_arms_repeated_errors_are_not_averaged_away() -> None:
    """One arm pose over 50 frames with a fixed 2 px error per keypoint: the frames repeat one error, so the spread
    must be that of 7 places, not of 350 independent points (before: 5.4 mm reported, 96.5 mm true error)."""
    truth = camera_from_base((4.0, 1.5, 1.5))
    rng = np.random.default_rng(5)
    arm = rng.uniform([-0.6, -0.6, 0], [0.6, 0.6, 1.4], (7, 3))
    errors, spreads = [], []
    for s in range(8):
        view = project(arm, truth, K) + rng.normal(0, 2.0, (7, 2))
        pts, px = np.tile(arm, (50, 1)), np.tile(view, (50, 1)) + rng.normal(0, 0.2, (350, 2))
        cal = solve(Correspondences(pts, px, np.ones(350), np.repeat(np.arange(50), 7)), K, PnPConfig(seed=s))
        assert cal.inliers == 350 and cal.distinct_points == 7
        errors.append(pose_errors(cal.camera_from_base, truth)[0])
        spreads.append(1000 * cal.position_std_m)
    assert np.median(spreads) > 0.5 * np.median(errors), (spreads, errors)


def test_outliers_are_left_out_by_ransac(arm_points: list[np.ndarray]) -> None:
    truth = camera_from_base((3.0, 2.0, 1.5))
    corr = correspondences(arm_points, truth, K)
    wrong = np.random.default_rng(1).random(len(corr)) < 0.2
    corr.pixels[wrong] += 60.0
    cal = solve(corr, K, PnPConfig(max_points=200))
    assert pose_errors(cal.camera_from_base, truth)[0] < 1.0 and cal.inliers < cal.used


def test_selection_keeps_the_best_rated_points_apart() -> None:
    pts = np.array([[0, 0, 0], [0.01, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0], [1, 1, 1], [2, 2, 2.0]])
    corr = Correspondences(pts, np.zeros((7, 2)), np.array([0.5, 0.9, 0.8, 0.2, 0.1, 0.7, 0.6]), np.zeros(7, int))
    kept = select(corr, PnPConfig(max_points=4, min_spacing_m=0.05, min_confidence=0.15))
    assert kept.confidence.tolist() == [0.9, 0.8, 0.7, 0.6]  # 0.5 is 1 cm from 0.9; 0.1 under the floor


def test_degenerate_input_is_refused(arm_points: list[np.ndarray]) -> None:
    truth = camera_from_base((3.0, 0.0, 1.5))
    few = correspondences(arm_points[:1], truth, K)[np.arange(3)]
    with pytest.raises(CalibrationError, match="at least 4"):
        solve(few, K, PnPConfig())
    line = np.stack([np.linspace(0, 1, 8), np.zeros(8), np.zeros(8)], axis=1)
    on_line = Correspondences(line, project(line, truth, K), np.ones(8), np.zeros(8, int))
    with pytest.raises(CalibrationError, match="one line"):
        solve(on_line, K, PnPConfig(min_spacing_m=0.0))


PLANE = np.c_[np.zeros(20), np.random.default_rng(1).uniform(-0.8, 0.8, 20),
              np.random.default_rng(2).uniform(0, 1.5, 20)]  # the arm moving in one vertical plane
TAG = np.array([[-0.1, 0.1, 0.8], [0.1, 0.1, 0.8], [0.1, -0.1, 0.8], [-0.1, -0.1, 0.8]])


def test_coplanar_points_give_the_true_pose() -> None:
    """OpenCV 5.0's EPnP alone put this camera 2.8 m off (through solve: 2.3 m, 11 of 20 inliers)."""
    truth = camera_from_base((3.0, 1.0, 1.5))
    cal = solve(Correspondences(PLANE, project(PLANE, truth, K), np.ones(20), np.zeros(20, int)), K, PnPConfig())
    mm, deg = pose_errors(cal.camera_from_base, truth)
    assert mm < 0.1 and deg < 0.01 and cal.inliers == 20 and not cal.ambiguous, (mm, deg, cal)


def test_a_static_tag_takes_the_better_of_the_planes_two_poses() -> None:
    """4 corners over 10 frames, 0.5 px noise: before, 2 of 10 trials took the mirrored pose (6 m, 155 deg off)."""
    truth = camera_from_base((3.0, 1.0, 1.5))
    pts = np.tile(TAG, (10, 1))
    for s in range(10):
        px = project(pts, truth, K) + np.random.default_rng(s).normal(0, 0.5, (40, 2))
        cal = solve(Correspondences(pts, px, np.ones(40), np.repeat(np.arange(10), 4)), K, PnPConfig(bootstrap=0))
        mm, deg = pose_errors(cal.camera_from_base, truth)
        assert mm < 100 and deg < 2 and cal.distinct_points == 4, (s, mm, deg)


def test_a_plane_whose_two_poses_fit_alike_is_reported() -> None:
    """One frame of a tag, 0.5 px noise: its mirrored pose reprojects at 0.47 px, the chosen one at 0.43 px."""
    truth = camera_from_base((3.0, 1.0, 1.5))
    px = project(TAG, truth, K) + np.random.default_rng(2).normal(0, 0.5, (4, 2))
    cal = solve(Correspondences(TAG, px, np.ones(4), np.zeros(4, int)), K, PnPConfig(bootstrap=0))
    assert cal.ambiguous and cal.alternative_rmse_px < 1.5 * cal.rmse_px


def test_a_turn_about_the_base_moves_the_camera_centre_but_not_the_base_in_the_camera() -> None:
    truth = np.eye(4)
    truth[:3, 3] = [0.0, 0.0, 4.0]  # the base 4 m in front of the camera
    turned = truth.copy()
    turned[:3, :3] = cv2.Rodrigues(np.array([0.0, np.radians(0.1), 0.0]))[0]  # 0.1 deg about the camera's y
    centre_mm, deg = pose_errors(turned, truth)
    assert deg == pytest.approx(0.1) and centre_mm == pytest.approx(4000 * np.radians(0.1), rel=1e-3)  # ~7 mm
    assert base_translation_error(turned, truth) == pytest.approx(0.0, abs=1e-9)
    shifted = truth.copy()
    shifted[2, 3] += 0.003
    assert base_translation_error(shifted, truth) == pytest.approx(3.0)


def test_points_opencv_refuses_are_a_calibration_error_or_a_pose_never_a_crash() -> None:
    """The ci DAG met this: SQPnP asserts on 3D points nearly on one spot (variance under its threshold)."""
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.0015, 0.0015, (12, 3))  # all within 3 mm: SQPnP refuses them
    k = CameraIntrinsics(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)
    pixels = cv2.projectPoints(points, np.zeros(3), np.array([0.0, 0.0, 1.0]), k.matrix(), None)[0].reshape(-1, 2)
    with pytest.raises(cv2.error):
        cv2.solvePnP(points, pixels, k.matrix(), None, flags=cv2.SOLVEPNP_SQPNP)
    corr = Correspondences(points, pixels + rng.normal(0, 0.5, pixels.shape), np.ones(12), np.zeros(12, int))
    with contextlib.suppress(CalibrationError):  # either is fine; a cv2.error is not
        solve(corr, k, PnPConfig(bootstrap=0))


def banded_correspondences(arm_points: list[np.ndarray], pose: np.ndarray, seed: int) -> Correspondences:
    """The arm's points with the pose network's kind of noise: confidence 0.75 points 4 px off, 0.95 points 0.5 px."""
    corr = correspondences(arm_points, pose, K, seed=seed)
    rng = np.random.default_rng(seed)
    sure = rng.random(len(corr)) < 0.5
    confidence = np.where(sure, 0.95, 0.75)
    pixels = corr.pixels + rng.normal(0, 1, corr.pixels.shape) * np.where(sure, 0.5, 4.0)[:, None]
    return Correspondences(corr.points, pixels, confidence, corr.frame)


def test_confidence_bands_weight_the_sure_points_up(arm_points: list[np.ndarray]) -> None:
    """Half the points 8x as precise, and rated so: weighting by each band's residual spread (no truth needed) beats
    the unweighted refinement, over 12 draws."""
    truth = camera_from_base((4.0, 2.0, 1.5))
    weighted, plain = [], []
    for seed in range(12):
        corr = banded_correspondences(arm_points, truth, seed)
        weighted.append(pose_errors(solve(corr, K, PnPConfig(bootstrap=0)).camera_from_base, truth)[0])
        plain.append(pose_errors(solve(corr, K, PnPConfig(bootstrap=0, confidence_bands=1)).camera_from_base,
                                 truth)[0])
    assert np.median(weighted) < 0.7 * np.median(plain), (weighted, plain)


def test_equal_confidences_are_not_reweighted(arm_points: list[np.ndarray]) -> None:
    """Given pixels (all rated 1): the same pose with the bands as without."""
    truth = camera_from_base((3.0, -2.0, 1.0))
    corr = correspondences(arm_points, truth, K, noise=1.0, seed=3)
    a = solve(corr, K, PnPConfig(bootstrap=0)).camera_from_base
    b = solve(corr, K, PnPConfig(bootstrap=0, confidence_bands=1)).camera_from_base
    np.testing.assert_array_equal(a, b)
