"""Finetuning the detector on mined frames, on the shared training loop: the parent's weights, only its
detection heads trainable (`ropose.detect.train.freeze`), the mined split mixed with a share of the
original training frames, and every epoch's weights kept for the curve (thesis fig. 5.14)."""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from torch import nn
from torch.utils.data import ConcatDataset, Dataset, Subset

from ropose.detect.config import DetectorConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.model import load_detector_state
from ropose.detect.train import train_detector
from ropose.finetune.config import FinetuneConfig
from ropose.training import CHECKPOINT_LAST, EpochResult, TrainResult


class MixedDataset(Dataset):
    """Datasets one after another, each told the epoch (their augmentation draws from it)."""

    def __init__(self, parts: Sequence[Dataset]) -> None:
        self.parts = list(parts)
        self.joined = ConcatDataset(self.parts)

    def set_epoch(self, epoch: int) -> None:
        for part in self.parts:
            target = part.dataset if isinstance(part, Subset) else part
            if hasattr(target, "set_epoch"):
                target.set_epoch(epoch)

    def __len__(self) -> int:
        return len(self.joined)

    def __getitem__(self, i: int) -> Any:
        return self.joined[i]


def original_share(original: DetectionDataset, mined: int, share: float, seed: int) -> Subset:
    """``share`` x ``mined`` frames of the original training set, drawn once with ``seed``."""
    count = min(len(original), round(share * mined))
    picks = np.random.default_rng(seed).choice(len(original), size=count, replace=False)
    return Subset(original, sorted(int(i) for i in picks))


def parent_config(parent: Path, expected: DetectorConfig) -> DetectorConfig:
    """The parent detector's own config (its cuts and views); a checkpoint of another architecture than
    ``expected`` is refused by name."""
    state = load_detector_state(parent, expected)
    return DetectorConfig.model_validate({**state["model_config"], "pretrained_backbone": None})


def epoch_file(out_dir: Path, epoch: int) -> Path:
    return out_dir / f"epoch_{epoch + 1}.pt"


@dataclass(frozen=True)
class Finetuned:
    result: TrainResult
    epochs: list[Path]  # the weights after each epoch, epoch 1 first


def finetune_detector(parent: Path, model_cfg: DetectorConfig, cfg: FinetuneConfig, train_set: Dataset, out_dir: Path,
                      on_epoch: Callable[[EpochResult, Path], None] | None = None,
                      progress: bool = True) -> Finetuned:
    """Train ``parent``'s heads on ``train_set`` for ``cfg.curve_epochs`` epochs (checkpoints in ``out_dir``);
    after each, its weights are copied to epoch_<k>.pt and ``on_epoch`` sees them. Minutes long, it never
    resumes: an interrupted run starts again and, seeded, ends with the same weights."""
    train_cfg = cfg.train.model_copy(update={"epochs": max(cfg.curve_epochs, cfg.train.epochs)})

    def keep(e: EpochResult) -> None:
        target = epoch_file(out_dir, e.epoch)
        tmp = target.with_suffix(".tmp")
        shutil.copyfile(out_dir / CHECKPOINT_LAST, tmp)
        tmp.replace(target)
        if on_epoch is not None:
            on_epoch(e, target)

    # no validation ranks the epochs: the kept model is the one after train.epochs, a setting
    result = train_detector(model_cfg, train_cfg, train_set, out_dir, val_set=None, resume=False, init_from=parent,
                            on_epoch=keep, validator=_no_validation, progress=progress)
    return Finetuned(result, [epoch_file(out_dir, e.epoch) for e in result.epochs])


def _no_validation(model: nn.Module) -> dict[str, float]:
    return {}
