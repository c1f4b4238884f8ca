"""Training the keypoint network on the shared loop (`ropose.training`): what is its own is the weighted
heatmap MSE (eq. 3.13), Adam or SGD with the exponential decay of eq. 3.14 (from the schedule
registry), and validation PCK@0.2 ranking the epochs; then `export_pose_model` writes the model users
load (`PoseEstimator`), with its card.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torch.utils.data import DataLoader, Dataset

from ropose.metrics.keypoints import KeypointErrors
from ropose.pose.config import DecodeConfig, PoseModelConfig, PoseTrainConfig
from ropose.pose.loss import heatmap_loss
from ropose.pose.model import KIND, PoseCard, build_pose_model, check_pose_architecture, checkpoint_config
from ropose.pose.predict import facing_accuracy, predict_batches
from ropose.runtime import autocast, resolve_device, save_state
from ropose.training import EpochResult, TrainResult, fit, load_checkpoint

VAL_DECODE = DecodeConfig(upsample="none", refine="quarter")  # cheap, good enough to rank epochs
SCORE_KEY = "pck_0.2"


def validation_pck(pred: dict[str, Any], name: str) -> dict[str, float]:
    errors = KeypointErrors.compute(pred[f"pred/{name}"], pred["gt"], pred["valid"], pred["ref"])
    return {f"pck_{a}": errors.pck(a)[1] for a in (0.2, 0.5, 0.8)}


@dataclass
class PoseTask:
    """The pose network's part of the loop: its loss on a `PoseDataset` batch and validation PCK."""

    model_cfg: PoseModelConfig
    cfg: PoseTrainConfig
    val_set: Dataset
    flip_permutation: list[int] | None = None
    kind: str = KIND
    score_key: str = SCORE_KEY
    collate: None = None

    def model_config(self) -> dict[str, Any]:
        return checkpoint_config(self.model_cfg)

    def check_compatible(self, path: Path, state: dict[str, Any]) -> None:
        check_pose_architecture(path, state, self.model_cfg)  # same fingerprint, same model: this refuses a forged one

    def loss(self, model: nn.Module, batch: dict[str, torch.Tensor], device: torch.device
             ) -> tuple[torch.Tensor, dict[str, torch.Tensor], int]:
        x = batch["image"].to(device, non_blocking=True)
        if self.cfg.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        with autocast(device, self.cfg.bf16):
            pred = model(x)
        facing = batch.get("facing_weight")
        loss = heatmap_loss(pred, batch["target"].to(device), batch["target_weight"].to(device),
                            self.cfg.foreground_weight, None if facing is None else facing.to(device))
        return loss, {}, x.shape[0]

    def validate(self, model: nn.Module) -> dict[str, float]:
        loader = DataLoader(self.val_set, batch_size=self.cfg.batch_size, num_workers=self.cfg.workers,
                            generator=torch.Generator().manual_seed(self.cfg.seed))
        val = predict_batches(model, loader, resolve_device(self.cfg.device), self.cfg.bf16, self.cfg.channels_last,
                              {"val": VAL_DECODE}, self.model_cfg.input_size, self.flip_permutation,
                              self.model_cfg.sides == "viewer")
        return {"loss": float(val["loss"]), **validation_pck(val, "val"), **facing_accuracy(val)}

    def train_mode(self, model: nn.Module) -> None:
        model.train()


def train_pose(model_cfg: PoseModelConfig, cfg: PoseTrainConfig, train_set: Dataset, val_set: Dataset, out_dir: Path,
               resume: bool = False, on_epoch: Callable[[EpochResult], None] | None = None, fingerprint: str = "",
               progress: bool = True) -> TrainResult:
    """Train, validating and checkpointing every epoch into ``out_dir`` (last.pt, best.pt): `ropose.training.fit`."""
    return fit(lambda: build_pose_model(model_cfg), PoseTask(model_cfg, cfg, val_set), cfg, train_set, out_dir,
               resume=resume, fingerprint=fingerprint, on_epoch=on_epoch, progress=progress)


def export_pose_model(best: Path, target: Path, card: PoseCard) -> None:
    """Write the ``best`` checkpoint, without optimiser state, as ``target`` with the card it runs at."""
    state = load_checkpoint(best, KIND)
    state["optimizer"] = None
    state["card"] = card.model_dump(mode="json")
    save_state(target, state)


__all__ = ["EpochResult", "PoseTask", "PoseTrainConfig", "export_pose_model", "train_pose", "validation_pck"]
