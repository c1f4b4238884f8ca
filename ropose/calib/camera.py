"""Calibrating a user's camera from a recording: the 2D keypoints of some of its frames (the pose network's, or
pixels clicked by hand), the 3D ones by forward kinematics of the joint angles logged nearest each frame, one
solve over all of them (`ropose.calib.pnp.solve`), and the result as the calibration file that
`ropose label-recording` reads, flagged where it should not be trusted."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import Field

from ropose.app.source import SourceFrame
from ropose.calib.config import CameraCalibration, PnPConfig
from ropose.calib.pnp import Calibration, CalibrationError, Correspondences, solve
from ropose.calib.recording import JointLog, check_intrinsics, frame_time
from ropose.detect.predict import Detector
from ropose.errors import DataError
from ropose.io import read_model
from ropose.pose.predict import PoseEstimator
from ropose.skeleton import Skeleton
from ropose.structures import CameraIntrinsics, Strict

Keypoints = np.ndarray  # (K, 3) x, y, confidence; NaN rows: not found


class ClickedFrame(Strict):
    """One frame's hand-clicked pixels: which image (its file name, as the recording names it) and, per
    joint name, its (u, v); joints not clicked are left out."""

    image: str
    pixels: dict[str, tuple[float, float]] = Field(min_length=1)


class ClickedFile(Strict):
    frames: list[ClickedFrame] = Field(min_length=1)


def read_clicked(path: Path, skeleton: Skeleton) -> dict[str, Keypoints]:
    """Per image name, its (K, 3) keypoints with confidence 1 (NaN where not clicked); a joint name the
    skeleton does not have names the file and field."""
    clicked = read_model(path, ClickedFile)
    out: dict[str, Keypoints] = {}
    for i, frame in enumerate(clicked.frames):
        if frame.image in out:  # a second entry would silently replace the first's clicks
            raise DataError(path, f"image '{frame.image}' is clicked twice", field=f"frames.{i}.image")
        kp = np.full((skeleton.num_keypoints, 3), np.nan)
        for name, (u, v) in frame.pixels.items():
            if name not in skeleton.keypoints:
                known = ", ".join(skeleton.keypoints)
                raise DataError(path, f"no joint '{name}' in the {skeleton.name} skeleton ({known})",
                                field=f"frames.{i}.pixels.{name}")
            kp[skeleton.index(name)] = (u, v, 1.0)
        out[frame.image] = kp
    return out


def check_clicked_images(path: Path, clicked: dict[str, Keypoints], seen: Iterable[str]) -> None:
    """Refuse clicks on images the recording does not have (``seen``: its frames' names), naming the first's entry:
    dropped silently, 4 misspelt names of 6 calibrated from 2 frames."""
    names = set(seen)
    missing = [(i, name) for i, name in enumerate(clicked) if name not in names]
    if missing:
        listed = ", ".join(f"'{n}'" for _, n in missing[:8]) + (", ..." if len(missing) > 8 else "")
        like = f" (its images are named like '{min(names)}')" if names else " (it has no frames)"
        raise DataError(path, f"{len(missing)} of {len(clicked)} clicked images are not in the recording{like}: "
                        f"{listed}", field=f"frames.{missing[0][0]}.image")


@dataclass
class Gathered:
    """Per used frame its base-frame points and keypoints; frames unreadable, without a joint sample, and without
    keypoints."""

    points: list[np.ndarray]
    keypoints: list[Keypoints]
    unreadable: int = 0
    no_joints: int = 0
    no_keypoints: int = 0


def gather(frames: Iterable[SourceFrame], log: JointLog, points: Callable[[np.ndarray], np.ndarray],
           find: Callable[[SourceFrame], Keypoints | None], max_gap: float, fps: float | None = None,
           start: float = 0.0) -> Gathered:
    """The correspondences' ingredients: ``find`` gives a frame's keypoints (or None), ``points`` the 3D ones in
    the base frame from the joint sample nearest its time (forward kinematics: `ForwardKinematics.points`, or the
    tag's corners)."""
    out = Gathered([], [])
    for frame in frames:
        if frame.image is None and frame.label is None:
            out.unreadable += 1
            continue
        q = log.nearest(frame_time(frame, fps, start), max_gap)
        if q is None:
            out.no_joints += 1
            continue
        kp = find(frame)
        if kp is None or not np.isfinite(kp).all(axis=1).any():
            out.no_keypoints += 1
            continue
        out.points.append(points(q))
        out.keypoints.append(kp)
    return out


def size_checked(frames: Iterable[SourceFrame], intrinsics: CameraIntrinsics, source: Path
                 ) -> Iterator[SourceFrame]:
    """The frames, the first readable one's size checked against the intrinsics (named by ``source``): intrinsics
    for 320x240 on 160x120 images put the camera 8 m off at an RMSE of 0.13 px."""
    checked = False
    for frame in frames:
        if not checked and frame.image is not None:
            check_intrinsics(intrinsics, frame.image, source)
            checked = True
        yield frame


def calibrate(gathered: Gathered, intrinsics: CameraIntrinsics, cfg: PnPConfig) -> Calibration:
    """One solve over every gathered frame (a `CalibrationError` names why it cannot be done)."""
    if not gathered.points:
        raise CalibrationError(f"no frame to calibrate from ({gathered.unreadable} unreadable, {gathered.no_joints} "
                               f"without a joint sample in time, {gathered.no_keypoints} without keypoints)")
    return solve(Correspondences.of_frames(gathered.points, gathered.keypoints), intrinsics, cfg)


MIN_TRUSTED_INLIERS = 6  # distinct places: fewer fit a pose's 6 degrees of freedom nearly exactly, proving nothing


def calibration_file(cal: Calibration, source: str, frames: int, flag_rmse_px: float,
                     flag_position_std_m: float, intrinsics: CameraIntrinsics | None = None) -> CameraCalibration:
    """What `ropose label-recording` reads, with the solve's quality; flagged where the reprojection error or
    the bootstrap spread is above its threshold, where a plane's two poses fit about equally, or where the solve
    cannot be judged (under ``MIN_TRUSTED_INLIERS`` distinct 3D places fit a pose almost exactly, however many
    frames repeat them, and then no spread is measured either)."""
    def finite(x: float) -> float | None:
        return x if math.isfinite(x) else None

    reasons = []
    if cal.rmse_px > flag_rmse_px:
        reasons.append(f"reprojection RMSE {cal.rmse_px:.2f} px > {flag_rmse_px} px")
    if math.isfinite(cal.position_std_m) and cal.position_std_m > flag_position_std_m:
        reasons.append(f"camera position spread {cal.position_std_m * 1000:.0f} mm > "
                       f"{flag_position_std_m * 1000:.0f} mm")
    if cal.ambiguous:
        reasons.append(f"two poses fit the planar points about equally (RMSE {cal.rmse_px:.2f} px and "
                       f"{cal.alternative_rmse_px:.2f} px): move the arm out of one plane")
    if cal.distinct_points < MIN_TRUSTED_INLIERS:
        reasons.append(f"only {cal.distinct_points} distinct 3D points among the {cal.inliers} inliers (a pose has "
                       f"6 degrees of freedom; at least {MIN_TRUSTED_INLIERS} to judge it: move the arm)")
    elif not math.isfinite(cal.position_std_m):
        reasons.append("no bootstrap spread measured (calibrate.pnp.bootstrap: 0)")
    return CameraCalibration(camera_from_base=cal.camera_from_base.tolist(), source=source, frames=frames,
                             rmse_px=cal.rmse_px, inliers=cal.inliers, distinct_points=cal.distinct_points,
                             used=cal.used, position_std_m=finite(cal.position_std_m),
                             rotation_std_deg=finite(cal.rotation_std_deg), flagged="; ".join(reasons) or None,
                             intrinsics=intrinsics)


def network_finder(detector: Detector, estimator: PoseEstimator, min_score: float) -> Callable[[np.ndarray],
                                                                                                Keypoints | None]:
    """An image's keypoints by the networks: the detector's most confident robot through the pose network,
    keypoints under ``min_score`` set to NaN (left out); None where no robot was found."""
    def find(image: np.ndarray) -> Keypoints | None:
        robots = detector.predict([image])[0].of("robot")
        if not len(robots):
            return None
        best = robots[np.array([int(np.argmax(robots.scores))])]
        kp = estimator.predict([image], [best])[0].keypoints[0].copy()  # type: ignore[index]
        kp[kp[:, 2] < min_score] = np.nan
        return kp
    return find
