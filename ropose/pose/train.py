"""Training the keypoint network: weighted heatmap MSE (eq. 3.13), SGD or Adam with the exponential
decay of eq. 3.14, bf16 autocast and channels_last on CPU where supported, atomic checkpoints
every epoch, resume, and a NaN guard that stops and keeps the last good checkpoint.

Runs in one process or under `torchrun` (DDP: gloo on CPU, nccl on CUDA); only rank 0 validates,
writes checkpoints and reports.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.distributed as dist
from pydantic import Field
from torch import nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from ropose.evaluate.keypoints import KeypointErrors
from ropose.pose.decode import DecodeConfig, decode_heatmaps
from ropose.pose.model import PoseModelConfig, build_pose_model
from ropose.runtime import (  # noqa: F401  (TrainingDiverged, bf16_supported: part of this module's API)
    TrainingDiverged,
    autocast,
    bf16_supported,
    check_config,
    check_finite,
    init_distributed,
    load_state,
    resolve_device,
    save_state,
    unwrap,
)
from ropose.schedules import LrSchedule, lr_at, not_resumed_on
from ropose.structures import Strict

CHECKPOINT_LAST = "last.pt"
CHECKPOINT_BEST = "best.pt"


class TrainConfig(Strict):
    epochs: int = Field(default=10, ge=1)
    batch_size: int = Field(default=32, ge=1)
    optimizer: Literal["sgd", "adam"] = "adam"
    lr: float = Field(default=1e-3, gt=0)
    lr_schedule: LrSchedule = Field(
        default="exponential", description="exponential: lr0 exp(-k epoch) (eq. 3.14); cosine: lr0 to ~0 at the end")
    lr_decay: float = Field(default=1e-3, ge=0, description="k of the exponential schedule")
    momentum: float = Field(default=0.9, ge=0)
    weight_decay: float = Field(default=0.0, ge=0)
    workers: int = Field(default=2, ge=0, description="DataLoader worker processes")
    device: Literal["auto", "cpu", "cuda"] = "auto"
    bf16: bool = Field(default=True, description="bf16 autocast where the device supports it")
    channels_last: bool = True
    seed: int = 0
    grad_clip: float | None = Field(default=None, gt=0)
    foreground_weight: float = Field(default=0.0, ge=0, description="extra loss weight on the heatmap peaks")


@dataclass(frozen=True)
class EpochResult:
    epoch: int
    train_loss: float
    val_loss: float
    val_pck: dict[str, float]
    lr: float
    seconds: float
    images_per_second: float


@dataclass
class TrainResult:
    epochs: list[EpochResult] = field(default_factory=list)
    best_epoch: int = -1
    checkpoint: Path | None = None


# --- loss ------------------------------------------------------------------------------------------
def heatmap_loss(pred: torch.Tensor, target: torch.Tensor, joint_weight: torch.Tensor,
                 foreground_weight: float = 0.0) -> torch.Tensor:
    """MSE over all maps (eq. 3.13); a joint's map counts only where its label does (the background
    map always). ``foreground_weight`` > 0 weighs each joint-map pixel by 1 + fw * target: the peaks
    cover ~3 % of a map, and from scratch plain MSE first learns to predict zeros everywhere."""
    b, maps = pred.shape[:2]
    k = joint_weight.shape[1]
    err = (pred.float() - target) ** 2
    if foreground_weight > 0:
        err = torch.cat([err[:, :k] * (1 + foreground_weight * target[:, :k]), err[:, k:]], dim=1)
    w = torch.ones((b, maps), dtype=torch.float32, device=pred.device)
    w[:, :k] = joint_weight
    return (err.mean(dim=(2, 3)) * w).mean()


# --- checkpoints -----------------------------------------------------------------------------------
def save_checkpoint(path: Path, model: nn.Module, optimizer: torch.optim.Optimizer | None, epoch: int,
                    model_cfg: PoseModelConfig, extra: dict[str, Any]) -> None:
    """Atomic: written to a temporary file, then renamed over the old one. Without the start weights'
    path: they are in the trained weights already, and a path would tie the file's bytes to this checkout."""
    config = model_cfg.model_dump(exclude={"pretrained_weights"})
    save_state(path, {"model": unwrap(model).state_dict(), "epoch": epoch, "model_config": config,
                      "optimizer": optimizer.state_dict() if optimizer is not None else None, **extra})


def load_checkpoint(path: Path, expected: PoseModelConfig | None = None) -> dict[str, Any]:
    """Load with weights_only=True; a checkpoint of another architecture or joint count is refused."""
    state = load_state(path, ("model", "model_config"), "pose")
    if expected is not None:
        check_architecture(path, state, expected)
    return state


ARCHITECTURE_KEYS = ("backbone", "num_joints", "background_map", "deconv_channels", "deconv_layers", "skips")


