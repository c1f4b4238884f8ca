"""Calibration measured on sequences whose camera is known (thesis 3.4 and 5.x): translation and rotation
error and reprojection error over the number of frames used, for ground-truth pixels plus Gaussian noise
and for the pose network's keypoints.

A sequence's camera is static and its labels record the joint angles, so every frame gives 2D-3D
correspondences: 3D from forward kinematics of the angles (never the labels' 3D), 2D from the source.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np
from tqdm import tqdm

from ropose.calib.config import CalibrateConfig, TagConfig
from ropose.calib.kinematics import ForwardKinematics
from ropose.calib.lens import Lens
from ropose.calib.plots import draw_corners
from ropose.calib.pnp import CalibrationError, Correspondences, base_translation_error, pose_errors, solve
from ropose.calib.tag import TagDetector, TagPainter, tag_keypoints, tag_points
from ropose.dataset.frame import SplitReader
from ropose.geometry import transform_points
from ropose.structures import CameraIntrinsics, Category, Visibility


@dataclass(frozen=True)
class CalibrationSequence:
    """One static camera's frames: base-frame keypoints by forward kinematics, the labels' pixels and
    in-image flags, the true camera_from_base, the intrinsics."""

    name: str
    points: list[np.ndarray]
    pixels: list[np.ndarray]
    in_image: list[np.ndarray]
    truth: np.ndarray
    intrinsics: CameraIntrinsics
    frames: list[int]
    joints: list[np.ndarray]


def sequences(reader: SplitReader, name: str) -> list[CalibrationSequence]:
    """Every camera of a split as a calibration problem (its robot's base at the world origin, as the
    simulator puts it)."""
    fk = ForwardKinematics(reader.metadata.robot_type)
    out = []
    for camera in reader.cameras:
        pts, px, inside, idx, joints, truth = [], [], [], [], [], None
        for i in reader.indices(camera):
            label = reader.frame(camera, i).label
            robots = [r for r in label.instances_of(Category.ROBOT) if r.joint_positions and r.keypoints[0].world]
            if not robots:
                continue
            robot = robots[0]
            joints.append(np.array(robot.joint_positions))
            pts.append(fk.points(joints[-1]))
            px.append(robot.uv())
            inside.append(robot.visibility() != Visibility.OUTSIDE)
            idx.append(i)
            truth = np.linalg.inv(label.camera_pose.matrix())
        if truth is not None:
            intrinsics = reader.metadata.cameras[camera]
            out.append(CalibrationSequence(f"{name}/{camera}", pts, px, inside, truth, intrinsics, idx, joints))
    return out


def tag_sequence(seq: CalibrationSequence, fk: ForwardKinematics, cfg: TagConfig) -> CalibrationSequence:
    """The same frames with the tag's four corners as the points (forward kinematics) and their true pixels."""
    points = [tag_points(fk, q, cfg) for q in seq.joints]
    pixels = [project(seq.intrinsics, transform_points(seq.truth, p)) for p in points]
    inside = [np.isfinite(p).all(axis=1) for p in pixels]
    return replace(seq, points=points, pixels=pixels, in_image=inside)


def distorted_sequence(seq: CalibrationSequence, lens: Lens) -> CalibrationSequence:
    """The same frames seen through ``lens``: pixels moved by it, the distorted camera's intrinsics."""
    pixels = [lens.pixels(p) for p in seq.pixels]
    inside = [a & lens.inside(p) for a, p in zip(seq.in_image, pixels, strict=True)]
    return replace(seq, pixels=pixels, in_image=inside, intrinsics=lens.camera)


def project(k: CameraIntrinsics, cam: np.ndarray) -> np.ndarray:
    """(N, 2) pixels with ``k``'s distortion of (N, 3) camera-frame points; NaN for points behind the camera."""
    out = cv2.projectPoints(cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k.matrix(),
                            np.asarray(k.distortion, dtype=np.float64))[0].reshape(-1, 2)
    out[cam[:, 2] <= 0] = np.nan
    return out


Finder = Callable[[np.ndarray], np.ndarray | None]


@dataclass
class Views:
    """Per view source, per frame (K, 3) keypoints (NaN: not found); and the kept frames as they were seen
    (the tag painted in, and through the lens), the tag's corners drawn where it was found."""

    keypoints: dict[str, list[np.ndarray]]
    examples: list[np.ndarray]


def view_keypoints(reader: SplitReader, seq: CalibrationSequence, painter: TagPainter, tag: TagDetector,
                   lens: Lens | None, network: Finder | None, keep: Sequence[int] = ()) -> Views:
    """The sources that see the frames of ``seq`` again: ``tag`` on the frame with the tag painted in; through
    ``lens``, ``lens_tag`` and ``lens_network`` (the networks' keypoints). ``keep``: frame positions to show."""
    camera = seq.name.split("/")[-1]
    out: dict[str, list[np.ndarray]] = {"tag": []}
    if lens is not None:
        out |= {"lens_tag": []} | ({"lens_network": []} if network is not None else {})
    k = len(seq.points[0]) if seq.points else 0
    examples = []
    for i, frame in enumerate(tqdm(seq.frames, desc=f"{seq.name}: tag and lens views", unit="frame", leave=False)):
        painted = painter.paint(reader.frame(camera, frame).rgb(), seq.joints[i], seq.truth, seq.intrinsics)
        out["tag"].append(tag_keypoints(tag(painted)))
        seen = [painted]
        if lens is not None:
            seen.append(lens.image(painted))
            out["lens_tag"].append(tag_keypoints(tag(seen[1])))
            if network is not None:
                kp = network(seen[1])
                out["lens_network"].append(np.full((k, 3), np.nan) if kp is None else kp)
        if i in keep:
            examples += [draw_corners(im, out[name][-1]) for im, name in zip(seen, ("tag", "lens_tag"), strict=False)]
    return Views(out, examples)


