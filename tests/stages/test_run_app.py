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


def test_the_pipeline_runs_on_half_the_threads_each(files: tuple[Path, Path, Path], tmp_path: Path) -> None:
    import torch

    threads = torch.get_num_threads()
    try:
        result = _run([str(files[2]), "--out", str(tmp_path / "out"), "--pipeline", "--no-rrd"], files, tmp_path)
        assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
        assert len(list(read_records(tmp_path / "out" / "frames.jsonl"))) == 3
        assert torch.get_num_threads() == max(1, threads // 2)  # "auto" gave `threads` here: the app's run.threads
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize(("what", "message"), [
    ("missing_source", "does not exist"),
    ("wrong_model", "a pose checkpoint, not a detector one"),
    ("missing_model", "model file is missing"),
    ("bad_option", "detector_views"),
    ("pipeline_and_tracking_first", "choose one"),
])
def test_bad_input_is_one_line(files: tuple[Path, Path, Path], tmp_path: Path, what: str, message: str) -> None:
    detector, pose, shots = files
    args = {"missing_source": [str(tmp_path / "nope.mp4")],
            "wrong_model": [str(shots), "--detector", str(pose)],
            "missing_model": [str(shots), "--detector", str(tmp_path / "x.pt")],
            "bad_option": [str(shots), "--detector-views", "all"],
            "pipeline_and_tracking_first": [str(shots), "--pipeline", "--tracking-first"]}[what]
    result = runner.invoke(app, ["run", *args, *(["--detector", str(detector)] if "--detector" not in args else []),
                                 "--pose", str(pose), "--params", str(tmp_path / "none.yaml"), "--out",
                                 str(tmp_path / "o"), "--no-progress"])
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output


def test_a_calibration_draws_the_base_frame_into_the_outputs(files: tuple[Path, Path, Path], tmp_path: Path) -> None:
    import json

    from ropose.app.overlay import BaseFrame
    from ropose.structures import CameraIntrinsics

    k = CameraIntrinsics(width=160, height=120, fx=131.25, fy=131.25, cx=79.5, cy=59.5)
    camera_from_base = np.eye(4)
    camera_from_base[:3, 3] = [-0.1, 0.0, 1.5]  # the base 1.5 m in front, a little left of the centre
    (tmp_path / "cal.json").write_text(json.dumps({"camera_from_base": camera_from_base.tolist()}))
    out = tmp_path / "out"
    result = _run([str(files[2]), "--out", str(out), "--images", "--calibration", str(tmp_path / "cal.json")], files,
                  tmp_path)
    assert result.exit_code != 0 and "intrinsics" in result.output  # type: ignore[attr-defined]
    (tmp_path / "k.json").write_text(k.model_dump_json())
    result = _run([str(files[2]), "--out", str(out), "--images", "--calibration", str(tmp_path / "cal.json"),
                   "--intrinsics", str(tmp_path / "k.json")], files, tmp_path)
    assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
    segs = BaseFrame(camera_from_base, k).segments()
    assert segs is not None
    x_mid = np.round(segs[0].mean(axis=0)).astype(int)
    image = cv2.cvtColor(cv2.imread(str(next((out / "annotated").glob("*.jpg")))), cv2.COLOR_BGR2RGB)
    pixel = image[x_mid[1], x_mid[0]].astype(int)
    assert pixel[0] > 150 and pixel[1] < 110 and pixel[2] < 110, pixel  # the x axis's red (230, 40, 40), as JPEG


def test_without_trained_models_the_shipped_ones_run_and_it_says_so(files: tuple[Path, Path, Path], tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    import ropose.shipped

    detector, pose, shots = files
    shipped = tmp_path / "shipped"
    origin = {"profile": "default", "commit": "0123456789abcdef", "params_sha256": "0" * 64}
    ropose.shipped.ship(ropose.shipped.DETECTOR, detector, shipped, origin, {})
    ropose.shipped.ship(ropose.shipped.POSE_ROBOT, pose, shipped, origin, {})
    monkeypatch.setattr(ropose.shipped, "SHIPPED_DIR", shipped)
    monkeypatch.chdir(tmp_path)  # a checkout with no models/
    result = runner.invoke(app, ["run", str(shots), "--params", str(tmp_path / "none.yaml"), "--out",
                                 str(tmp_path / "out"), "--device", "cpu", "--no-progress"])
    assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
    assert "using the shipped detector" in result.output and "commit 0123456789" in result.output  # type: ignore[attr-defined]
    assert "using the shipped pose_robot" in result.output  # type: ignore[attr-defined]
    assert len(list(read_records(tmp_path / "out" / "frames.jsonl"))) == 3


def test_score_cuts_from_the_command_line(files: tuple[Path, Path, Path], tmp_path: Path) -> None:
    def categories(*args: str) -> set[str]:
        out = tmp_path / "-".join(args)
        result = _run([str(files[2]), "--out", str(out), "--no-rrd", "--no-tracking", *args], files, tmp_path)
        assert result.exit_code == 0, result.output  # type: ignore[attr-defined]
        return {i["category"] for r in read_records(out / "frames.jsonl") for i in r["instances"]}

    assert categories() == {"robot"}  # the tiny detector claims robots at ~0.5 everywhere
    assert categories("--min-score", "robot=0.99") == set()


@pytest.mark.parametrize(("args", "message"), [
    (["--min-score", "robot"], "CLASS=SCORE"),
    (["--min-score", "cat=0.3"], "(classes"),
    (["--min-score", "robot=2"], "scores in [0, 1]"),
    (["--keypoint-score", "1.5"], "keypoint-score"),
])
def test_a_bad_cut_is_one_line(files: tuple[Path, Path, Path], tmp_path: Path, args: list[str], message: str) -> None:
    result = _run([str(files[2]), "--out", str(tmp_path / "o"), *args], files, tmp_path)
    assert result.exit_code == 2, result.output  # type: ignore[attr-defined]
    assert message in result.output and "Traceback" not in result.output  # type: ignore[attr-defined]


def test_the_online_finetuner_referees_only_what_the_application_did_not(tmp_path: Path) -> None:
    """With the application's referee on, the robots it calls people are gone before mining: the mining's
    referee (a second person-network pass per frame) is left out; with it off, the mining asks."""
    from ropose.app.config import AppConfig
    from ropose.app.stream import Models
    from ropose.shipped import DETECTOR, POSE_PERSON, POSE_ROBOT, shipped, shipped_model
    from stages.run_app import online_finetuner

    if any(shipped(n) is None for n in (DETECTOR, POSE_PERSON, POSE_ROBOT)):
        pytest.skip("the networks do not ship in this checkout")
    models = Models.load(shipped_model(DETECTOR), [shipped_model(POSE_ROBOT), shipped_model(POSE_PERSON)],
                         AppConfig(bf16=False), "cpu")
    missing = tmp_path / "none.yaml"  # no params file: the library's finetune defaults (referee_joints 12)
    assert online_finetuner(missing, models, 5, tmp_path, AppConfig(referee_joints=12)).referee is None
    assert online_finetuner(missing, models, 5, tmp_path, AppConfig(referee_joints=None)).referee is not None
