"""The one training loop every network uses (pose, detector, and the detector's finetune).

A model brings a `TrainingTask`: its loss on a batch, its validation metrics and the one of them that
ranks epochs. The loop owns the rest: seeding, the optimiser (a registry) and its trainable
parameters, per-step learning rates from the schedule registry with a linear warm-up, bf16 autocast
and channels_last (in the task's loss), the NaN guard, DDP under torchrun (rank 0 validates and
writes), a progress bar per epoch with a one-line summary, and atomic checkpoints every epoch: last.pt
(resumable, with the optimiser, the step and the whole history) and best.pt (the best epoch's weights).
last.pt is also written within an epoch every ``checkpoint_minutes``, with the batches the epoch has done.

A run resumes from last.pt only when the checkpoint's fingerprint (settings and data) is this run's, so
an interrupted run ends with the weights an uninterrupted one would have had, from the epoch's end or
from the batch it reached.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Protocol

import torch
import torch.distributed as dist
from pydantic import BaseModel
from torch import nn
from torch.profiler import record_function
from torch.utils.data import DataLoader, Dataset, DistributedSampler, RandomSampler, Sampler
from tqdm import tqdm

from ropose.errors import RoposeError
from ropose.fingerprint import combine
from ropose.lock import folder_lock
from ropose.runtime import (
    bf16_supported,
    check_config,
    check_finite,
    init_distributed,
    load_state,
    resolve_device,
    save_state,
    unwrap,
)
from ropose.schedules import lr_at, not_resumed_on
from ropose.training_config import TrainConfig

CHECKPOINT_LAST = "last.pt"
CHECKPOINT_BEST = "best.pt"
OPTIMIZERS: dict[str, Callable[[list[nn.Parameter], TrainConfig], torch.optim.Optimizer]] = {
    "sgd": lambda p, c: torch.optim.SGD(p, lr=c.lr, momentum=c.momentum, weight_decay=c.weight_decay),
    "adam": lambda p, c: torch.optim.Adam(p, lr=c.lr, weight_decay=c.weight_decay),
    "adamw": lambda p, c: torch.optim.AdamW(p, lr=c.lr, weight_decay=c.weight_decay),
}


def build_optimizer(params: list[nn.Parameter], cfg: TrainConfig) -> torch.optim.Optimizer:
    return OPTIMIZERS[cfg.optimizer](params, cfg)


def learning_rate(cfg: TrainConfig, epoch: int, step: int) -> float:
    """The epoch's scheduled lr, after a linear warm-up over the run's first ``warmup_steps`` steps."""
    lr = lr_at(cfg.lr_schedule, cfg.lr, epoch, cfg.epochs, cfg.lr_decay)
    if step < cfg.warmup_steps:
        lr *= 0.01 + 0.99 * step / cfg.warmup_steps
    return lr


RUN_ONLY = frozenset({"checkpoint_minutes"})  # how often the run saves, not what it computes


def resumable_settings(cfg: TrainConfig) -> str:
    """What a checkpoint must share with ``cfg`` to be continued: everything but the worker count, how often it
    is saved, what acts only after training and, where the schedule ignores it (the exponential one), the epoch
    count, so a run may be extended and still match the same run trained from scratch."""
    return cfg.model_dump_json(exclude=not_resumed_on(cfg.lr_schedule) | cfg.after_training | RUN_ONLY)


@dataclass(frozen=True)
class EpochResult:
    epoch: int
    train_loss: float
    losses: dict[str, float]  # the loss's parts, mean over the epoch's images (empty for a one-part loss)
    val: dict[str, float]  # the task's validation metrics
    lr: float  # at the epoch's last step
    seconds: float
    images_per_second: float


@dataclass
class TrainResult:
    epochs: list[EpochResult] = field(default_factory=list)
    best_epoch: int = -1
    checkpoint: Path | None = None


@dataclass
class EpochProgress:
    """How far an epoch has got: what a checkpoint within it keeps, and where its resumed run goes on."""

    epoch: int
    batches: int = 0
    images: int = 0
    seconds: float = 0.0
    sums: dict[str, float] = field(default_factory=dict)  # loss parts summed over the images so far


class TrainingTask(Protocol):
    """What a model brings to the loop: its loss, its validation and how to save its configuration."""

    kind: str  # "pose", "detector": written into checkpoints, checked when loading
    score_key: str  # the validation metric that ranks epochs, higher is better
    collate: Callable[[list[Any]], Any] | None  # the DataLoader's collate_fn (None: torch's default)

    def model_config(self) -> dict[str, Any]: ...

    def check_compatible(self, path: Path, state: dict[str, Any]) -> None: ...

    def loss(self, model: nn.Module, batch: Any, device: torch.device) -> tuple[torch.Tensor, dict[str, torch.Tensor],
                                                                              int]: ...

    def validate(self, model: nn.Module) -> dict[str, float]: ...

    def train_mode(self, model: nn.Module) -> None: ...


# --- checkpoints ----------------------------------------------------------------------------------
def save_checkpoint(path: Path, model: nn.Module, optimizer: torch.optim.Optimizer | None, epoch: int, kind: str,
                    model_config: dict[str, Any], extra: dict[str, Any] | None = None) -> None:
    """Atomic and byte-reproducible (`save_state`); one format for every network."""
    save_state(path, {"kind": kind, "model": unwrap(model).state_dict(), "epoch": epoch, "model_config": model_config,
                      "optimizer": optimizer.state_dict() if optimizer is not None else None, **(extra or {})})


LEGACY_CONFIG_KEYS = {"detector": "detector_config"}  # checkpoints written before the shared format


def check_architecture(path: Path, state: dict[str, Any], expected: BaseModel, keys: tuple[str, ...]) -> None:
    """Refuse a checkpoint whose model config differs from ``expected`` in ``keys`` (its architecture)."""
    check_config(path, type(expected).model_validate(state["model_config"]), expected, keys)


def load_checkpoint(path: Path, kind: str, expected: BaseModel | None = None, keys: tuple[str, ...] = ()
                    ) -> dict[str, Any]:
    """A checkpoint of ``kind`` loaded with weights_only=True; another kind's is refused by name, and so is
    one whose architecture (``keys`` of its model config) differs from ``expected``."""
    state = load_state(path, ("model",), kind)
    legacy = LEGACY_CONFIG_KEYS.get(kind)
    if "model_config" not in state and legacy in state:
        state["model_config"] = state.pop(legacy)
        state.setdefault("kind", kind)
    if "model_config" not in state:
        raise RoposeError(f"{path}: not a ropose {kind} checkpoint (needs model, model_config)")
    found = state.get("kind", kind)
    if found != kind:
        raise RoposeError(f"{path}: a {found} checkpoint, not a {kind} one")
    if expected is not None:
        check_architecture(path, state, expected, keys)
    return state


# --- the loop -------------------------------------------------------------------------------------
class SkipFirst(Sampler[int]):
    """``inner``'s order with its first ``skip`` indices left out, once: drawn all the same, so the random state
    moves as in an uninterrupted epoch, and a resumed epoch goes on from the batch its checkpoint reached."""

    def __init__(self, inner: Sampler[int]) -> None:
        self.inner, self.skip = inner, 0

    def __iter__(self) -> Iterator[int]:
        order, skip, self.skip = iter(self.inner), self.skip, 0
        for _ in range(skip):
            next(order, None)
        yield from order

    def __len__(self) -> int:
        return len(self.inner)  # type: ignore[arg-type]


def _loader(dataset: Dataset, cfg: TrainConfig, collate: Callable[[list[Any]], Any] | None,
            sampler: DistributedSampler | None, world: int) -> DataLoader:
    n = len(dataset)  # type: ignore[arg-type]
    generator = torch.Generator().manual_seed(cfg.seed)
    # the sampler DataLoader(shuffle=True) would make, on the same generator: the same order, now skippable
    order = SkipFirst(sampler if sampler is not None else RandomSampler(dataset, generator=generator))  # type: ignore[arg-type]
    # not persistent: each epoch's workers must see the dataset's new epoch (augmentation)
    return DataLoader(dataset, batch_size=cfg.batch_size, sampler=order, num_workers=cfg.workers,
                      collate_fn=collate, drop_last=n >= 2 * cfg.batch_size * world, generator=generator)


def replay_shuffles(loader: DataLoader, epochs: int) -> None:
    """Advance the loader's generator past ``epochs`` epochs as iterating them did (per epoch: the workers' base
    seed, then the sampler's permutations), so a resumed run shuffles its next epoch as an uninterrupted one."""
    for _ in range(epochs):
        torch.empty((), dtype=torch.int64).random_(generator=loader.generator)
        for _ in loader.sampler:  # type: ignore[attr-defined]
            pass


