"""Training rates of the models alone on synthetic tensors, per arithmetic path: what bench_paths and
bench_sizes measure with."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import torch

from ropose.detect.config import DetectorConfig
from ropose.detect.model import build_detector
from ropose.pose.config import PoseModelConfig
from ropose.pose.model import build_pose_model
from ropose.runtime import autocast


def smaller_input(size: tuple[int, int], scale: float = 0.75) -> tuple[int, int]:
    """``size`` (height, width) times ``scale``, each side rounded to a multiple of 32 (the networks' stride)."""
    return round(size[0] * scale / 32) * 32, round(size[1] * scale / 32) * 32


def steps_per_second(step: Callable[[], None], steps: int) -> float:
    step()  # warm-up: oneDNN picks kernels on the first call
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return steps / (time.perf_counter() - start)


def best_of(rounds: int, measures: list[Callable[[], float]]) -> list[float]:
    """Each measure's best rate over interleaved rounds: a slow first round (allocator, caches) or a
    background burst then does not favour whichever variant ran at another moment."""
    best = [0.0] * len(measures)
    for _ in range(rounds):
        best = [max(b, m()) for b, m in zip(best, measures, strict=True)]
    return best


@dataclass(frozen=True)
class TrainPath:
    """How a training step runs: memory layout, bf16 autocast (where the CPU has it), torch.compile."""

    name: str
    channels_last: bool = False
    bf16: bool = False
    compile: bool = False


FP32, FP32_CL = TrainPath("fp32"), TrainPath("fp32, channels_last", channels_last=True)
COMPILED = TrainPath("fp32, torch.compile", compile=True)
BF16 = TrainPath("bf16 autocast, channels_last", channels_last=True, bf16=True)


def _prepare(model: torch.nn.Module, path: TrainPath) -> torch.nn.Module:
    model = model.to(memory_format=torch.channels_last) if path.channels_last else model
    return torch.compile(model) if path.compile else model  # type: ignore[return-value]


def pose_rate(cfg: PoseModelConfig, path: TrainPath, batch: int, steps: int, device: torch.device) -> float:
    torch.manual_seed(0)
    model = build_pose_model(cfg).to(device).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    net = _prepare(model, path)
    x = torch.randn(batch, 3, *cfg.input_size, device=device)
    x = x.contiguous(memory_format=torch.channels_last) if path.channels_last else x

    def step() -> None:
        with autocast(device, path.bf16):
            loss = net(x).float().square().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    if path.compile:
        step()  # compiling is the first call's cost, not the rate's
    return batch * steps_per_second(step, steps)


def detector_rate(cfg: DetectorConfig, path: TrainPath, batch: int, steps: int, device: torch.device) -> float:
    torch.manual_seed(0)
    model = _prepare(build_detector(cfg).to(device).train(), path)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    h, w = cfg.input_size
    images = [torch.rand(3, h, w, device=device) for _ in range(batch)]
    box = torch.tensor([[0.1 * w, 0.1 * h, 0.4 * w, 0.7 * h], [0.5 * w, 0.2 * h, 0.7 * w, 0.9 * h]], device=device)
    targets = [{"boxes": box, "labels": torch.tensor([1, 2], device=device)} for _ in range(batch)]

    def step() -> None:
        with autocast(device, path.bf16):
            loss = sum(v.float() for v in model(images, targets).values())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return batch * steps_per_second(step, steps)
