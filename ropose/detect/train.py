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
from typing import Any, ClassVar, Literal

import torch
from pydantic import Field
from torch import nn
from torch.utils.data import Dataset

from ropose.detect.data import DetectionDataset, collate
from ropose.detect.model import (
    KIND,
    DetectorConfig,
    build_detector,
    check_family,
    head_parameter_names,
    load_detector_state,
    to_model_input,
)
from ropose.detect.thresholds import evaluate_boxes
from ropose.runtime import autocast
from ropose.training import EpochResult, OptimizerName, TrainConfig, TrainResult, fit

Freeze = Literal["none", "backbone"]
SCORE_KEY = "robot.ap_50"


class DetectTrainConfig(TrainConfig):
    after_training: ClassVar[frozenset[str]] = frozenset({"tune_threshold"})

    batch_size: int = Field(default=8, ge=1)
    optimizer: OptimizerName = "adamw"
    lr_decay: float = Field(default=0.1, ge=0, description="k of the exponential schedule")
    warmup_steps: int = Field(default=100, ge=0, description="linear warm-up from lr0 / 100")
    weight_decay: float = Field(default=1e-4, ge=0)
    grad_clip: float | None = Field(default=10.0, gt=0)
    freeze: Freeze = Field(default="none", description="none: train all layers; backbone: only the heads")
    tune_threshold: bool = Field(default=True, description="after training, cut each class at the score that "
                                 "maximises its F1@0.5 on val (else at the model's score_threshold)")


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
