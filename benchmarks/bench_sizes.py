"""Training speed of the model alone (synthetic tensors, channels_last + bf16 autocast) over head
widths and input sizes, for choosing the default profile's sizes on a CPU budget: pose network
(deconvolution channels x input) and detector (input size). Measured in this one run; not a test.
Writes reports/bench/sizes.md.

    python -m benchmarks.bench_sizes [--params params.yaml] [--steps 6] [--rounds 2]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import torch

from benchmarks.report import publish
from pipeline.params import load_params
from ropose.detect.model import build_detector
from ropose.pose.model import PoseModelConfig, build_pose_model
from ropose.runtime import autocast, resolve_device

POSE_VARIANTS = ((256, (256, 192)), (128, (256, 192)), (128, (224, 160)), (64, (224, 160)))
DETECTOR_SIZES = ((288, 384), (256, 352), (192, 256))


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


def pose_rate(cfg: PoseModelConfig, batch: int, steps: int, device: torch.device) -> float:
    torch.manual_seed(0)
    model = build_pose_model(cfg).to(device).to(memory_format=torch.channels_last).train()
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    x = torch.randn(batch, 3, *cfg.input_size, device=device).contiguous(memory_format=torch.channels_last)

    def step() -> None:
        with autocast(device, True):
            loss = model(x).float().square().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return batch * steps_per_second(step, steps)


def detector_rate(cfg, batch: int, steps: int, device: torch.device) -> float:  # type: ignore[no-untyped-def]
    torch.manual_seed(0)
    model = build_detector(cfg).to(device).to(memory_format=torch.channels_last).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    h, w = cfg.input_size
    images = [torch.rand(3, h, w, device=device) for _ in range(batch)]
    box = torch.tensor([[0.1 * w, 0.1 * h, 0.4 * w, 0.7 * h], [0.5 * w, 0.2 * h, 0.7 * w, 0.9 * h]], device=device)
    targets = [{"boxes": box, "labels": torch.tensor([1, 2], device=device)} for _ in range(batch)]

    def step() -> None:
        with autocast(device, True):
            loss = sum(v.float() for v in model(images, targets).values())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return batch * steps_per_second(step, steps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--steps", type=int, default=6)
    ap.add_argument("--rounds", type=int, default=2, help="interleaved repeats; the best rate counts")
    ap.add_argument("--out", type=Path, default=Path("reports/bench/sizes.md"))
    args = ap.parse_args()
    params = load_params(args.params)
    device = resolve_device(params.run.device)
    pose_cfg, _, pose_train = params.pose_configs()
    pose_cfg = pose_cfg.without_start_weights()  # speed needs no trained start
    det_cfg, _, det_train = params.detector_configs()
    lines = [f"# Training speed, model alone, {device.type}, channels_last + bf16 "
             "(`python -m benchmarks.bench_sizes`)\n",
             f"Pose network {pose_cfg.backbone}, skips {pose_cfg.skips}, batch {pose_train.batch_size}:\n",
             "| deconv channels | input (HxW) | img/s | vs first row |", "|---|---|---|---|"]
    rates = best_of(args.rounds, [lambda c=c, s=s: pose_rate(pose_cfg.model_copy(
        update={"deconv_channels": c, "input_size": s}), pose_train.batch_size, args.steps, device)
        for c, s in POSE_VARIANTS])
    lines += [f"| {c} | {s[0]}x{s[1]} | {r:.1f} | {r / rates[0]:.2f} |" for (c, s), r in zip(POSE_VARIANTS, rates,
                                                                                             strict=True)]
    lines += ["", f"Detector {det_cfg.family}, FPN {det_cfg.fpn_channels}, batch {det_train.batch_size}, "
              "two boxes per image:\n",
              "| input (HxW) | img/s | vs first row |", "|---|---|---|"]
    rates = best_of(args.rounds, [lambda s=s: detector_rate(det_cfg.model_copy(update={"input_size": s}),
                                                            det_train.batch_size, args.steps, device)
                                  for s in DETECTOR_SIZES])
    lines += [f"| {s[0]}x{s[1]} | {r:.1f} | {r / rates[0]:.2f} |" for s, r in zip(DETECTOR_SIZES, rates, strict=True)]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
