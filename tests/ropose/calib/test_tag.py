"""The AprilTag on the flange: rendered onto frames by the simulator, found by OpenCV where forward kinematics
puts its corners, and a camera calibrated from it, by the library and by `ropose calibrate-camera --tag`."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from pipeline.cli import app
from ropose.app.source import open_source
from ropose.calib.camera import calibrate, gather
from ropose.calib.config import TagConfig
from ropose.calib.evaluate import project
from ropose.calib.kinematics import ForwardKinematics
from ropose.calib.pnp import Correspondences, PnPConfig, pose_errors, solve
from ropose.calib.recording import read_joint_log
from ropose.calib.tag import TagDetector, TagPainter, tag_points
from ropose.geometry import invert_transform, look_at_rotation, make_transform, transform_points
from ropose.structures import CameraIntrinsics

K = CameraIntrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5)
CFG = TagConfig()


@pytest.fixture(scope="module")
def frames() -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """A static camera 2 m from the base and 8 joint states whose flange faces it: camera_from_base, the
    angles, and the frames (grey, the arm's plate painted in)."""
    fk = ForwardKinematics("ur10")
    eye, target = np.array([2.2, 0.4, 1.0]), np.array([0.5, 0.0, 0.6])
    camera_from_base = invert_transform(make_transform(look_at_rotation(eye, target, np.array([0, 0, 1.0])), eye))
    rng = np.random.default_rng(3)
    painter, qs, images = TagPainter("ur10", CFG), [], []
    while len(qs) < 8:
        q = rng.uniform(-np.pi, np.pi, 6) * np.array([0.3, 0.4, 0.6, 1, 1, 1]) + np.array([0, -1.2, 1.2, 0, 0, 0])
        flange = fk.link_pose(q, CFG.link)
        facing = flange[:3, 2] @ (eye - flange[:3, 3]) / np.linalg.norm(eye - flange[:3, 3])
        uv = project(K, transform_points(camera_from_base, tag_points(fk, q, CFG)))
        if facing > 0.7 and np.isfinite(uv).all() and (uv > 10).all() and (uv < [K.width - 10, K.height - 10]).all():
            qs.append(q)
            images.append(painter.paint(np.full((K.height, K.width, 3), 90, np.uint8), q, camera_from_base, K))
    painter.close()
    return camera_from_base, qs, images


def test_the_tag_is_found_where_forward_kinematics_puts_its_corners(frames) -> None:  # type: ignore[no-untyped-def]
    camera_from_base, qs, images = frames
    fk, detect = ForwardKinematics("ur10"), TagDetector(CFG)
    errors = []
    for q, image in zip(qs, images, strict=True):
        found = detect(image)
        if found is None:  # the arm in front of the plate (as in 3 of these 8)
            continue
        errors.append(np.linalg.norm(found - project(K, transform_points(camera_from_base, tag_points(fk, q, CFG))),
                                     axis=1))
    assert len(errors) >= 4 and np.median(errors) < 0.5 and np.max(errors) < 1.5, errors  # measured: median 0.3 px
    assert TagDetector(CFG.model_copy(update={"id": 1}))(images[0]) is None  # another id is not this tag


def test_the_tag_alone_calibrates_the_camera(frames) -> None:  # type: ignore[no-untyped-def]
    camera_from_base, qs, images = frames
    fk, detect = ForwardKinematics("ur10"), TagDetector(CFG)
    found = [detect(im) for im in images]
    corr = [np.concatenate([c, np.ones((4, 1))], axis=1) if c is not None else np.full((4, 3), np.nan) for c in found]
    cal = solve(Correspondences.of_frames([tag_points(fk, q, CFG) for q in qs], corr), K, PnPConfig(bootstrap=0))
    mm, deg = pose_errors(cal.camera_from_base, camera_from_base)
    assert mm < 8 and deg < 0.3 and cal.rmse_px < 1.0, (mm, deg, cal.rmse_px)  # measured: 2.1 mm, 0.09 deg


def _write_recording(root: Path, qs: list[np.ndarray], images: list[np.ndarray]) -> Path:
    (root / "images").mkdir(parents=True)
    rows = []
    for i, (q, image) in enumerate(zip(qs, images, strict=True)):
        cv2.imwrite(str(root / "images" / f"{i * 0.1:.3f}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        rows.append([i * 0.1, *q])
    with (root / "joints.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows([["time", *(f"q{i}" for i in range(6))], *rows])
    (root / "intrinsics.json").write_text(K.model_dump_json())
    return root


def _calibrate_camera(root: Path) -> object:
    return CliRunner().invoke(app, ["calibrate-camera", str(root / "images"), "--joints", str(root / "joints.csv"),
                                    "--intrinsics", str(root / "intrinsics.json"), "--tag", "--out",
                                    str(root / "calib.json"), "--params", str(root / "none.yaml")])


def test_calibrate_camera_with_a_tag(frames, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    camera_from_base, qs, images = frames
    root = _write_recording(tmp_path, qs, images)
    result = _calibrate_camera(root)
    assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
    written = json.loads((root / "calib.json").read_text())
    assert written["source"] == "tag" and written["frames"] == sum(TagDetector(CFG)(im) is not None for im in images)
    mm, deg = pose_errors(np.array(written["camera_from_base"]), camera_from_base)
    assert mm < 15 and deg < 0.5, (mm, deg)
    fk = ForwardKinematics("ur10")
    gathered = gather(open_source(root / "images"), read_joint_log(root / "joints.csv", 6),
                      lambda q: tag_points(fk, q, CFG), lambda f: None, 0.02)
    with pytest.raises(Exception, match="no frame to calibrate from"):
        calibrate(gathered, K, PnPConfig())


def test_a_tag_never_seen_is_one_line(frames, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    _, qs, images = frames
    root = _write_recording(tmp_path, qs[:3], [np.full_like(im, 90) for im in images[:3]])
    result = _calibrate_camera(root)
    assert result.exit_code != 0 and "no frame to calibrate from" in result.output  # type: ignore[attr-defined]
    assert "3 without keypoints" in result.output and "Traceback" not in result.output  # type: ignore[attr-defined]
    assert not (root / "calib.json").exists()
