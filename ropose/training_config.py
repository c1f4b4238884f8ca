"""Settings of torch jobs, validated without importing torch: what every training shares, and the CPU
thread count. params.yaml is checked by stages that never load torch (sim, composite), so these live apart
from the loop (ropose/training.py) and the runtime (ropose/runtime.py) that use them."""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import Field

from ropose.schedules import LrSchedule
from ropose.structures import Strict

ThreadCount = Annotated[int, Field(ge=1)] | Literal["auto"]  # `run.threads`
OptimizerName = Literal["sgd", "adam", "adamw"]


class TrainConfig(Strict):
    """Settings every training shares; a model's config adds its own fields (and may change defaults)."""

    # fields that only act after training: changing them does not make a finished run another one
    after_training: ClassVar[frozenset[str]] = frozenset()

    epochs: int = Field(default=10, ge=1)
    batch_size: int = Field(default=32, ge=1)
    optimizer: OptimizerName = "adam"
    lr: float = Field(default=1e-3, gt=0)
    lr_schedule: LrSchedule = Field(
        default="exponential", description="exponential: lr0 exp(-k epoch) (eq. 3.14); cosine: lr0 to ~0 at the end")
    lr_decay: float = Field(default=1e-3, ge=0, description="k of the exponential schedule")
    warmup_steps: int = Field(default=0, ge=0, description="linear warm-up from lr0 / 100 over the first steps")
    momentum: float = Field(default=0.9, ge=0)
    weight_decay: float = Field(default=0.0, ge=0)
    grad_clip: float | None = Field(default=None, gt=0)
    workers: int = Field(default=2, ge=0, description="DataLoader worker processes")
    checkpoint_minutes: float = Field(
        default=10.0, ge=0, description="also write last.pt within an epoch this often (0: at epoch ends only)")
    device: Literal["auto", "cpu", "cuda"] = "auto"
    bf16: bool = Field(default=True, description="bf16 autocast where the device supports it")
    channels_last: bool = True
    keep: Literal["best", "last"] = Field(
        default="best", description="the weights kept: the epoch best on val, or the last (a val too small to rank)")
    seed: int = 0
