"""`ropose label-recording` end to end on a simulated recording: a split and a contact sheet, one clear line
for bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pipeline.cli import app
from ropose.dataset import open_split
from tests.helpers import write_simulated_recording

runner = CliRunner()


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_simulated_recording(tmp_path_factory.mktemp("rec"))


def _args(root: Path, out: Path, **over: str) -> list[str]:
    given = {"--joints": str(root / "joints.csv"), "--intrinsics": str(root / "intrinsics.json"),
             "--calibration": str(root / "calibration.json"), "--out": str(out), **over}
    return ["label-recording", str(root / "images"), "--params", str(root / "none.yaml"), "--no-progress",
            *[x for kv in given.items() for x in kv]]


def test_the_command_writes_a_split_and_a_sheet(recording: Path) -> None:
    out = recording / "cli"
    result = runner.invoke(app, _args(recording, out))
    assert result.exit_code == 0, result.output
    assert "6 of 6 frames labelled" in result.output and len(open_split(out)) == 6
    assert (out / "label_sheet.png").stat().st_size > 0
    assert json.loads((out / "label_summary.json").read_text())["labelled"] == 6


def test_a_missing_calibration_is_one_line_naming_it(recording: Path) -> None:
    result = runner.invoke(app, _args(recording, recording / "x", **{"--calibration": str(recording / "nope.json")}))
    assert result.exit_code != 0 and "nope.json" in result.output and "Traceback" not in result.output
    assert not (recording / "x").exists()


def test_calibrate_then_label_a_recording_from_clicked_pixels(recording: Path) -> None:
    from ropose.structures import Category, Visibility

    frames = [{"image": f"{f.label.timestamp:.3f}.png", "pixels": {
        k.name: [k.u, k.v] for k in f.label.instances_of(Category.ROBOT)[0].keypoints
        if k.visibility != Visibility.OUTSIDE}} for f in open_split(recording / "sim/seq_0")]
    (recording / "clicked.json").write_text(json.dumps({"frames": frames}))
    result = runner.invoke(app, ["calibrate-camera", str(recording / "images"), "--joints",
                                 str(recording / "joints.csv"), "--intrinsics", str(recording / "intrinsics.json"),
                                 "--clicked",
                                 str(recording / "clicked.json"), "--out", str(recording / "mine.json"),
                                 "--params", str(recording / "none.yaml")])
    assert result.exit_code == 0, result.output
    assert "clicked, 6 frames" in result.output
    out = recording / "relabelled"
    result = runner.invoke(app, _args(recording, out, **{"--calibration": str(recording / "mine.json")}))
    assert result.exit_code == 0, result.output
    for truth, got in zip(open_split(recording / "sim/seq_0"), open_split(out), strict=True):
        a, b = (f.label.instances_of(Category.ROBOT)[0].uv() for f in (truth, got))
        assert abs(a - b).max() < 0.5


def _calibration(root: Path, name: str, **fields: object) -> Path:
    data = {**json.loads((root / "calibration.json").read_text()), **fields}
    (root / name).write_text(json.dumps(data))
    return root / name


def test_a_flagged_calibration_is_refused_unless_allowed(recording: Path) -> None:
    """Before, label-recording read only camera_from_base: a calibration its own report distrusts labelled."""
    path = _calibration(recording, "flagged.json", flagged="camera position spread 218 mm > 50 mm")
    result = runner.invoke(app, _args(recording, recording / "f", **{"--calibration": str(path)}))
    assert result.exit_code != 0 and "flagged.json" in result.output and "field 'flagged'" in result.output
    assert "218 mm" in result.output and "--allow-flagged" in result.output and not (recording / "f").exists()
    allowed = runner.invoke(app, [*_args(recording, recording / "f", **{"--calibration": str(path)}),
                                  "--allow-flagged"])
    assert allowed.exit_code == 0, allowed.output


def test_a_calibration_for_another_camera_is_refused(recording: Path) -> None:
    k = json.loads((recording / "intrinsics.json").read_text())
    path = _calibration(recording, "other_k.json", intrinsics={**k, "fx": k["fx"] * 1.5})
    result = runner.invoke(app, _args(recording, recording / "o", **{"--calibration": str(path)}))
    assert result.exit_code != 0 and "other_k.json" in result.output and "field 'intrinsics'" in result.output
    assert "intrinsics.json" in result.output and "fx" in result.output and not (recording / "o").exists()
    same = _calibration(recording, "same_k.json", intrinsics=k)
    assert runner.invoke(app, _args(recording, recording / "s", **{"--calibration": str(same)})).exit_code == 0