def train_step(model: nn.Module, task: TrainingTask, batch: Any, optimizer: torch.optim.Optimizer,
               params: list[nn.Parameter], device: torch.device, cfg: TrainConfig,
               check: Callable[[torch.Tensor], None] | None = None
               ) -> tuple[torch.Tensor, dict[str, torch.Tensor], int]:
    """One optimiser step: (total loss, its parts, images). ``check`` sees the loss before the backward
    pass (the NaN guard); the phases are named for torch.profiler."""
    with record_function("forward"):
        loss, parts, n = task.loss(model, batch, device)
    if check is not None:
        check(loss)
    with record_function("backward"):
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip:
            nn.utils.clip_grad_norm_(params, cfg.grad_clip)
    with record_function("optimizer"):
        optimizer.step()
    return loss, parts, n


def _progress(loader: DataLoader, images: int, desc: str, show: bool, done: int = 0) -> Iterator[Any]:
    """The loader's batches behind a bar of images/s and ETA (rank 0; a no-op when ``show`` is off); ``done``:
    the images a resumed epoch had already seen."""
    if not show:
        yield from loader
        return
    with tqdm(total=images, initial=done, desc=desc, unit="img", dynamic_ncols=True, mininterval=1.0,
              leave=False) as bar:
        for batch in loader:
            yield batch
            bar.update(_batch_images(batch))


