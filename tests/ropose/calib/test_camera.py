"""Calibrating a recording's camera from clicked pixels (or any keypoints) and its joint log; the file written
says how good the solve is and flags a bad one."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ropose.app.source import open_source
from ropose.calib.camera import calibrate, calibration_file, gather, read_clicked
from ropose.calib.config import CameraCalibration, PnPConfig
from ropose.calib.kinematics import ForwardKinematics
from ropose.calib.pnp import Calibration, CalibrationError, pose_errors
from ropose.calib.recording import read_joint_log
from ropose.dataset import open_split
from ropose.errors import DataError
from ropose.skeleton import ARM_7
from ropose.structures import Category, Visibility
from tests.helpers import write_simulated_recording


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = write_simulated_recording(tmp_path_factory.mktemp("rec"))
    frames = []
    for f in open_split(root / "sim/seq_0"):
        robot = f.label.instances_of(Category.ROBOT)[0]
        frames.append({"image": f"{f.label.timestamp:.3f}.png", "pixels": {
            k.name: [k.u, k.v] for k in robot.keypoints if k.visibility != Visibility.OUTSIDE}})
    (root / "clicked.json").write_text(json.dumps({"frames": frames}))
    return root


def test_clicked_pixels_give_the_true_camera(recording: Path) -> None:
    table = read_clicked(recording / "clicked.json", ARM_7)
    fk = ForwardKinematics("ur10")
    log = read_joint_log(recording / "joints.csv", fk.dof)
    gathered = gather(open_source(recording / "images"), log, fk.points, lambda f: table.get(f.name), 0.02)
    assert len(gathered.points) == 6 and gathered.no_joints == 0
    k = open_split(recording / "sim/seq_0").metadata.cameras["cam0"]
    cal = calibrate(gathered, k, PnPConfig(bootstrap=10))
    truth = CameraCalibration.model_validate_json((recording / "calibration.json").read_text()).matrix(recording)
    mm, deg = pose_errors(cal.camera_from_base, truth)
    assert mm < 5 and deg < 0.2 and cal.rmse_px < 0.5, (mm, deg, cal.rmse_px)


def test_a_joint_the_skeleton_lacks_names_the_field(tmp_path: Path) -> None:
    path = tmp_path / "clicked.json"
    path.write_text(json.dumps({"frames": [{"image": "a.png", "pixels": {"J0": [1, 2], "J9": [3, 4]}}]}))
    with pytest.raises(DataError, match=r"frames\.0\.pixels\.J9"):
        read_clicked(path, ARM_7)


def test_nothing_to_calibrate_from_says_why(recording: Path) -> None:
    fk = ForwardKinematics("ur10")
    log = read_joint_log(recording / "joints.csv", fk.dof)
    gathered = gather(open_source(recording / "images"), log, fk.points, lambda f: None, 0.02)
    assert gathered.no_keypoints == 6
    with pytest.raises(CalibrationError, match="6 without keypoints"):
        calibrate(gathered, open_split(recording / "sim/seq_0").metadata.cameras["cam0"], PnPConfig())


def test_a_poor_solve_is_flagged_and_written_without_nan() -> None:
    cal = Calibration(np.eye(4), rmse_px=7.5, inliers=20, used=30, distinct_points=20, position_std_m=0.2,
                      rotation_std_deg=float("nan"))
    out = calibration_file(cal, "network", 40, flag_rmse_px=5.0, flag_position_std_m=0.05)
    assert out.flagged is not None and "7.50 px" in out.flagged and "200 mm" in out.flagged
    assert out.rotation_std_deg is None and CameraCalibration.model_validate_json(out.model_dump_json()) == out
    good = calibration_file(replace(cal, rotation_std_deg=0.1), "network", 40, flag_rmse_px=10.0,
                            flag_position_std_m=0.5)
    assert good.flagged is None


def test_a_solve_that_cannot_be_judged_is_flagged() -> None:
    exact = Calibration(np.eye(4), rmse_px=0.01, inliers=4, used=30, distinct_points=4, position_std_m=float("nan"),
                        rotation_std_deg=float("nan"))
    out = calibration_file(exact, "network", 40, flag_rmse_px=5.0, flag_position_std_m=0.05)
    assert out.flagged is not None and "only 4 distinct 3D points" in out.flagged
    unmeasured = replace(exact, inliers=30, distinct_points=30)
    flagged = calibration_file(unmeasured, "network", 40, flag_rmse_px=5.0, flag_position_std_m=0.05).flagged
    assert flagged is not None and "no bootstrap spread" in flagged


def test_repeats_of_few_places_are_not_trusted() -> None:
    """A tag on a static arm: 4 corners over 10 frames are 40 inliers but 4 places (before: trusted as 40)."""
    tag = Calibration(np.eye(4), rmse_px=0.5, inliers=40, used=40, distinct_points=4, position_std_m=0.001,
                      rotation_std_deg=0.01)
    out = calibration_file(tag, "tag", 10, flag_rmse_px=5.0, flag_position_std_m=0.05)
    assert out.flagged is not None and "only 4 distinct 3D points among the 40 inliers" in out.flagged
    assert out.inliers == 40 and out.distinct_points == 4


def test_a_planes_two_fitting_poses_are_flagged() -> None:
    cal = Calibration(np.eye(4), rmse_px=0.5, inliers=60, used=60, distinct_points=60, position_std_m=0.01,
                      rotation_std_deg=0.1, alternative_rmse_px=0.6)
    flagged = calibration_file(cal, "tag", 10, flag_rmse_px=5.0, flag_position_std_m=0.05).flagged
    assert flagged is not None and "two poses fit the planar points about equally" in flagged
    clear = replace(cal, alternative_rmse_px=3.0)
    assert calibration_file(clear, "tag", 10, flag_rmse_px=5.0, flag_position_std_m=0.05).flagged is None


def test_an_old_calibration_file_without_the_new_fields_still_reads() -> None:
    old = {"camera_from_base": np.eye(4).tolist(), "source": "clicked", "frames": 6, "rmse_px": 0.2, "inliers": 42,
           "used": 42, "position_std_m": 0.003, "rotation_std_deg": 0.05, "flagged": None}
    assert CameraCalibration.model_validate(old).distinct_points is None


def test_a_distorted_camera_is_calibrated_with_its_distortion_and_not_without(recording: Path) -> None:
    """Pixels of a camera with barrel distortion (as label-recording projects them): the solve with the
    coefficients finds the true camera, the same pixels taken as a pinhole camera's do not."""
    from ropose.calib.config import LabelConfig
    from ropose.calib.recording import RecordingLabeller

    distortion = [-0.3, 0.08, 0.0, 0.0, 0.0]
    k = open_split(recording / "sim/seq_0").metadata.cameras["cam0"].model_copy(update={"distortion": distortion})
    truth = CameraCalibration.model_validate_json((recording / "calibration.json").read_text()).matrix(recording)
    labeller = RecordingLabeller(k, truth, LabelConfig())
    fk = ForwardKinematics("ur10")
    log = read_joint_log(recording / "joints.csv", fk.dof)
    table = {}
    for name, q in zip((p.name for p in sorted((recording / "images").iterdir())), log.angles, strict=True):
        label, _ = labeller.label(q)
        table[name] = np.array([[kp.u, kp.v, 1.0 if kp.visibility != Visibility.OUTSIDE else np.nan]
                                for kp in label.keypoints])
    gathered = gather(open_source(recording / "images"), log, fk.points, lambda f: table.get(f.name), 0.02)
    with_it = calibrate(gathered, k, PnPConfig(bootstrap=0))
    without = calibrate(gathered, k.model_copy(update={"distortion": []}), PnPConfig(bootstrap=0, ransac_px=50.0))
    mm, deg = pose_errors(with_it.camera_from_base, truth)
    assert mm < 5 and deg < 0.2 and with_it.rmse_px < 0.5, (mm, deg)
    mm_without, _ = pose_errors(without.camera_from_base, truth)
    # measured: 143 mm off, yet reprojecting at 0.05 px: the pose absorbs the distortion of a small arm near
    # the image centre, so a low RMSE does not prove the intrinsics right
    assert mm_without > 10 * max(mm, 1.0), (mm_without, without.rmse_px)
