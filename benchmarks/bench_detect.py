"""Detector inference speed on CPU at the configured input size: frames/s in fp32 against
channels_last + bf16 autocast, and the whole `detect_images` path on 640x480 frames (resize, views,
fusion) with one view against the configured test-time views; measured in this one run (untrained
weights: the speed is the same). Writes reports/bench/detect.md; not a test.

    python -m benchmarks.bench_detect [--params params.yaml] [--batch 8] [--batches 6]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.machine import describe
from benchmarks.report import publish
from pipeline.params import load_params
from ropose.detect.model import build_detector
from ropose.detect.predict import View, detect_images, inference_views
from ropose.runtime import autocast, bf16_supported, resolve_device


def frames_per_second(model: torch.nn.Module, images: list[torch.Tensor], batch: int, batches: int, bf16: bool,
                      device: torch.device) -> float:
    with torch.no_grad():
        for _ in range(2):  # warm-up: oneDNN picks kernels on the first calls
            with autocast(device, bf16):
                model(images[:batch])
        best = float("inf")
        for _ in range(batches):
            start = time.perf_counter()
            with autocast(device, bf16):
                model(images[:batch])
            best = min(best, time.perf_counter() - start)
    return batch / best


def images_per_second(model: torch.nn.Module, frames: list[np.ndarray], size: tuple[int, int],
                      device: torch.device, views: list[View], batches: int) -> float:
    detect_images(model, frames, size, device, batch_size=len(frames), views=views)  # warm-up, the same shapes
    best = float("inf")
    for _ in range(batches):
        start = time.perf_counter()
        detect_images(model, frames, size, device, batch_size=len(frames), views=views)
        best = min(best, time.perf_counter() - start)
    return len(frames) / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--batches", type=int, default=6)
    ap.add_argument("--out", type=Path, default=Path("reports/bench/detect.md"))
    args = ap.parse_args()
    params = load_params(args.params)
    cfg = params.detector.model
    device = resolve_device(params.run.device)
    torch.manual_seed(0)
    h, w = cfg.input_size
    images = [torch.rand(3, h, w, device=device) for _ in range(args.batch)]
    rows = []
    for family in ("fcos_resnet18", "ssdlite_mobilenet_v3"):
        model = build_detector(cfg.model_copy(update={"family": family})).to(device).eval()
        fp32 = frames_per_second(model, images, args.batch, args.batches, False, device)
        fast = frames_per_second(model.to(memory_format=torch.channels_last), images, args.batch, args.batches,
                                 True, device)
        rows.append(f"| {family} | {h}x{w} | {fp32:.1f} | {fast:.1f} | {fast / fp32:.2f} |")
    views = inference_views(cfg)
    frames = [np.random.default_rng(i).integers(0, 255, (480, 640, 3), dtype=np.uint8) for i in range(args.batch)]
    model = build_detector(cfg).to(device).to(memory_format=torch.channels_last).eval()
    one, tta = (images_per_second(model, frames, cfg.input_size, device, v, args.batches) for v in (views[:1], views))
    rows_tta = [f"| {cfg.family} | one view ({h}x{w}) | 1 | {one:.1f} | 1.00 |",
                f"| {cfg.family} | test-time views (flip {cfg.flip_test}, scales {cfg.test_scales}) | {len(views)} | "
                f"{tta:.1f} | {one / tta:.2f} |"]
    lines = [f"# Detector inference, {describe(device)}, batch {args.batch}, best of {args.batches} "
             f"(bf16 {'supported' if bf16_supported(device) else 'NOT supported: autocast off'}; "
             "`python -m benchmarks.bench_detect`)\n",
             "| family | input (HxW) | fp32 frames/s | channels_last + bf16 frames/s | speed-up |",
             "|---|---|---|---|---|", *rows, "",
             "`detect_images` on 640x480 frames, channels_last + bf16 (what `Detector` runs):\n",
             "| family | views | passes | frames/s | slower by |", "|---|---|---|---|---|", *rows_tta]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