def _batch_images(batch: Any) -> int:
    if isinstance(batch, dict):
        return len(next(iter(batch.values())))
    return len(batch[0]) if isinstance(batch, tuple | list) else len(batch)


def _resume(task: TrainingTask, last: Path, fingerprint: str, epochs: int, model: nn.Module,
            optimizer: torch.optim.Optimizer, result: TrainResult) -> tuple[EpochProgress, float, int]:
    """Continue last.pt when it is this run's (same fingerprint) and not past its ``epochs``: (where the next
    epoch starts, best score, step). Another run's checkpoint (other settings, maybe another architecture) is
    ignored: the fingerprint is compared before the architecture check, which would refuse it. So is a longer
    run's (the exponential schedule's fingerprint leaves the epoch count out): its best epoch may lie past this
    run's end."""
    state = load_checkpoint(last, task.kind)
    afresh = EpochProgress(0), -math.inf, 0
    partial = state.get("partial")  # written within an epoch: its weights are that far into the next one
    reached = int(partial["epoch"]) if partial else int(state.get("epoch", -1))
    if state.get("fingerprint") != fingerprint or reached >= epochs:
        return afresh
    best = last.with_name(CHECKPOINT_BEST)
    if best.is_file() and load_checkpoint(best, task.kind).get("fingerprint", fingerprint) != fingerprint:
        return afresh  # best.pt is another run's (one killed between its two writes): nothing to trust
    task.check_compatible(last, state)
    model.load_state_dict(state["model"])
    if state.get("optimizer"):
        optimizer.load_state_dict(state["optimizer"])
    result.best_epoch = int(state.get("best_epoch", -1))
    result.epochs = [EpochResult(**h) for h in state.get("history", [])]
    start = EpochProgress(**partial) if partial else EpochProgress(int(state["epoch"]) + 1)
    return start, float(state.get("best_score", -math.inf)), int(state.get("step", 0))