def check_architecture(path: Path, state: dict[str, Any], expected: PoseModelConfig) -> None:
    check_config(path, PoseModelConfig.model_validate(state["model_config"]), expected, ARCHITECTURE_KEYS)


def load_model(path: Path, expected: PoseModelConfig | None = None) -> tuple[nn.Module, PoseModelConfig]:
    state = load_checkpoint(path, expected)
    cfg = PoseModelConfig.model_validate(state["model_config"]).without_start_weights()
    model = build_pose_model(cfg)
    model.load_state_dict(state["model"])
    return model.eval(), cfg


# --- the loop --------------------------------------------------------------------------------------
def _optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    if cfg.optimizer == "sgd":
        return torch.optim.SGD(model.parameters(), lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)
    return torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


def learning_rate(cfg: TrainConfig, epoch: int) -> float:
    return lr_at(cfg.lr_schedule, cfg.lr, epoch, cfg.epochs, cfg.lr_decay)


def resumable_settings(cfg: TrainConfig) -> str:
    """What a checkpoint must share with ``cfg`` to be continued: everything but the worker count and,
    where the schedule does not depend on it (the exponential one), the epoch count, so a run may be
    extended and still match the same run trained from scratch."""
    return cfg.model_dump_json(exclude=not_resumed_on(cfg.lr_schedule))


def input_to_image(coords: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor:
    """Map (B,K,2) network-input points back to image pixels through each sample's (B,2,3) affine."""
    a, t = matrix[:, :, :2].double(), matrix[:, :, 2].double()
    return torch.linalg.solve(a, (coords.double() - t[:, None, :]).transpose(1, 2)).transpose(1, 2)


@torch.no_grad()
def forward_maps(model: nn.Module, x: torch.Tensor, device: torch.device, bf16: bool,
                 flipped: tuple[int, ...] = ()) -> torch.Tensor:
    """The network's float32 maps of a batch; ``flipped``: of the inputs flipped along those dims (see
    `DecodeConfig.views`), flipped back. No shift is needed after a flip: map pixel j and input pixel x
    flip together (decode.py's convention), and a robot's joints have no left/right pairs to swap."""
    with autocast(device, bf16):
        out = model(x.flip(flipped) if flipped else x)
    out = out.float()
    return out.flip(flipped) if flipped else out


@torch.no_grad()
def predict_batches(model: nn.Module, loader: DataLoader, device: torch.device, train_cfg: TrainConfig,
                    decodes: dict[str, DecodeConfig], input_size: tuple[int, int]) -> dict[str, np.ndarray]:
    """Run the model once over a loader and decode with every given method.

    Returns ground truth and, per method name, predictions in image pixels (``pred/<name>``,
    ``score/<name>``), plus the mean loss.
    """
    model.eval()
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("gt", "valid", "ref", "index")}
    for name in decodes:
        out[f"pred/{name}"], out[f"score/{name}"] = [], []
    losses = []
    views = {d.views() for d in decodes.values()}
    for batch in loader:
        x = batch["image"].to(device)
        if train_cfg.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        k = batch["keypoints"].shape[1]  # joint maps only, not the background
        heat = {(): forward_maps(model, x, device, train_cfg.bf16)}
        losses.append(float(heatmap_loss(heat[()], batch["target"].to(device), batch["target_weight"].to(device))))
        for flipped in sorted({f for v in views for f in v} - {()}):
            heat[flipped] = forward_maps(model, x, device, train_cfg.bf16, flipped)
        maps = {v: torch.stack([heat[f][:, :k] for f in v]).mean(0).cpu() for v in views}
        matrix = batch["matrix"]
        for name, decode in decodes.items():
            coords, scores, _ = decode_heatmaps(maps[decode.views()], decode, input_size,
                                                crop_sizes=batch["crop_size"])
            out[f"pred/{name}"].append(input_to_image(coords, matrix).numpy())
            out[f"score/{name}"].append(scores.numpy())
        out["gt"].append(input_to_image(batch["keypoints"], matrix).numpy())
        out["valid"].append((batch["visibility"] > 0).numpy())
        out["ref"].append(batch["ref_length"].numpy())
        out["index"].append(batch["index"].numpy())
    result = {k: np.concatenate(v) for k, v in out.items()}
    result["loss"] = np.array(float(np.mean(losses)) if losses else float("nan"))
    return result


def validation_pck(pred: dict[str, np.ndarray], name: str) -> dict[str, float]:
    errors = KeypointErrors.compute(pred[f"pred/{name}"], pred["gt"], pred["valid"], pred["ref"])
    return {f"pck_{a}": errors.pck(a)[1] for a in (0.2, 0.5, 0.8)}


def _loader(dataset: Dataset, cfg: TrainConfig, shuffle: bool, sampler: DistributedSampler | None = None,
            drop_last: bool = False) -> DataLoader:
    # workers are not persistent: each epoch's workers must see the dataset's new epoch (augmentation)
    return DataLoader(dataset, batch_size=cfg.batch_size, shuffle=shuffle and sampler is None, sampler=sampler,
                      num_workers=cfg.workers, drop_last=drop_last, generator=torch.Generator().manual_seed(cfg.seed))


