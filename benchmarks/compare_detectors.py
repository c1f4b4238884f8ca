"""Which detector family trains best from scratch on this CPU: each candidate trains on the same
frames for the same wall-clock budget, then all are scored on the same validation frames, in one view (no
test-time views: they would cost each epoch's validation six passes and favour no family). Writes
reports/bench/detectors.md; not a test.

    python -m benchmarks.compare_detectors [--data data/composite] [--minutes 6] [--frames 1500]
        [--families fcos_resnet18 fcos_mobilenet_v3 fcos_resnet18_small]
"""

from __future__ import annotations

import argparse
import copy
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import torch

from benchmarks.machine import cpu_name
from benchmarks.rates import smaller_input
from benchmarks.report import publish
from pipeline.params import load_params
from ropose.dataset import open_split
from ropose.detect.config import DetectorConfig, DetectTrainConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.thresholds import evaluate_boxes
from ropose.detect.train import train_detector
from ropose.runtime import bf16_supported, resolve_device
from ropose.training import EpochResult

CANDIDATES: dict[str, Callable[[DetectorConfig], DetectorConfig]] = {
    "fcos_resnet18": lambda cfg: cfg.model_copy(update={"family": "fcos_resnet18"}),
    "fcos_mobilenet_v3": lambda cfg: cfg.model_copy(update={"family": "fcos_mobilenet_v3"}),
    # the default family at bench_paths' smaller input (0.75 of the sides: 224x288 for the default's 288x384)
    "fcos_resnet18_small": lambda cfg: cfg.model_copy(update={"family": "fcos_resnet18",
                                                              "input_size": smaller_input(cfg.input_size)}),
    "ssdlite_mobilenet_v3": lambda cfg: cfg.model_copy(update={"family": "ssdlite_mobilenet_v3"}),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/composite"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--minutes", type=float, default=6.0, help="training budget per candidate")
    ap.add_argument("--frames", type=int, default=1500, help="training frames (an epoch)")
    ap.add_argument("--families", nargs="+", choices=sorted(CANDIDATES), default=sorted(CANDIDATES))
    ap.add_argument("--out", type=Path, default=Path("reports/bench/detectors.md"))
    args = ap.parse_args()
    params = load_params(args.params)
    base_model, data_cfg, train_cfg = params.detector_configs()
    # lr0 exp(-k epoch) does not depend on the run's length, so the budget may end a run after any epoch
    train_cfg = train_cfg.model_copy(update={"lr_schedule": "exponential"})
    train = DetectionDataset([open_split(args.data / "train")], data_cfg, base_model.input_size, True, 0)
    val = DetectionDataset([open_split(args.data / "val")], data_cfg, base_model.input_size, False, 0)
    train.keys, train.targets, train.sizes = train.keys[: args.frames], train.targets[: args.frames], \
        train.sizes[: args.frames]
    train.preload(params.cache_bytes)
    val.preload(params.cache_bytes)
    models = {name: CANDIDATES[name](base_model).single_view() for name in args.families}
    curves = {name: _train_for(name, cfg, train_cfg, _at(train, cfg.input_size), _at(val, cfg.input_size),
                               args.minutes) for name, cfg in models.items()}
    lines = [f"# Detector candidates: {args.minutes:g} min of training each on {len(train)} frames of "
             f"{args.data}, scored on {len(val)} val frames in one view (`python -m benchmarks.compare_detectors`)\n",
             f"cpu: {cpu_name()}, {torch.get_num_threads()} torch threads, bf16 "
             f"{'on' if train_cfg.bf16 and bf16_supported(resolve_device(train_cfg.device)) else 'off'}; batch "
             f"{train_cfg.batch_size}, lr "
             f"{train_cfg.lr:g} exp(-{train_cfg.lr_decay:g} epoch) (the run's length does not change it).\n",
             "| candidate | input | epochs | train img/s | robot AP50 | robot F1@0.5 | robot mIoU | person AP50 | "
             "person F1@0.5 |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, curve in curves.items():
        e, v, (h, w) = curve[-1][1], curve[-1][1].val, models[name].input_size
        lines.append(f"| {name} | {h}x{w} | {e.epoch + 1} | {e.images_per_second:.1f} | {v['robot.ap_50']:.3f} | "
                     f"{v['robot.f1_0.5']:.3f} | {v['robot.miou']:.3f} | {v['person.ap_50']:.3f} | "
                     f"{v['person.f1_0.5']:.3f} |")
    longest = max(len(c) for c in curves.values())
    lines += ["", "Val robot AP50 after each epoch, and the minutes of training and validation to there:\n",
              "| candidate | " + " | ".join(f"epoch {i + 1}" for i in range(longest)) + " |",
              "|---|" + "---|" * longest]
    for name, curve in curves.items():
        lines.append(f"| {name} | " + " | ".join(f"{e.val['robot.ap_50']:.3f} ({m:.1f} min)" for m, e in curve) + " |")
    publish(args.out, lines)


def _at(data: DetectionDataset, size: tuple[int, int]) -> DetectionDataset:
    """``data`` at network input ``size`` (its frames are cached as read, and resized per item)."""
    if tuple(data.input_size) == tuple(size):
        return data
    other = copy.copy(data)
    other.input_size = size
    return other


def _train_for(name: str, cfg: DetectorConfig, train_cfg: DetectTrainConfig, train: DetectionDataset,
               val: DetectionDataset, minutes: float) -> list[tuple[float, EpochResult]]:
    """Epochs of one candidate until its budget is spent: (minutes to the end of each, its result)."""

    def validate(model, threshold=cfg.score_threshold):  # type: ignore[no-untyped-def]
        return evaluate_boxes(model, val, threshold, train_cfg.device, train_cfg.bf16, 8)

    curve: list[tuple[float, EpochResult]] = []
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        while not curve or time.perf_counter() - start < minutes * 60:
            tc = train_cfg.model_copy(update={"epochs": len(curve) + 1})
            e = train_detector(cfg, tc, train, Path(tmp), resume=True, fingerprint=name, validator=validate).epochs[-1]
            curve.append(((time.perf_counter() - start) / 60, e))
            print(f"{name} epoch {e.epoch + 1}: loss {e.train_loss:.3f} robot AP50 {e.val['robot.ap_50']:.3f} "
                  f"({e.images_per_second:.1f} img/s, {curve[-1][0]:.1f} min)", flush=True)
    return curve


if __name__ == "__main__":
    main()
