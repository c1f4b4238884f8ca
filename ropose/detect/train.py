"""Training the detector on the shared loop (`ropose.training`): what is its own is torchvision's
detection loss, AdamW or SGD with a warm-up, validation robot AP50 ranking the epochs, and a freeze
API (all layers, or only the detection heads) for the self-supervised finetune.

Frozen means bit-identical: frozen parameters get no gradient and are left out of the optimiser
(no weight decay, no momentum), and frozen BatchNorm layers stay in eval mode so their running
statistics do not move either (the original code's freezing was a no-op).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.utils.data import Dataset

from ropose.detect.config import DetectorConfig, DetectTrainConfig, Freeze
from ropose.detect.data import DetectionDataset, collate
from ropose.detect.model import (
    KIND,
    build_detector,
    check_family,
    head_parameter_names,
    load_detector_state,
    to_model_input,
)
from ropose.detect.thresholds import evaluate_boxes
from ropose.runtime import autocast
from ropose.training import EpochResult, TrainResult, fit

SCORE_KEY = "robot.ap_50"


# --- freezing -------------------------------------------------------------------------------------
def freeze(model: nn.Module, cfg: DetectorConfig, mode: Freeze) -> list[str]:
    """Switch gradients off outside the heads (mode 'backbone'); returns the trainable names."""
    heads = set(head_parameter_names(model, cfg))
    for name, p in model.named_parameters():
        p.requires_grad_(mode == "none" or name in heads)
    return [n for n, p in model.named_parameters() if p.requires_grad]


def set_train_mode(model: nn.Module) -> None:
    """model.train(), except that BatchNorm layers with frozen parameters keep their statistics."""
    model.train()
    for m in model.modules():
        if isinstance(m, nn.modules.batchnorm._BatchNorm) and not any(p.requires_grad for p in m.parameters()):
            m.eval()


def _targets(targets: list[dict[str, torch.Tensor]], device: torch.device) -> list[dict[str, torch.Tensor]]:
    return [{"boxes": t["boxes"].to(device), "labels": t["labels"].to(device)} for t in targets]


@dataclass
class DetectorTask:
    """The detector's part of the loop: torchvision's losses on a batch of images and boxes, and per-class
    box metrics on the val set (``validate`` may be replaced, e.g. by a benchmark's cheaper one)."""

    model_cfg: DetectorConfig
    cfg: DetectTrainConfig
    val_set: DetectionDataset | None = None
    validator: Callable[[nn.Module], dict[str, float]] | None = None
    kind: str = KIND
    score_key: str = SCORE_KEY
    collate: Callable[[list[Any]], Any] | None = collate

    def model_config(self) -> dict[str, Any]:
        return self.model_cfg.model_dump()

    def check_compatible(self, path: Path, state: dict[str, Any]) -> None:
        check_family(path, state, self.model_cfg)

    def loss(self, model: nn.Module, batch: tuple[list[torch.Tensor], list[dict[str, torch.Tensor]]],
             device: torch.device) -> tuple[torch.Tensor, dict[str, torch.Tensor], int]:
        images, targets = batch
        with autocast(device, self.cfg.bf16):
            parts = model(to_model_input(images, device), _targets(targets, device))
        loss = sum(v.float() for v in parts.values())
        assert isinstance(loss, torch.Tensor)
        return loss, parts, len(images)

    def validate(self, model: nn.Module) -> dict[str, float]:
        if self.validator is not None:
            return self.validator(model)
        if self.val_set is None:
            return {}
        return evaluate_boxes(model, self.val_set, self.model_cfg.score_threshold, self.cfg.device, self.cfg.bf16,
                              self.cfg.batch_size)

    def train_mode(self, model: nn.Module) -> None:
        set_train_mode(model)


def build_trainable(model_cfg: DetectorConfig, mode: Freeze, init_from: Path | None = None) -> nn.Module:
    """The detector to train: built from ``model_cfg``, optionally from another checkpoint's weights
    (finetuning), with everything outside the heads frozen for mode 'backbone'."""
    model = build_detector(model_cfg)
    if init_from is not None:
        model.load_state_dict(load_detector_state(init_from, model_cfg)["model"])
    freeze(model, model_cfg, mode)
    return model


def train_detector(model_cfg: DetectorConfig, cfg: DetectTrainConfig, train_set: Dataset, out_dir: Path,
                   val_set: DetectionDataset | None = None, resume: bool = False, init_from: Path | None = None,
                   on_epoch: Callable[[EpochResult], None] | None = None, fingerprint: str = "",
                   validator: Callable[[nn.Module], dict[str, float]] | None = None,
                   progress: bool = True) -> TrainResult:
    """Train, validating on ``val_set`` (robot AP50 ranks the epochs; or by ``validator``) and checkpointing
    every epoch into ``out_dir``. ``init_from`` starts from another checkpoint's weights (finetuning);
    ``resume`` continues last.pt of a run with the same ``fingerprint``."""
    task = DetectorTask(model_cfg, cfg, val_set, validator)
    return fit(lambda: build_trainable(model_cfg, cfg.freeze, init_from), task, cfg, train_set, out_dir,
               resume=resume, fingerprint=fingerprint, on_epoch=on_epoch, progress=progress)
