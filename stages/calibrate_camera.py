"""`ropose calibrate-camera SOURCE`: a user's static camera calibrated to the robot base from a recording and its
joint log, with the pose network's keypoints (no marker), pixels clicked by hand, or an AprilTag on the flange;
writes the calibration file `ropose label-recording` reads (not a DVC stage: the `calibrate` stage measures the
method on simulated sequences; the library: ropose/calib/camera.py)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial
from itertools import islice
from pathlib import Path

import numpy as np

from pipeline.params import load_params
from pipeline.paths import DETECTOR_MODEL, MODEL_FILE, POSE_MODEL
from ropose.app.source import SourceFrame, open_source
from ropose.calib.camera import (
    Gathered,
    Keypoints,
    calibrate,
    calibration_file,
    check_clicked_images,
    gather,
    network_finder,
    read_clicked,
    size_checked,
)
from ropose.calib.config import CalibrateConfig, CameraCalibration, LabelConfig
from ropose.calib.kinematics import ForwardKinematics
from ropose.calib.recording import read_intrinsics, read_joint_log
from ropose.calib.tag import TagDetector, tag_keypoints, tag_points
from ropose.detect.predict import Detector
from ropose.errors import DataError, RoposeError
from ropose.io import atomic_write_model
from ropose.pose.predict import PoseEstimator
from ropose.sim.robots import ROBOTS
from ropose.skeleton import get_skeleton


def spread(frames: Iterator[SourceFrame], count: int | None, wanted: int) -> Iterator[SourceFrame]:
    """At most ``wanted`` frames, evenly spaced where the count is known (a static camera's neighbours add
    little), else the first ones."""
    if count is None:
        return islice(frames, wanted)
    step = max(1, count // wanted)
    return islice((f for f in frames if f.index % step == 0), wanted)


@dataclass(frozen=True)
class Settings:
    label: LabelConfig
    calibrate: CalibrateConfig
    device: str = "auto"
    seed: int = 0


def settings(params_file: Path) -> Settings:
    """params.yaml's `label_recording`, `calibrate` and run settings; the library's defaults without one (the
    command also works outside a checkout)."""
    if not params_file.is_file():
        return Settings(LabelConfig(), CalibrateConfig())
    p = load_params(params_file)
    return Settings(p.label_recording, p.calibrate, p.run.device, p.run.seed)


def run(source: str, joints: Path, intrinsics: Path, out: Path, params: Settings, root: Path,
        clicked: Path | None = None, detector: Path | None = None, pose: Path | None = None, frames: int = 50,
        fps: float | None = None, start: float = 0.0, tag: bool = False) -> tuple[CameraCalibration, Gathered]:
    label_cfg, cal_cfg = params.label, params.calibrate
    k = read_intrinsics(intrinsics)
    fk = ForwardKinematics(label_cfg.robot)
    log = read_joint_log(joints, fk.dof)
    if tag and clicked is not None:
        raise RoposeError("calibrate-camera: --tag and --clicked are two sources of 2D points; pass one")
    stream = open_source(source)
    points: Callable[[np.ndarray], np.ndarray] = fk.points
    table: dict[str, Keypoints] = {}
    seen: list[str] = []  # the recording's frame names, for clicks on images it lacks
    if tag:
        detect = TagDetector(cal_cfg.tag)

        def find(frame: SourceFrame) -> Keypoints | None:
            return None if frame.image is None else tag_keypoints(detect(frame.image))

        points = partial(tag_points, fk, cfg=cal_cfg.tag)
        picked: Iterator[SourceFrame] = spread(iter(stream), stream.count, frames)
        name = "tag"
    elif clicked is not None:
        table = read_clicked(clicked, get_skeleton(ROBOTS[label_cfg.robot].skeleton))

        def find(frame: SourceFrame) -> Keypoints | None:
            return table.get(frame.name)

        def matched(frames: Iterator[SourceFrame]) -> Iterator[SourceFrame]:
            for f in frames:
                seen.append(f.name)
                if f.name in table:
                    yield f

        picked = matched(iter(stream))
        name = "clicked"
    else:
        det_file, pose_file = detector or root / DETECTOR_MODEL / MODEL_FILE, pose or root / POSE_MODEL / MODEL_FILE
        for path in (det_file, pose_file):
            if not path.is_file():
                raise DataError(path, "model file is missing (train the pipeline, or pass --clicked pixels)")
        est = PoseEstimator.load(pose_file, params.device)
        net = network_finder(Detector.load(det_file, params.device, single_view=True), est,
                             est.card.decode.threshold)

        def find(frame: SourceFrame) -> Keypoints | None:
            return None if frame.image is None else net(frame.image)

        picked = spread(iter(stream), stream.count, frames)
        name = "network"
    gathered = gather(size_checked(picked, k, intrinsics), log, points, find, label_cfg.max_gap_s,
                      fps or stream.fps, start)
    if clicked is not None:
        check_clicked_images(clicked, table, seen)
    pnp = cal_cfg.pnp.model_copy(update={"seed": params.seed})
    result = calibration_file(calibrate(gathered, k, pnp), name, len(gathered.points), cal_cfg.flag_rmse_px,
                              cal_cfg.flag_position_std_m, k)
    atomic_write_model(out, result)
    return result, gathered
