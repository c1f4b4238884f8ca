"""`ropose run` from the command line: outputs written, options applied, bad input as one line."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from pipeline.cli import app
from ropose.app.outputs import read_records
from tests.helpers import tiny_model_files

runner = CliRunner()


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    root = tmp_path_factory.mktemp("run")
    detector, pose = tiny_model_files(root / "models")
    shots = root / "shots"
    shots.mkdir()
    rng = np.random.default_rng(0)
    for i in range(3):
        cv2.imwrite(str(shots / f"{i}.jpg"), rng.integers(0, 255, (120, 160, 3), dtype=np.uint8))
    return detector, pose, shots


def _run(args: list[str], files: tuple[Path, Path, Path], tmp_path: Path) -> object:
    detector, pose, _ = files
    return runner.invoke(app, ["run", *args, "--detector", str(detector), "--pose", str(pose), "--params",
                               str(tmp_path / "none.yaml"), "--device", "cpu", "--no-progress"])


def test_run_on_a_folder_writes_what_was_asked(files: tuple[Path, Path, Path], tmp_path: Path) -> None:
    out = tmp_path / "out"
    result = _run([str(files[2]), "--out", str(out), "--video", "--images", "--tracking-first"], files, tmp_path)
    assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
    assert "3 frames" in result.output  # type: ignore[attr-defined]
    assert len(list(read_records(out / "frames.jsonl"))) == 3
    assert (out / "recording.rrd").stat().st_size > 0 and (out / "annotated.mp4").is_file()
    assert len(list((out / "annotated").glob("*.jpg"))) == 3


@pytest.mark.parametrize(("what", "message"), [
    ("missing_source", "does not exist"),
    ("wrong_model", "a pose checkpoint, not a detector one"),
    ("missing_model", "model file is missing"),
    ("bad_option", "detector_views"),
])
def test_bad_input_is_one_line(files: tuple[Path, Path, Path], tmp_path: Path, what: str, message: str) -> None:
    detector, pose, shots = files
    args = {"missing_source": [str(tmp_path / "nope.mp4")],
            "wrong_model": [str(shots), "--detector", str(pose)],
            "missing_model": [str(shots), "--detector", str(tmp_path / "x.pt")],
            "bad_option": [str(shots), "--detector-views", "all"]}[what]
    result = runner.invoke(app, ["run", *args, *(["--detector", str(detector)] if "--detector" not in args else []),
                                 "--pose", str(pose), "--params", str(tmp_path / "none.yaml"), "--out",
                                 str(tmp_path / "o"), "--no-progress"])
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output