def fit(build: Callable[[], nn.Module], task: TrainingTask, cfg: TrainConfig, train_set: Dataset, out_dir: Path,
        resume: bool = False, fingerprint: str = "", on_epoch: Callable[[EpochResult], None] | None = None,
        progress: bool = True) -> TrainResult:
    """Train ``build()``'s model on ``train_set``, validating and checkpointing every epoch into ``out_dir``.

    Parameters that ``build`` leaves without ``requires_grad`` are frozen: no gradient, not in the optimiser.
    With ``resume``, training continues last.pt if it has this ``fingerprint``; otherwise it starts afresh.
    """
    device = resolve_device(cfg.device)
    rank, world = init_distributed(device)
    # rank 0 writes the checkpoints, so it alone holds the folder
    with folder_lock(out_dir, f"{task.kind} training") if rank == 0 else nullcontext():
        return _fit(build, task, cfg, train_set, out_dir, resume, fingerprint, on_epoch, progress, device, rank, world)


def runtime_fingerprint(fingerprint: str, cfg: TrainConfig, device: torch.device, world: int) -> str:
    """``fingerprint`` with what the run resolved rather than asked for: the device, bf16 where it is really on,
    the processes and the threads (each changes the numbers: a checkpoint of another is not continued)."""
    return combine(fingerprint, device.type, str(cfg.bf16 and bf16_supported(device)), str(world),
                   str(torch.get_num_threads()))


def _fit(build: Callable[[], nn.Module], task: TrainingTask, cfg: TrainConfig, train_set: Dataset, out_dir: Path,
         resume: bool, fingerprint: str, on_epoch: Callable[[EpochResult], None] | None, progress: bool,
         device: torch.device, rank: int, world: int) -> TrainResult:
    fingerprint = runtime_fingerprint(fingerprint, cfg, device, world)
    torch.manual_seed(cfg.seed)
    model = build().to(device)
    if cfg.channels_last:
        model = model.to(memory_format=torch.channels_last)
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = build_optimizer(params, cfg)
    result = TrainResult()
    last = out_dir / CHECKPOINT_LAST
    start, best, step = (_resume(task, last, fingerprint, cfg.epochs, model, optimizer, result)
                         if resume and last.is_file() else (EpochProgress(0), -math.inf, 0))
    if world > 1:
        ids = [torch.cuda.current_device()] if device.type == "cuda" else None  # init_distributed set it
        model = nn.parallel.DistributedDataParallel(model, device_ids=ids)
    sampler = DistributedSampler(train_set, num_replicas=world, rank=rank, seed=cfg.seed) if world > 1 else None
    loader = _loader(train_set, cfg, task.collate, sampler, world)
    replay_shuffles(loader, start.epoch)
    loader.sampler.skip = start.batches * cfg.batch_size  # type: ignore[attr-defined]
    images = len(loader) * cfg.batch_size if loader.drop_last else len(sampler or train_set)  # type: ignore[arg-type]

    def save_within(done: EpochProgress, step: int) -> None:
        save_checkpoint(last, model, optimizer, done.epoch - 1, task.kind, task.model_config(), {
            "best_score": best, "best_epoch": result.best_epoch, "step": step, "fingerprint": fingerprint,
            "history": [asdict(e) for e in result.epochs], "partial": asdict(done)})

    for epoch in range(start.epoch, cfg.epochs):
        if hasattr(train_set, "set_epoch"):
            train_set.set_epoch(epoch)
        if sampler is not None:
            sampler.set_epoch(epoch)
        done = start if epoch == start.epoch else EpochProgress(epoch)
        batches = _progress(loader, images, f"epoch {epoch + 1}/{cfg.epochs}", progress and rank == 0, done.images)
        done, step = _train_epoch(model, task, batches, optimizer, params, device, cfg, done, step, last,
                                  save_within if rank == 0 else None)
        losses, seconds, seen = {k: v / max(done.images, 1) for k, v in done.sums.items()}, done.seconds, done.images
        if rank == 0:
            model.eval()
            val = task.validate(unwrap(model))
            score = val.get(task.score_key, -math.inf)
            if cfg.keep == "last" or score > best or result.best_epoch < 0:
                best, result.best_epoch = score, epoch
                save_checkpoint(out_dir / CHECKPOINT_BEST, model, None, epoch, task.kind, task.model_config(),
                                {"val": val, "fingerprint": fingerprint})
            er = EpochResult(epoch, losses.pop("total"), losses, val, learning_rate(cfg, epoch, step), seconds,
                             seen * world / max(seconds, 1e-9))
            result.epochs.append(er)
            # the history travels with the checkpoint: a resumed run still reports every epoch
            save_checkpoint(last, model, optimizer, epoch, task.kind, task.model_config(), {
                "val": val, "best_score": best, "best_epoch": result.best_epoch, "step": step,
                "fingerprint": fingerprint, "history": [asdict(e) for e in result.epochs]})
            if progress:
                tqdm.write(summary_line(er, cfg.epochs, task.score_key, result.best_epoch == epoch))
            if on_epoch:
                on_epoch(er)
        if world > 1:
            dist.barrier()
    result.checkpoint = out_dir / CHECKPOINT_BEST
    return result


