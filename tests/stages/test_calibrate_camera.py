"""`ropose calibrate-camera` on a simulated recording: bad intrinsics and clicks on images the recording lacks are
one clear line naming the file and field, not a silently wrong camera."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pipeline.cli import app
from ropose.dataset import open_split
from ropose.structures import CameraIntrinsics, Category, Visibility
from tests.helpers import write_simulated_recording

runner = CliRunner()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = write_simulated_recording(tmp_path_factory.mktemp("rec"))
    frames = [{"image": f"{f.label.timestamp:.3f}.png", "pixels": {
        k.name: [k.u, k.v] for k in f.label.instances_of(Category.ROBOT)[0].keypoints
        if k.visibility != Visibility.OUTSIDE}} for f in open_split(root / "sim/seq_0")]
    (root / "clicked.json").write_text(json.dumps({"frames": frames}))
    return root


def _calibrate(root: Path, **over: str) -> tuple[int, str]:
    given = {"--joints": str(root / "joints.csv"), "--intrinsics": str(root / "intrinsics.json"),
             "--clicked": str(root / "clicked.json"), "--out": str(root / "mine.json"),
             "--params": str(root / "none.yaml"), **over}
    result = runner.invoke(app, ["calibrate-camera", str(root / "images"), *[x for kv in given.items() for x in kv]])
    return result.exit_code, result.output


def _intrinsics(root: Path, name: str, **update: object) -> Path:
    k = CameraIntrinsics.model_validate_json((root / "intrinsics.json").read_text()).model_copy(update=update)
    path = root / name
    path.write_text(k.model_dump_json())
    return path


def test_intrinsics_for_another_image_size_are_refused(recording: Path) -> None:
    """The same camera's intrinsics at twice the resolution: before, a camera far off at a low RMSE."""
    k = CameraIntrinsics.model_validate_json((recording / "intrinsics.json").read_text())
    path = _intrinsics(recording, "k_2x.json", width=2 * k.width, height=2 * k.height, fx=2 * k.fx, fy=2 * k.fy,
                       cx=2 * k.cx, cy=2 * k.cy)
    code, output = _calibrate(recording, **{"--intrinsics": str(path), "--out": str(recording / "2x.json")})
    assert code != 0 and "k_2x.json" in output and "field 'width'" in output and "Traceback" not in output
    assert not (recording / "2x.json").exists()


def test_a_distortion_list_of_a_length_opencv_does_not_take_is_refused(recording: Path) -> None:
    path = _intrinsics(recording, "k_3.json", distortion=[-0.1, 0.01, 0.0])
    code, output = _calibrate(recording, **{"--intrinsics": str(path), "--out": str(recording / "d3.json")})
    assert code != 0 and "k_3.json" in output and "field 'distortion'" in output and "Traceback" not in output


def test_clicks_on_images_the_recording_lacks_are_refused_by_name(recording: Path) -> None:
    """4 of 6 names misspelt: before, calibrated from the other 2 frames without a word."""
    clicks = json.loads((recording / "clicked.json").read_text())
    for frame in clicks["frames"][2:]:
        frame["image"] = frame["image"].replace(".png", ".jpg")
    path = recording / "typo.json"
    path.write_text(json.dumps(clicks))
    code, output = _calibrate(recording, **{"--clicked": str(path), "--out": str(recording / "typo_out.json")})
    assert code != 0 and "typo.json" in output and "field 'frames.2.image'" in output, output
    assert "4 of 6 clicked images are not in the recording" in output
    assert clicks["frames"][5]["image"] in output and not (recording / "typo_out.json").exists()


def test_a_clicked_image_given_twice_is_refused(recording: Path) -> None:
    clicks = json.loads((recording / "clicked.json").read_text())
    clicks["frames"].append(clicks["frames"][0])
    path = recording / "twice.json"
    path.write_text(json.dumps(clicks))
    code, output = _calibrate(recording, **{"--clicked": str(path), "--out": str(recording / "twice_out.json")})
    assert code != 0 and "field 'frames.6.image'" in output and "clicked twice" in output
