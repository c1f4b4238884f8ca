"""Learning-rate schedules shared by the pose and detector trainers: the factor of lr0 at an epoch.

Each entry says whether its lr at an epoch depends on the run's epoch count. Where it does not (the
exponential decay of eq. 3.14), a run extended by more epochs is the run trained from scratch with
that many, so a checkpoint may be continued under a larger count; where it does (cosine), it may not.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

LrSchedule = Literal["exponential", "cosine"]


@dataclass(frozen=True)
class Schedule:
    factor: Callable[[int, int, float], float]  # (epoch, epochs, decay k) -> factor of lr0
    uses_epoch_count: bool


SCHEDULES: dict[str, Schedule] = {
    "exponential": Schedule(lambda epoch, epochs, k: math.exp(-k * epoch), uses_epoch_count=False),
    "cosine": Schedule(lambda epoch, epochs, k: 0.5 * (1.0 + math.cos(math.pi * epoch / epochs)),
                       uses_epoch_count=True),
}


def lr_at(schedule: LrSchedule, lr0: float, epoch: int, epochs: int, decay: float) -> float:
    return lr0 * SCHEDULES[schedule].factor(epoch, epochs, decay)


def not_resumed_on(schedule: LrSchedule) -> set[str]:
    """Training settings a checkpoint need not share to be continued: the worker count and, where
    the schedule ignores it, the epoch count."""
    return {"workers"} if SCHEDULES[schedule].uses_epoch_count else {"workers", "epochs"}
