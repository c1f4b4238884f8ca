"""`ropose evaluate` on a dataset folder in the original RoPose format, with a given model."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import yaml
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.compose import compose
from ropose.dataset.original import OriginalSplitReader
from ropose.pose.config import PoseModelConfig
from ropose.pose.model import KIND, build_pose_model, checkpoint_config
from ropose.training import save_checkpoint
from tests.helpers import HEIGHT, WIDTH, write_original_set


def test_evaluate_reads_the_original_format(repo_root: Path, tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    write_original_set(tmp_path / "set")
    for frame in OriginalSplitReader(tmp_path / "set"):
        image = np.random.default_rng(frame.label.frame).integers(0, 255, (HEIGHT, WIDTH, 3), dtype=np.uint8)
        cv2.imwrite(str(frame.image_path), image)
    params = compose(repo_root / "params", "ci", ["pose.model.input_size=[64,64]", "pose.train.workers=0"])
    model = params["pose"]["model"]  # the architecture params.yaml names
    cfg = PoseModelConfig(input_size=(64, 64), skips=model["skips"], deconv_channels=model["deconv_channels"])
    save_checkpoint(tmp_path / "model.pt", build_pose_model(cfg), None, 0, KIND, checkpoint_config(cfg))
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    monkeypatch.chdir(tmp_path)  # the MLflow store lands in the working folder's root
    result = CliRunner().invoke(app, ["evaluate", "--params", "params.yaml", "--data", "set", "--model", "model.pt",
                                      "--out", "report"])
    assert result.exit_code == 0, result.output
    metrics = json.loads((tmp_path / "report/metrics.json").read_text())
    assert metrics["test_instances"] >= 1 and "pck_0.5" in metrics and "baseline.mean_pose.pck_0.5" not in metrics
    assert (tmp_path / "report/plots/pck_curves.png").is_file() and (tmp_path / "mlflow.db").is_file()


def test_evaluate_refuses_a_model_of_another_architecture(repo_root: Path, tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    cfg = PoseModelConfig(input_size=(64, 64), num_joints=15)
    save_checkpoint(tmp_path / "model.pt", build_pose_model(cfg), None, 0, KIND, checkpoint_config(cfg))
    params = compose(repo_root / "params", "ci")
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(app, ["evaluate", "--params", "params.yaml", "--data", "set", "--model", "model.pt"])
    assert result.exit_code == 2 and "num_joints" in result.output
