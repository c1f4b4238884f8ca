"""The MLflow run every stage opens: SQLite store and artifact root in the repo, tagged for comparison."""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pipeline.paths import MLFLOW_ARTIFACTS, MLFLOW_DB


def tracking_uri(root: Path) -> str:
    return f"sqlite:///{root / MLFLOW_DB}"


def git_commit(root: Path) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


@contextmanager
def stage_run(stage: str, root: Path, experiment: str, profile: str, params: Mapping[str, Any]) -> Iterator[Any]:
    """Open an MLflow run for one stage execution; yields the mlflow module for logging."""
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    import mlflow

    mlflow.set_tracking_uri(tracking_uri(root))
    found = mlflow.get_experiment_by_name(experiment)
    if found is None:
        exp_id = mlflow.create_experiment(experiment, artifact_location=(root / MLFLOW_ARTIFACTS).as_uri())
    else:
        exp_id = found.experiment_id
    tags = {"dvc.stage": stage, "git.commit": git_commit(root), "profile": profile}
    with mlflow.start_run(experiment_id=exp_id, run_name=stage, tags=tags):
        items = list(flatten(params).items())
        for i in range(0, len(items), 100):  # MLflow takes at most 100 params per call
            mlflow.log_params(dict(items[i : i + 100]))
        yield mlflow


PIPELINE_ALIAS = "pipeline"


def log_registered_model(mlf: Any, model: Any, name: str, pipeline: bool, **kwargs: Any) -> str:
    """Log ``model`` to the open run and register it as a new version of ``name``; the version the
    DVC pipeline produced (``pipeline``: not an ablation into another --out folder) also gets the
    alias `pipeline`, so the registry tells it from experiments. Returns the version."""
    info = mlf.pytorch.log_model(model, name="model", registered_model_name=name, **kwargs)
    version = str(info.registered_model_version)
    if pipeline:
        mlf.MlflowClient().set_registered_model_alias(name, PIPELINE_ALIAS, version)
    return version
