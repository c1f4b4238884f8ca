"""Where the detector's training step spends its time: torch.profiler on real training batches, by
phase (forward, backward, optimiser) and by kind of operator (convolution, BatchNorm, GroupNorm, ...),
and the training throughput at each ``--head-convs`` given. Measured in this one run; not a test.

    python -m benchmarks.profile_detector [--data data/composite/train] [--params params.yaml]
                                          [--steps 4] [--head-convs 2 4]

Writes reports/bench/detector_profile.md.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

from benchmarks.machine import describe
from benchmarks.report import publish
from pipeline.params import load_params
from ropose.dataset import open_split
from ropose.detect.config import DetectorConfig, DetectTrainConfig
from ropose.detect.data import DetectionDataset, collate
from ropose.detect.model import build_detector
from ropose.detect.train import DetectorTask
from ropose.runtime import resolve_device
from ropose.training import build_optimizer, train_step

PHASES = ("forward", "backward", "optimizer")
# operator name fragment -> the kind it is counted as (first match wins; the rest is "other")
KINDS = (("convolution_backward", "convolution, backward"), ("convolution", "convolution, forward"),
         ("batch_norm", "BatchNorm"), ("group_norm", "GroupNorm"), ("threshold_backward", "ReLU"),
         ("clamp_min", "ReLU"), ("relu", "ReLU"), ("max_pool", "max pool"), ("upsample", "FPN upsampling"))


def _kind(op: str) -> str:
    return next((kind for fragment, kind in KINDS if fragment in op), "other")


class Step:
    """One training step of a freshly built detector on fixed batches, as train_detector takes it."""

    def __init__(self, model_cfg: DetectorConfig, cfg: DetectTrainConfig, device: torch.device) -> None:
        torch.manual_seed(cfg.seed)
        self.model = build_detector(model_cfg).to(device)
        if cfg.channels_last:
            self.model = self.model.to(memory_format=torch.channels_last)
        self.model.train()
        self.params = list(self.model.parameters())
        self.optimizer = build_optimizer(self.params, cfg)
        self.cfg, self.device = cfg, device
        self.task = DetectorTask(model_cfg, cfg)

    def __call__(self, images: list[torch.Tensor], targets: list[dict[str, torch.Tensor]]) -> None:
        train_step(self.model, self.task, (images, targets), self.optimizer, self.params, self.device, self.cfg)


def _batches(data: Path, model_cfg: DetectorConfig, params_data, cfg: DetectTrainConfig, count: int  # type: ignore[no-untyped-def]
             ) -> list[tuple[list[torch.Tensor], list[dict[str, torch.Tensor]]]]:
    dataset = DetectionDataset([open_split(data)], params_data, model_cfg.input_size, train=True, seed=cfg.seed)
    n = cfg.batch_size
    return [collate([dataset[i] for i in range(b * n, (b + 1) * n)]) for b in range(count)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/composite/train"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--steps", type=int, default=4, help="timed steps per setting (after one warm-up)")
    ap.add_argument("--head-convs", type=int, nargs="+", default=[2, 4])
    ap.add_argument("--out", type=Path, default=Path("reports/bench/detector_profile.md"))
    args = ap.parse_args()
    model_cfg, data_cfg, cfg = load_params(args.params).detector_configs()
    device = resolve_device(cfg.device)
    batches = _batches(args.data, model_cfg, data_cfg, cfg, args.steps + 1)

    step = Step(model_cfg, cfg, device)
    step(*batches[0])  # warm-up: kernel selection
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        step(*batches[1])
    events = prof.key_averages()
    phases = {e.key: e.cpu_time_total for e in events if e.key in PHASES}
    kinds: dict[str, float] = defaultdict(float)
    for e in events:
        if e.key not in PHASES and not e.key.startswith(("Optimizer.", "ProfilerStep")):
            kinds[_kind(e.key)] += e.self_cpu_time_total
    total = sum(phases.values())
    self_total = sum(kinds.values())

    speeds: dict[int, float] = {}
    for head_convs in args.head_convs:
        timed = Step(model_cfg.model_copy(update={"head_convs": head_convs}), cfg, device)
        timed(*batches[0])
        start = time.perf_counter()
        for images, targets in batches[1:]:
            timed(images, targets)
        speeds[head_convs] = args.steps * cfg.batch_size / (time.perf_counter() - start)

    h, w = model_cfg.input_size
    lines = [f"# Detector training step, profiled (`python -m benchmarks.profile_detector`; {describe(device)})\n",
             f"{model_cfg.family} at {h}x{w}, batch {cfg.batch_size}, head_convs {model_cfg.head_convs}, "
             f"bf16 {cfg.bf16}, channels_last {cfg.channels_last}, {cfg.optimizer}; one step on real training "
             f"batches ({args.data}) after a warm-up.\n",
             "| phase | ms | share |", "|---|---|---|"]
    lines += [f"| {p} | {phases.get(p, 0.0) / 1e3:.1f} | {phases.get(p, 0.0) / max(total, 1e-9):.1%} |"
              for p in PHASES]
    lines += ["", "| operator kind (self time) | ms | share |", "|---|---|---|"]
    lines += [f"| {k} | {v / 1e3:.1f} | {v / max(self_total, 1e-9):.1%} |"
              for k, v in sorted(kinds.items(), key=lambda kv: -kv[1])]
    base = speeds.get(model_cfg.head_convs) or next(iter(speeds.values()))
    lines += ["", f"| head_convs | train img/s ({args.steps} steps) | time vs params' |", "|---|---|---|"]
    lines += [f"| {hc} | {s:.1f} | {base / s:.2f}x |" for hc, s in speeds.items()]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