def summary_line(e: EpochResult, epochs: int, score_key: str, best: bool) -> str:
    score = e.val.get(score_key, float("nan"))
    return (f"epoch {e.epoch + 1}/{epochs}: loss {e.train_loss:.5g}, val {score_key} {score:.4f}"
            f"{' (best)' if best else ''}, lr {e.lr:.3g}, {e.images_per_second:.1f} img/s, {e.seconds:.0f} s")


def _train_epoch(model: nn.Module, task: TrainingTask, batches: Iterable[Any], optimizer: torch.optim.Optimizer,
                 params: list[nn.Parameter], device: torch.device, cfg: TrainConfig, done: EpochProgress, step: int,
                 last: Path, save: Callable[[EpochProgress, int], None] | None
                 ) -> tuple[EpochProgress, int]:
    """The rest of an epoch's batches after ``done``: (the epoch's progress at its end, the run's step after it).
    ``save`` sees the progress every ``cfg.checkpoint_minutes``."""
    task.train_mode(model)
    epoch, batch_step = done.epoch, done.batches
    start = saved = time.perf_counter()
    seconds_before, sums = done.seconds, dict(done.sums)
    for batch in batches:
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(cfg, epoch, step)

        def finite(loss: torch.Tensor, batch_step: int = batch_step) -> None:
            check_finite(loss, epoch, batch_step, last)

        loss, parts, n = train_step(model, task, batch, optimizer, params, device, cfg, finite)
        for k, v in {"total": loss, **parts}.items():
            sums[k] = sums.get(k, 0.0) + float(v.detach()) * n
        batch_step, step = batch_step + 1, step + 1
        done = EpochProgress(epoch, batch_step, done.images + n, seconds_before + time.perf_counter() - start, sums)
        if save is not None and cfg.checkpoint_minutes and time.perf_counter() - saved >= 60 * cfg.checkpoint_minutes:
            save(done, step)
            saved = time.perf_counter()
    return EpochProgress(epoch, batch_step, done.images, seconds_before + time.perf_counter() - start, sums), step
