"""Training the detector: SGD or AdamW with warm-up and a schedule (the exponential decay of eq. 3.14), bf16
autocast on CPU where supported, atomic checkpoints every epoch, resume, a NaN guard, and a
freeze API (all layers, or only the detection heads) for the self-supervised finetune.

Frozen means bit-identical: frozen parameters get no gradient and are left out of the optimiser
(no weight decay, no momentum), and frozen BatchNorm layers stay in eval mode so their running
statistics do not move either (the original code's freezing was a no-op).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import torch
from pydantic import Field
from torch import nn
from torch.profiler import record_function
from torch.utils.data import DataLoader, Dataset

from ropose.detect.data import collate
from ropose.detect.model import DetectorConfig, build_detector, head_parameter_names
from ropose.runtime import autocast, check_config, check_finite, load_state, resolve_device, save_state
from ropose.schedules import LrSchedule, lr_at, not_resumed_on
from ropose.structures import Strict

CHECKPOINT_LAST = "last.pt"
CHECKPOINT_BEST = "best.pt"
Freeze = Literal["none", "backbone"]


class DetectTrainConfig(Strict):
    epochs: int = Field(default=10, ge=1)
    batch_size: int = Field(default=8, ge=1)
    optimizer: Literal["sgd", "adamw"] = "adamw"
    lr: float = Field(default=1e-3, gt=0)
    lr_schedule: LrSchedule = Field(
        default="exponential", description="exponential: lr0 exp(-k epoch) (eq. 3.14); cosine: lr0 to ~0 at the end")
    lr_decay: float = Field(default=0.1, ge=0, description="k of the exponential schedule")
    warmup_steps: int = Field(default=100, ge=0, description="linear warm-up from lr0 / 100")
    momentum: float = Field(default=0.9, ge=0)
    weight_decay: float = Field(default=1e-4, ge=0)
    grad_clip: float | None = Field(default=10.0, gt=0)
    freeze: Freeze = Field(default="none", description="none: train all layers; backbone: only the heads")
    tune_threshold: bool = Field(default=True, description="after training, cut each class at the score that "
                                 "maximises its F1@0.5 on val (else at the model's score_threshold)")
    workers: int = Field(default=2, ge=0)
    device: Literal["auto", "cpu", "cuda"] = "auto"
    bf16: bool = True
    channels_last: bool = True
    seed: int = 0


@dataclass(frozen=True)
class DetectEpoch:
    epoch: int
    train_loss: float
    losses: dict[str, float]
    val: dict[str, float]
    lr: float
    seconds: float
    images_per_second: float


@dataclass
class DetectTrainResult:
    epochs: list[DetectEpoch] = field(default_factory=list)
    best_epoch: int = -1
    checkpoint: Path | None = None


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


# --- checkpoints ------------------------------------------------------------------------------------
def save_detector(path: Path, model: nn.Module, optimizer: torch.optim.Optimizer | None, epoch: int,
                  cfg: DetectorConfig, extra: dict[str, Any]) -> None:
    save_state(path, {"model": model.state_dict(), "epoch": epoch, "detector_config": cfg.model_dump(),
                      "optimizer": optimizer.state_dict() if optimizer is not None else None, **extra})


def load_detector_state(path: Path, expected: DetectorConfig | None = None) -> dict[str, Any]:
    """weights_only=True; a checkpoint of another family or width is refused by name."""
    state = load_state(path, ("model", "detector_config"), "detector")
    if expected is not None:
        check_family(path, state, expected)
    return state


def check_family(path: Path, state: dict[str, Any], expected: DetectorConfig) -> None:
    check_config(path, DetectorConfig.model_validate(state["detector_config"]), expected, ("family", "fpn_channels",
                                                                                          "head_convs"))


def load_detector(path: Path, overrides: dict[str, Any] | None = None) -> tuple[nn.Module, DetectorConfig]:
    """The model of a checkpoint; ``overrides`` may change inference settings (thresholds, size)."""
    state = load_detector_state(path)
    cfg = DetectorConfig.model_validate({**state["detector_config"], "pretrained_backbone": None,
                                         **(overrides or {})})
    model = build_detector(cfg)
    model.load_state_dict(state["model"])
    return model.eval(), cfg


# --- the loop ---------------------------------------------------------------------------------------
def to_model_input(images: list[torch.Tensor], device: torch.device) -> list[torch.Tensor]:
    """uint8 (3, H, W) -> float in [0, 1] on the device; the model normalises itself."""
    return [im.to(device, non_blocking=True).float().div_(255.0) for im in images]


def _targets(targets: list[dict[str, torch.Tensor]], device: torch.device) -> list[dict[str, torch.Tensor]]:
    return [{"boxes": t["boxes"].to(device), "labels": t["labels"].to(device)} for t in targets]


def resumable_settings(cfg: DetectTrainConfig) -> str:
    """What a checkpoint must share with ``cfg`` to be continued (as the pose trainer's); the score
    thresholds are tuned after training and do not make a finished run another one."""
    return cfg.model_dump_json(exclude=not_resumed_on(cfg.lr_schedule) | {"tune_threshold"})


def build_optimizer(params: list[nn.Parameter], cfg: DetectTrainConfig) -> torch.optim.Optimizer:
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)
    return torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)


def learning_rate(cfg: DetectTrainConfig, epoch: int, step: int) -> float:
    """The epoch's scheduled lr, after a linear warm-up over the first steps of the run."""
    lr = lr_at(cfg.lr_schedule, cfg.lr, epoch, cfg.epochs, cfg.lr_decay)
    if step < cfg.warmup_steps:
        lr *= 0.01 + 0.99 * step / cfg.warmup_steps
    return lr


def _loader(dataset: Dataset, cfg: DetectTrainConfig, shuffle: bool) -> DataLoader:
    # not persistent: each epoch's workers must see the dataset's new epoch (augmentation)
    return DataLoader(dataset, batch_size=cfg.batch_size, shuffle=shuffle, num_workers=cfg.workers,
                      collate_fn=collate, drop_last=shuffle and len(dataset) >= 2 * cfg.batch_size,  # type: ignore[arg-type]
                      generator=torch.Generator().manual_seed(cfg.seed))


def train_detector(
    model_cfg: DetectorConfig,
    cfg: DetectTrainConfig,
    train_set: Dataset,
    out_dir: Path,
    validate: Callable[[nn.Module], dict[str, float]],
    score_key: str,
    resume: bool = False,
    init_from: Path | None = None,
    on_epoch: Callable[[DetectEpoch], None] | None = None,
    fingerprint: str = "",
) -> DetectTrainResult:
    """Train, validating (``validate(model)`` -> metrics; ``score_key`` ranks epochs) and
    checkpointing every epoch into ``out_dir``. ``init_from`` starts from another checkpoint's
    weights (finetuning); ``resume`` continues last.pt of a run with the same ``fingerprint``."""
    device = resolve_device(cfg.device)
    torch.manual_seed(cfg.seed)
    model = build_detector(model_cfg)
    if init_from is not None:
        model.load_state_dict(load_detector_state(init_from, model_cfg)["model"])
    model = model.to(device)
    if cfg.channels_last:
        model = model.to(memory_format=torch.channels_last)
    trainable = set(freeze(model, model_cfg, cfg.freeze))
    optimizer = build_optimizer([p for n, p in model.named_parameters() if n in trainable], cfg)
    result = DetectTrainResult()
    start_epoch, best, step = 0, -math.inf, 0
    last = out_dir / CHECKPOINT_LAST
    # another run's checkpoint (other settings, maybe another family) is never continued: compare
    # fingerprints before the family check, which would refuse it
    state = load_detector_state(last) if resume and last.is_file() else None
    if state is not None and state.get("fingerprint") == fingerprint:
        check_family(last, state, model_cfg)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        start_epoch, best = int(state["epoch"]) + 1, float(state.get("best_score", -math.inf))
        result.best_epoch, step = int(state.get("best_epoch", -1)), int(state.get("step", 0))
        result.epochs = [DetectEpoch(**h) for h in state.get("history", [])]
    loader = _loader(train_set, cfg, shuffle=True)
    for epoch in range(start_epoch, cfg.epochs):
        if hasattr(train_set, "set_epoch"):
            train_set.set_epoch(epoch)
        losses, seconds, seen, step = _train_epoch(model, loader, optimizer, device, cfg, epoch, step, last)
        model.eval()
        val = validate(model)
        score = val.get(score_key, -math.inf)
        if score > best or result.best_epoch < 0:
            best, result.best_epoch = score, epoch
            save_detector(out_dir / CHECKPOINT_BEST, model, None, epoch, model_cfg, {"val": val})
        er = DetectEpoch(epoch, losses.pop("total"), losses, val, learning_rate(cfg, epoch, step), seconds,
                         seen / max(seconds, 1e-9))
        result.epochs.append(er)
        # the history travels with the checkpoint: a resumed run still reports every epoch
        save_detector(last, model, optimizer, epoch, model_cfg, {"best_score": best, "best_epoch": result.best_epoch,
                                                                  "step": step, "fingerprint": fingerprint,
                                                                  "history": [asdict(e) for e in result.epochs]})
        if on_epoch:
            on_epoch(er)
    result.checkpoint = out_dir / CHECKPOINT_BEST
    return result


def train_step(model: nn.Module, images: list[torch.Tensor], targets: list[dict[str, torch.Tensor]],
               optimizer: torch.optim.Optimizer, params: list[nn.Parameter], device: torch.device,
               cfg: DetectTrainConfig, check: Callable[[torch.Tensor], None] | None = None
               ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """One optimiser step on a batch; returns the total loss and its parts. ``check`` sees the loss
    before the backward pass (the NaN guard); the phases are named for torch.profiler."""
    with record_function("forward"):
        x = to_model_input(images, device)
        with autocast(device, cfg.bf16):
            parts = model(x, _targets(targets, device))
        loss = sum(v.float() for v in parts.values())
    assert isinstance(loss, torch.Tensor)
    if check is not None:
        check(loss)
    with record_function("backward"):
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip:
            nn.utils.clip_grad_norm_(params, cfg.grad_clip)
    with record_function("optimizer"):
        optimizer.step()
    return loss, parts


def _train_epoch(model: nn.Module, loader: DataLoader, optimizer: torch.optim.Optimizer, device: torch.device,
                 cfg: DetectTrainConfig, epoch: int, step: int, last: Path) -> tuple[dict[str, float], float, int, int]:
    set_train_mode(model)
    start = time.perf_counter()
    sums: dict[str, float] = {}
    seen = 0
    params = [p for group in optimizer.param_groups for p in group["params"]]
    for batch_step, (images, targets) in enumerate(loader):
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(cfg, epoch, step)

        def finite(loss: torch.Tensor, batch_step: int = batch_step) -> None:
            check_finite(loss, epoch, batch_step, last)

        loss, parts = train_step(model, images, targets, optimizer, params, device, cfg, finite)
        n = len(images)
        for k, v in {"total": loss, **parts}.items():
            sums[k] = sums.get(k, 0.0) + float(v.detach()) * n
        seen += n
        step += 1
    return {k: v / max(seen, 1) for k, v in sums.items()}, time.perf_counter() - start, seen, step


