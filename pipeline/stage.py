"""What every stage does around its library call: metrics written atomically and logged to MLflow under one
naming rule, and per-epoch training curves logged the same way for every network."""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ropose.io import atomic_write_json

if TYPE_CHECKING:  # the training loop imports torch; the stages that train have it loaded already
    from ropose.training import EpochResult


def mlflow_metrics(metrics: Mapping[str, float], prefix: str = "") -> dict[str, float]:
    """The one naming rule for MLflow keys: the metrics file's own keys (dots group them), with an optional
    prefix; non-finite values are left out (MLflow refuses them)."""
    return {f"{prefix}{k}": float(v) for k, v in metrics.items() if math.isfinite(float(v))}


def write_metrics(mlf: Any, metrics: Mapping[str, float], path: Path) -> None:
    """A stage's metrics file (the DVC metric), then the same numbers in its MLflow run."""
    atomic_write_json(path, dict(metrics))
    mlf.log_metrics(mlflow_metrics(metrics))


def epoch_metrics(e: EpochResult) -> dict[str, float]:
    """One epoch's curve points: train_loss, lr, images_per_second, train_seconds (its training, a part before a
    resume included), train_<part>, val_<metric>."""
    return {"train_loss": e.train_loss, "lr": e.lr, "images_per_second": e.images_per_second,
            "train_seconds": e.seconds,
            **{f"train_{k}": v for k, v in e.losses.items()}, **{f"val_{k}": v for k, v in e.val.items()}}


def log_epoch(mlf: Any, e: EpochResult) -> None:
    """An epoch's figures to MLflow, best effort: a busy or broken store (the UI holding the SQLite file) must
    not end a training run; the figures are in curve.json and metrics.json whatever happens here."""
    try:
        mlf.log_metrics(mlflow_metrics(epoch_metrics(e)), step=e.epoch)
    except Exception as exc:
        print(f"warning: epoch {e.epoch} not logged to MLflow ({type(exc).__name__}: {exc})", file=sys.stderr)


def write_curve(path: Path, epochs: list[EpochResult]) -> None:
    """The training curve as a DVC plot: one row per epoch (dots in metric names become '_': DVC reads a
    dotted field as a path)."""
    atomic_write_json(path, [{"epoch": e.epoch, **{k.replace(".", "_"): v for k, v in epoch_metrics(e).items()}}
                             for e in epochs])


def write_headline(path: Path, metrics: Mapping[str, float], keys: tuple[str, ...]) -> None:
    """The few numbers a person looks at first, beside the full metrics file: what `dvc metrics show` prints."""
    atomic_write_json(path, {k: metrics[k] for k in keys if k in metrics})


def run_tag(stage: str, data: Path | None, root: Path) -> str:
    """The MLflow `dvc.stage` tag of an evaluation: the stage's name, and the dataset's where it is not the
    pipeline's own (the look-shift split, a user's), so runs on other data do not pass for the stage's."""
    if data is None:
        return stage
    where = data.resolve()
    return f"{stage} on {where.relative_to(root.resolve()) if where.is_relative_to(root.resolve()) else where}"