def detection_rate(keypoints: list[np.ndarray]) -> float:
    """Share of frames with any keypoint found."""
    return float(np.mean([np.isfinite(k).all(axis=1).any() for k in keypoints])) if keypoints else float("nan")


Source = Callable[[CalibrationSequence, np.ndarray, np.random.Generator], list[np.ndarray]]


def ground_truth_source(noise_px: float) -> Source:
    """The labels' pixels plus N(0, noise_px) per axis, confidence 1 inside the image."""
    def keypoints(seq: CalibrationSequence, frames: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
        return [np.concatenate([seq.pixels[f] + rng.normal(0, noise_px, seq.pixels[f].shape),
                                np.where(seq.in_image[f], 1.0, np.nan)[:, None]], axis=1) for f in frames]
    return keypoints


def errors_over_frames(seqs: Sequence[CalibrationSequence], source: Source, cfg: CalibrateConfig, seed: int,
                       desc: str = "calibrations") -> dict[int, dict[str, float]]:
    """Per frame count: median camera-centre translation (mm), the base's translation in the camera frame (mm,
    `base_translation_error`), rotation (deg) and reprojection (px) errors over sequences and trials, and the
    share of attempts that failed (fewer than 4 usable points, no consensus); and, where
    there are several cameras, the median error of the camera-to-camera poses that follow from each trial's
    calibrations (`pair_errors`). ``desc`` names the progress bar."""
    rng = np.random.default_rng(seed)
    out = {}
    solves = sum(cfg.trials for n in cfg.frames for seq in seqs if n <= len(seq.points))
    bar = tqdm(total=solves, desc=desc, unit="solve", leave=False)
    for n in cfg.frames:
        mm, deg, base_mm, rmse, failed, tries = [], [], [], [], 0, 0
        found: dict[str, list[np.ndarray | None]] = {}
        for seq in seqs:
            if n > len(seq.points):
                continue
            found[seq.name] = []
            for _ in range(cfg.trials):
                frames = rng.choice(len(seq.points), n, replace=False)
                kps = source(seq, frames, rng)
                corr = Correspondences.of_frames([seq.points[f] for f in frames], kps)
                tries += 1
                bar.update()
                try:
                    cal = solve(corr, seq.intrinsics, cfg.pnp.model_copy(update={"bootstrap": 0}))
                except CalibrationError:
                    failed += 1
                    found[seq.name].append(None)
                    continue
                found[seq.name].append(cal.camera_from_base)
                t, r = pose_errors(cal.camera_from_base, seq.truth)
                mm.append(t)
                deg.append(r)
                base_mm.append(base_translation_error(cal.camera_from_base, seq.truth))
                rmse.append(cal.rmse_px)
        if tries:
            out[n] = {"translation_mm": float(np.median(mm)) if mm else float("nan"),
                      "base_translation_mm": float(np.median(base_mm)) if base_mm else float("nan"),
                      "rotation_deg": float(np.median(deg)) if deg else float("nan"),
                      "reprojection_px": float(np.median(rmse)) if rmse else float("nan"),
                      "failed": failed / tries, "attempts": tries}
            pairs = pair_errors({s.name: s.truth for s in seqs}, found)
            if pairs:
                out[n] |= {"pair_translation_mm": float(np.median([p[0] for p in pairs])),
                           "pair_rotation_deg": float(np.median([p[1] for p in pairs])), "pairs": len(pairs)}
    bar.close()
    return out


def pair_errors(truth: dict[str, np.ndarray], found: dict[str, list[np.ndarray | None]]) -> list[tuple[float, float]]:
    """Camera-to-camera errors (mm, deg) of every pair of cameras and every trial both calibrated: the pose of
    camera b in camera a's frame, from the two calibrations to the shared robot base, against the truth's.
    The seq_* cameras all look at one robot base at the world origin, so any two are such a pair."""
    out = []
    names = sorted(found)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            for ca, cb in zip(found[a], found[b], strict=False):
                if ca is None or cb is None:
                    continue
                est, true = ca @ np.linalg.inv(cb), truth[a] @ np.linalg.inv(truth[b])  # a_from_b
                out.append(pose_errors(est, true))
    return out


def fixed_source(keypoints: dict[str, list[np.ndarray]]) -> Source:
    """Keypoints found once per frame (e.g. by the networks), looked up by sequence name."""
    def pick(seq: CalibrationSequence, frames: np.ndarray, rng: np.random.Generator) -> list[np.ndarray]:
        return [keypoints[seq.name][f] for f in frames]
    return pick


def network_keypoints(reader: SplitReader, seq: CalibrationSequence, find: Callable[[np.ndarray], np.ndarray | None],
                      min_score: float) -> list[np.ndarray]:
    """Per frame of ``seq``, the (K, 3) keypoints ``find`` gives for its image (the most confident robot),
    those under ``min_score`` set to NaN (left out); all NaN where it found no robot."""
    camera = seq.name.split("/")[-1]
    out = []
    for i, frame in enumerate(seq.frames):
        kp = find(reader.frame(camera, frame).rgb())
        if kp is None:
            kp = np.full((len(seq.points[i]), 3), np.nan)
        kp = kp.copy()
        kp[kp[:, 2] < min_score] = np.nan
        out.append(kp)
    return out