def train_pose(
    model_cfg: PoseModelConfig,
    cfg: TrainConfig,
    train_set: Dataset,
    val_set: Dataset,
    out_dir: Path,
    resume: bool = False,
    on_epoch: Callable[[EpochResult], None] | None = None,
    fingerprint: str = "",
) -> TrainResult:
    """Train, validating and checkpointing every epoch into ``out_dir`` (last.pt, best.pt).

    With ``resume``, training continues from last.pt if it was written by a run with the same
    ``fingerprint`` (settings and data; the epoch count may grow); otherwise it starts afresh.
    """
    device = resolve_device(cfg.device)
    rank, world = init_distributed(device)
    torch.manual_seed(cfg.seed)
    model = build_pose_model(model_cfg).to(device)
    if cfg.channels_last:
        model = model.to(memory_format=torch.channels_last)
    optimizer = _optimizer(model, cfg)
    result = TrainResult()
    start_epoch, best = 0, -1.0
    last = out_dir / CHECKPOINT_LAST
    # another run's checkpoint (other settings, maybe another architecture) is never continued:
    # compare fingerprints before the architecture check, which would refuse it
    state = load_checkpoint(last) if resume and last.is_file() else None
    if state is not None and state.get("fingerprint") != fingerprint:
        state = None
    if state is not None:
        check_architecture(last, state, model_cfg)  # same fingerprint, same model: this refuses a forged one
    if state is not None:
        model.load_state_dict(state["model"])
        if state.get("optimizer"):
            optimizer.load_state_dict(state["optimizer"])
        start_epoch, best = int(state["epoch"]) + 1, float(state.get("best_pck", -1.0))
        result.best_epoch = int(state.get("best_epoch", -1))
        result.epochs = [EpochResult(**h) for h in state.get("history", [])]
    if world > 1:
        ids = [device.index] if device.type == "cuda" else None
        model = nn.parallel.DistributedDataParallel(model, device_ids=ids)
    sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, seed=cfg.seed) if world > 1 else None
    n_train = len(train_set)  # type: ignore[arg-type]
    train_loader = _loader(train_set, cfg, True, sampler, drop_last=n_train >= 2 * cfg.batch_size * world)
    val_loader = _loader(val_set, cfg, False)
    decode = {"val": DecodeConfig(upsample="none", refine="quarter")}  # cheap, good enough to rank epochs
    for epoch in range(start_epoch, cfg.epochs):
        lr = learning_rate(cfg, epoch)
        for group in optimizer.param_groups:
            group["lr"] = lr
        if hasattr(train_set, "set_epoch"):
            train_set.set_epoch(epoch)
        if sampler is not None:
            sampler.set_epoch(epoch)
        loss, seconds, seen = _train_epoch(model, train_loader, optimizer, device, cfg, epoch, last)
        if rank == 0:
            val = predict_batches(unwrap(model), val_loader, device, cfg, decode, model_cfg.input_size)
            pck = validation_pck(val, "val")
            if pck["pck_0.2"] > best:
                best, result.best_epoch = pck["pck_0.2"], epoch
                save_checkpoint(out_dir / CHECKPOINT_BEST, model, None, epoch, model_cfg, {"val_pck": pck})
            er = EpochResult(epoch, loss, float(val["loss"]), pck, lr, seconds, seen * world / seconds)
            result.epochs.append(er)
            # the history travels with the checkpoint: a resumed run still reports every epoch
            save_checkpoint(last, model, optimizer, epoch, model_cfg, {
                "best_pck": best, "val_pck": pck, "best_epoch": result.best_epoch, "fingerprint": fingerprint,
                "history": [asdict(e) for e in result.epochs]})
            if on_epoch:
                on_epoch(er)
        if world > 1:
            dist.barrier()
    result.checkpoint = out_dir / CHECKPOINT_BEST
    return result


def _train_epoch(model: nn.Module, loader: DataLoader, optimizer: torch.optim.Optimizer, device: torch.device,
                 cfg: TrainConfig, epoch: int, last: Path) -> tuple[float, float, int]:
    model.train()
    start = time.perf_counter()
    total, seen = 0.0, 0
    for step, batch in enumerate(loader):
        x = batch["image"].to(device, non_blocking=True)
        if cfg.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        with autocast(device, cfg.bf16):
            pred = model(x)
        loss = heatmap_loss(pred, batch["target"].to(device), batch["target_weight"].to(device),
                            cfg.foreground_weight)
        check_finite(loss, epoch, step, last)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip:
            nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        optimizer.step()
        total += float(loss.detach()) * x.shape[0]
        seen += x.shape[0]
    seconds = time.perf_counter() - start
    return total / max(seen, 1), seconds, seen
