"""The registry tells the pipeline's model from ablations: only the former gets the `pipeline` alias."""

from __future__ import annotations

from pathlib import Path

from torch import nn

from pipeline.tracking import PIPELINE_ALIAS, log_registered_model, stage_run


def test_only_the_pipeline_version_gets_the_alias(tmp_path: Path) -> None:
    with stage_run("train_x", tmp_path, "test", "ci", {"a": 1}) as mlf:
        first = log_registered_model(mlf, nn.Linear(2, 1), "ropose-test", True, serialization_format="pickle")
    with stage_run("train_x", tmp_path, "test", "ci", {"a": 2}) as mlf:
        second = log_registered_model(mlf, nn.Linear(2, 1), "ropose-test", False, serialization_format="pickle")
        assert str(mlf.MlflowClient().get_model_version_by_alias("ropose-test", PIPELINE_ALIAS).version) == first
    assert (first, second) == ("1", "2")
