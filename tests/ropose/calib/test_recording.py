"""Labelling a recording: a simulated "recording" (its images, a joint log written from its labels, its
intrinsics and true camera) is labelled as the simulator labelled it; distortion, time matching and bad
input are handled."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from ropose.app.source import Source, SourceFrame, open_source
from ropose.calib.config import CameraCalibration, LabelConfig
from ropose.calib.recording import (
    RecordingLabeller,
    _pinhole_canvas,
    check_calibration,
    label_recording,
    project_distorted,
    read_intrinsics,
    read_joint_log,
)
from ropose.dataset import open_split
from ropose.errors import DataError
from ropose.metrics.boxes import iou_matrix
from ropose.structures import CameraIntrinsics, Category
from tests.helpers import write_simulated_recording


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_simulated_recording(tmp_path_factory.mktemp("rec"))


def _labeller(root: Path, distortion: list[float] | None = None) -> RecordingLabeller:
    k = open_split(root / "sim/seq_0").metadata.cameras["cam0"]
    if distortion is not None:
        k = k.model_copy(update={"distortion": distortion})
    cal = CameraCalibration.model_validate_json((root / "calibration.json").read_text())
    return RecordingLabeller(k, cal.matrix(root / "calibration.json"), LabelConfig())


def test_a_simulated_recording_is_labelled_as_the_simulator_labelled_it(recording: Path) -> None:
    labeller = _labeller(recording)
    log = read_joint_log(recording / "joints.csv", labeller.dof)
    summary = label_recording(open_source(recording / "images"), log, labeller, recording / "out", progress=False)
    assert summary.labelled == summary.frames == 6 and summary.no_joints == 0
    truth, got = list(open_split(recording / "sim/seq_0")), list(open_split(recording / "out"))
    for t, g in zip(truth, got, strict=True):
        a, b = t.label.instances_of(Category.ROBOT)[0], g.label.instances_of(Category.ROBOT)[0]
        assert np.abs(a.uv() - b.uv()).max() < 0.5  # the bound; the same projection gives ~1e-9
        assert (a.visibility() == b.visibility()).mean() >= 6 / 7
        assert iou_matrix(np.array([a.box.as_xyxy()]), np.array([b.box.as_xyxy()]))[0, 0] > 0.95
        assert g.label.provenance["gap_s"] == pytest.approx(0.004, abs=1e-6)
        assert (g.mask() > 0).sum() > 0


def test_frames_without_a_joint_sample_close_enough_are_skipped_and_counted(recording: Path) -> None:
    labeller = _labeller(recording)
    log = read_joint_log(recording / "joints.csv", labeller.dof)
    labeller.cfg = LabelConfig(max_gap_s=0.001)
    summary = label_recording(open_source(recording / "images"), log, labeller, recording / "strict", progress=False)
    assert summary.labelled == 0 and summary.no_joints == 6 and len(open_split(recording / "strict")) == 0


def test_a_distorted_camera_projects_with_its_distortion_and_boxes_hold_the_arm(recording: Path) -> None:
    distortion = [-0.25, 0.05, 0.0, 0.0, 0.0]
    labeller = _labeller(recording, distortion)
    q = read_joint_log(recording / "joints.csv", labeller.dof).angles[0]
    label, silhouette = labeller.label(q)
    k = labeller.k
    cam = np.array([kp.camera for kp in label.keypoints])
    expected = cv2.projectPoints(cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k.matrix(),
                                 np.array(distortion))[0].reshape(-1, 2)
    assert np.abs(label.uv() - expected).max() < 1e-6
    pinhole, _ = _labeller(recording).label(q)
    assert not np.allclose(label.uv(), pinhole.uv())  # barrel distortion pulls the joints inwards
    inside = [kp for kp in label.keypoints if kp.visibility == 2]
    assert inside and label.box is not None and silhouette.shape == (k.height, k.width)
    for kp in inside:  # a visible joint lies on the arm, so inside its box
        assert label.box.x0 - 1 <= kp.u <= label.box.x1 + 1 and label.box.y0 - 1 <= kp.v <= label.box.y1 + 1


def test_bad_joint_logs_and_calibrations_name_the_file_and_row(recording: Path, tmp_path: Path) -> None:
    short = tmp_path / "short.csv"
    short.write_text("time,q0,q1\n0.0,0.1,0.2\n")
    with pytest.raises(DataError, match="line 2 has 2 joint angles"):
        read_joint_log(short, 6)
    word = tmp_path / "word.csv"
    word.write_text("time,a,b,c,d,e,f\n0.0,0,0,0,0,0,0\n0.1,0,x,0,0,0,0\n")
    with pytest.raises(DataError, match=r"word\.csv.*line 3: cannot read it"):
        read_joint_log(word, 6)
    back = tmp_path / "back.json"
    back.write_text(json.dumps([{"time": 1.0, "joints": [0] * 6}, {"time": 0.5, "joints": [0] * 6}]))
    with pytest.raises(DataError, match=r"entry 2: time 0\.5 does not increase"):
        read_joint_log(back, 6)
    nan = tmp_path / "nan.csv"
    nan.write_text("time,a,b,c,d,e,f\n0.0,nan,0,0,0,0,0\n")
    with pytest.raises(DataError, match="non-finite"):
        read_joint_log(nan, 6)
    skewed = CameraCalibration(camera_from_base=[[1, 0, 0, 0], [0, 2, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    with pytest.raises(DataError, match="not a proper rotation"):
        skewed.matrix(tmp_path / "cal.json")


def test_intrinsics_for_another_image_size_are_refused(recording: Path) -> None:
    labeller = _labeller(recording)
    labeller.k = labeller.k.model_copy(update={"width": 320, "height": 240})
    log = read_joint_log(recording / "joints.csv", labeller.dof)
    with pytest.raises(DataError, match="320x240 images, the recording's are 160x120"):
        label_recording(open_source(recording / "images"), log, labeller, recording / "bad", progress=False)


def test_an_error_half_way_keeps_the_split_there_was_and_leaves_no_partial_one(recording: Path) -> None:
    labeller = _labeller(recording)
    log = read_joint_log(recording / "joints.csv", labeller.dof)
    out = recording / "kept"
    label_recording(open_source(recording / "images"), log, labeller, out, progress=False)
    before = sorted(p.name for p in out.rglob("*"))

    def broken() -> Iterator[SourceFrame]:
        yield from list(open_source(recording / "images"))[:2]
        raise KeyboardInterrupt  # Ctrl-C on the third frame

    with pytest.raises(KeyboardInterrupt):
        label_recording(Source("x", broken(), 6, None), log, labeller, out, progress=False)
    assert sorted(p.name for p in out.rglob("*")) == before and len(open_split(out)) == 6
    assert not out.with_name("kept.partial").exists() and not out.with_name("kept.old").exists()


def test_a_csv_log_without_its_header_line_is_refused(tmp_path: Path) -> None:
    bare = tmp_path / "bare.csv"
    bare.write_text("0.0,0,0,0,0,0,0\n0.1,0,0,0,0,0,0\n")  # its first sample would be taken for the header
    with pytest.raises(DataError, match="line 1 should be the header"):
        read_joint_log(bare, 6)


@pytest.mark.parametrize("n", [1, 3, 6, 9, 13, 15])
def test_a_distortion_list_opencv_does_not_take_names_the_file_and_field(tmp_path: Path, n: int) -> None:
    path = tmp_path / "k.json"
    path.write_text(CameraIntrinsics(width=64, height=48, fx=50, fy=50, cx=32, cy=24, distortion=[0.01] * n)
                    .model_dump_json())
    with pytest.raises(DataError, match=f"field 'distortion': {n} distortion coefficients") as err:
        read_intrinsics(path)
    assert err.value.path == path


@pytest.mark.parametrize("n", [0, 4, 5, 8, 12, 14])
def test_distortion_lists_opencv_takes_are_read(tmp_path: Path, n: int) -> None:
    path = tmp_path / "k.json"
    path.write_text(CameraIntrinsics(width=64, height=48, fx=50, fy=50, cx=32, cy=24, distortion=[0.0] * n)
                    .model_dump_json())
    assert len(read_intrinsics(path).distortion) == n


K64 = CameraIntrinsics(width=64, height=48, fx=50, fy=50, cx=32, cy=24)


def test_a_flagged_calibration_is_refused_unless_allowed() -> None:
    cal = CameraCalibration(camera_from_base=np.eye(4).tolist(), flagged="reprojection RMSE 7.50 px > 5.0 px",
                            intrinsics=K64)
    with pytest.raises(DataError, match=r"c\.json: field 'flagged'.*RMSE 7\.50 px.*--allow-flagged"):
        check_calibration(cal, Path("c.json"), K64, Path("k.json"))
    check_calibration(cal, Path("c.json"), K64, Path("k.json"), allow_flagged=True)


def test_a_calibration_for_other_intrinsics_is_refused() -> None:
    cal = CameraCalibration(camera_from_base=np.eye(4).tolist(), intrinsics=K64)
    other = K64.model_copy(update={"fx": 60.0, "distortion": [-0.3, 0.08, 0, 0, 0]})
    with pytest.raises(DataError, match=r"field 'intrinsics'.*k\.json.*fx, distortion differ"):
        check_calibration(cal, Path("c.json"), other, Path("k.json"))
    check_calibration(cal, Path("c.json"), K64.model_copy(update={"distortion": [0.0] * 5}), Path("k.json"))
    check_calibration(CameraCalibration(camera_from_base=np.eye(4).tolist()), Path("c.json"), other, Path("k.json"))


def test_points_a_strong_lens_folds_back_inside_are_outside() -> None:
    """k1 -0.4: OpenCV maps a point 60 deg off-axis to u 137.6 of 640, inside the image (labelled VISIBLE or
    OCCLUDED before); its ray is outside every ray the image has, so it is OUTSIDE, at a pixel beyond the image.
    A point behind the camera was put at the image centre."""
    k = CameraIntrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5, distortion=[-0.4, 0, 0, 0, 0])
    angles = np.radians([20, 40, 60, 70])
    cam = np.c_[2 * np.tan(angles), np.zeros(4), np.full(4, 2.0)]
    cam = np.vstack([cam, [[0.5, 0.2, -1.0], [0.0, 0.0, -1.0], [0.1, 0.0, 0.01]]])
    uv = project_distorted(cam, k, _pinhole_canvas(k)[0], near=0.05)
    opencv = cv2.projectPoints(cam[:2].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k.matrix(),
                               np.array(k.distortion))[0].reshape(-1, 2)
    assert np.abs(uv[:2] - opencv).max() < 1e-9 and 0 <= uv[1, 0] < k.width  # 40 deg: still in the image
    assert np.isfinite(uv).all()
    off = uv[2:]
    assert ((off[:, 0] < 0) | (off[:, 0] >= k.width) | (off[:, 1] < 0) | (off[:, 1] >= k.height)).all(), off
    assert np.linalg.norm(off - [k.cx, k.cy], axis=1).min() > 0.99 * (k.width + k.height)
