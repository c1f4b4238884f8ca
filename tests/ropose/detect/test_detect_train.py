"""Detector training: it learns (against the untrained model), resumes, and stops on a NaN loss."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import torch

from ropose.dataset import open_split
from ropose.detect.config import DetectAugmentConfig, DetectDataConfig, DetectorConfig, DetectTrainConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.model import load_detector, load_detector_state
from ropose.detect.train import train_detector
from ropose.errors import RoposeError
from ropose.runtime import TrainingDiverged
from ropose.sim.recorder import generate
from ropose.training import CHECKPOINT_LAST, learning_rate, resumable_settings, runtime_fingerprint
from tests.helpers import assert_resume_is_exact, small_sim_config

MODEL = DetectorConfig(input_size=(96, 128), score_threshold=0.05, fpn_channels=64)
DATA = DetectDataConfig(augment=DetectAugmentConfig(enabled=False))


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(splits={"train": 16}, sequences={"count": 0}, humans={"count": [0, 0]}), out)
    return out / "train"


def _data(split: Path) -> DetectionDataset:
    return DetectionDataset([open_split(split)], DATA, MODEL.input_size, train=True, seed=0)


def _cfg(**kw: object) -> DetectTrainConfig:
    return DetectTrainConfig.model_validate({"epochs": 2, "batch_size": 4, "workers": 0, "lr": 2e-3,
                                             "lr_decay": 0.0, "warmup_steps": 4, **kw})



def test_the_learning_rate_warms_up_then_follows_the_schedule() -> None:
    cfg = DetectTrainConfig(epochs=10, lr=1e-3, lr_decay=0.1, warmup_steps=100)
    assert learning_rate(cfg, 0, 0) == pytest.approx(1e-5) and learning_rate(cfg, 0, 100) == 1e-3
    assert learning_rate(cfg, 5, 500) == pytest.approx(1e-3 * 0.6065, rel=1e-4)
    assert learning_rate(cfg.model_copy(update={"lr_schedule": "cosine"}), 5, 500) == pytest.approx(5e-4)


def test_an_extended_run_resumes_only_where_the_schedule_ignores_the_epoch_count() -> None:
    exp = DetectTrainConfig(epochs=9)
    assert resumable_settings(exp) == resumable_settings(exp.model_copy(update={"epochs": 15, "workers": 0,
                                                                                "tune_threshold": False}))
    cos = exp.model_copy(update={"lr_schedule": "cosine"})
    assert resumable_settings(cos) != resumable_settings(cos.model_copy(update={"epochs": 15}))
    assert resumable_settings(exp) != resumable_settings(exp.model_copy(update={"lr_decay": 0.25}))


@pytest.mark.slow
def test_training_learns_against_an_untrained_baseline(split: Path, tmp_path: Path) -> None:
    ds = _data(split)
    untrained = train_detector(MODEL, _cfg(epochs=1, lr=1e-12), ds, tmp_path / "untrained", ds).epochs[0]
    result = train_detector(MODEL, _cfg(epochs=14), ds, tmp_path, ds)
    best = max(e.val["robot.ap_50"] for e in result.epochs)
    assert best > untrained.val["robot.ap_50"] + 0.3, (best, untrained.val["robot.ap_50"])
    assert result.epochs[-1].train_loss < 0.7 * result.epochs[0].train_loss
    model, cfg = load_detector(tmp_path / "best.pt")
    assert cfg.family == "fcos_resnet18" and not model.training


def test_resume_continues_from_the_last_epoch(split: Path, tmp_path: Path) -> None:
    ds = _data(split)
    train_detector(MODEL, _cfg(epochs=1), ds, tmp_path, ds, fingerprint="a")
    again = train_detector(MODEL, _cfg(epochs=2), ds, tmp_path, ds, resume=True,
                           fingerprint="a")
    assert [e.epoch for e in again.epochs] == [0, 1]  # epoch 0's record comes back from the checkpoint
    assert load_detector_state(tmp_path / CHECKPOINT_LAST)["epoch"] == 1
    finished = train_detector(MODEL, _cfg(epochs=2), ds, tmp_path, ds, resume=True,
                              fingerprint="a")
    assert [e.epoch for e in finished.epochs] == [0, 1] and finished.epochs[1] == again.epochs[1]


def test_a_longer_runs_checkpoint_is_not_taken_for_a_shorter_run(split: Path, tmp_path: Path) -> None:
    # the exponential schedule leaves the epoch count out of the fingerprint; 2 epochs done are not a 1-epoch run
    ds = _data(split)
    train_detector(MODEL, _cfg(epochs=2, lr_schedule="exponential"), ds, tmp_path, ds, fingerprint="a")
    shorter = train_detector(MODEL, _cfg(epochs=1, lr_schedule="exponential"), ds, tmp_path, ds, resume=True,
                             fingerprint="a")
    assert [e.epoch for e in shorter.epochs] == [0]
    assert load_detector_state(tmp_path / CHECKPOINT_LAST)["epoch"] == 0


class _Poison(DetectionDataset):
    """From the second epoch on, every image is NaN: the loss goes NaN."""

    def __getitem__(self, i: int):  # type: ignore[no-untyped-def]
        image, target = super().__getitem__(i)
        return (image.float() * float("nan") if self.epoch >= 1 else image), target


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(split: Path, tmp_path: Path) -> None:
    ds = _Poison([open_split(split)], DATA, MODEL.input_size, train=True, seed=0)
    with pytest.raises(TrainingDiverged, match="last good checkpoint"):
        train_detector(MODEL, _cfg(epochs=3), ds, tmp_path, _data(split))
    state = load_detector_state(tmp_path / CHECKPOINT_LAST)
    assert state["epoch"] == 0
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())


def test_resume_over_another_familys_checkpoint_starts_afresh(split: Path, tmp_path: Path) -> None:
    ds = _data(split)
    train_detector(MODEL, _cfg(epochs=1), ds, tmp_path, ds, fingerprint="old")
    other = MODEL.model_copy(update={"fpn_channels": 96})
    again = train_detector(other, _cfg(epochs=1), ds, tmp_path, ds, resume=True,
                           fingerprint="new")
    assert [e.epoch for e in again.epochs] == [0]
    stored = load_detector_state(tmp_path / CHECKPOINT_LAST, other)["fingerprint"]
    assert stored == runtime_fingerprint("new", _cfg(epochs=1), torch.device("cpu"), 1)


def test_a_checkpoint_of_another_family_is_refused(split: Path, tmp_path: Path) -> None:
    ds = _data(split)
    train_detector(MODEL, _cfg(epochs=1), ds, tmp_path, ds)
    other = MODEL.model_copy(update={"family": "ssdlite_mobilenet_v3"})
    with pytest.raises(RoposeError, match="family"):
        load_detector_state(tmp_path / CHECKPOINT_LAST, other)





def test_an_interrupted_run_resumes_to_the_weights_of_an_uninterrupted_one(split: Path, tmp_path: Path) -> None:
    ds = DetectionDataset([open_split(split)], DetectDataConfig(), MODEL.input_size, train=True, seed=0)
    cfg = _cfg(epochs=2)

    def train(out: Path, resume: bool, on_epoch: Any) -> Any:
        return train_detector(MODEL, cfg, ds, out, ds, resume=resume, fingerprint="f", on_epoch=on_epoch)

    assert_resume_is_exact(train, lambda path: load_detector_state(path)["model"], tmp_path)
