"""Pose training throughput: img/s with the real data loader against the model alone on synthetic
tensors of the same shape (goal: the loader costs <= 10 %), and fp32 against channels_last + bf16.
Prints ratios measured in this one run; not a test.

    python -m benchmarks.bench_train [--data data/composite/train] [--steps 40] [--params params.yaml]

Writes reports/bench/train.md.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from benchmarks.machine import describe
from pipeline.params import load_params
from ropose.dataset import open_split
from ropose.io import atomic_write_text
from ropose.pose.config import PoseTrainConfig as TrainConfig
from ropose.pose.data import PoseDataset
from ropose.pose.loss import heatmap_loss
from ropose.pose.model import build_pose_model
from ropose.runtime import autocast, bf16_supported, resolve_device
from ropose.skeleton import get_skeleton


def _step(model: torch.nn.Module, opt: torch.optim.Optimizer, batch: dict[str, torch.Tensor], cfg: TrainConfig,
          device: torch.device) -> None:
    x = batch["image"].to(device)
    if cfg.channels_last:
        x = x.contiguous(memory_format=torch.channels_last)
    with autocast(device, cfg.bf16):
        pred = model(x)
    loss = heatmap_loss(pred, batch["target"].to(device), batch["target_weight"].to(device))
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()


def images_per_second(cfg: TrainConfig, model_cfg, batches, steps: int, device: torch.device) -> float:  # type: ignore[no-untyped-def]
    torch.manual_seed(0)
    model = build_pose_model(model_cfg).to(device)
    if cfg.channels_last:
        model = model.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    it = iter(batches)
    _step(model, opt, next(it), cfg, device)  # warm-up (kernel selection, worker start)
    start, seen = time.perf_counter(), 0
    for _, batch in zip(range(steps), it, strict=False):
        _step(model, opt, batch, cfg, device)
        seen += batch["image"].shape[0]
    return seen / (time.perf_counter() - start)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", type=Path, default=Path("data/composite/train"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--steps", type=int, default=40)  # at 20, worker start-up still shows
    ap.add_argument("--out", type=Path, default=Path("reports/bench/train.md"))
    args = ap.parse_args()
    model_cfg, data_cfg, train_cfg = load_params(args.params).pose_configs()
    model_cfg = model_cfg.without_start_weights()  # speed needs no trained start
    device = resolve_device(train_cfg.device)
    reader = open_split(args.data)
    dataset = PoseDataset([reader], data_cfg, get_skeleton(reader.metadata.skeletons["robot"]), train=True, seed=0)
    decoding = PoseDataset([reader], data_cfg, get_skeleton(reader.metadata.skeletons["robot"]), train=True, seed=0)
    cached = dataset.preload(load_params(args.params).cache_bytes)  # what train_pose does
    sample = dataset[0]
    b = train_cfg.batch_size
    synthetic = {k: sample[k].unsqueeze(0).expand(b, *sample[k].shape).contiguous()
                 for k in ("image", "target", "target_weight")}

    def forever():  # type: ignore[no-untyped-def]
        while True:
            yield synthetic

    def loader(ds: PoseDataset):  # type: ignore[no-untyped-def]
        while True:
            yield from DataLoader(ds, batch_size=b, shuffle=True, num_workers=train_cfg.workers, drop_last=True)

    fast = train_cfg
    fp32 = train_cfg.model_copy(update={"bf16": False, "channels_last": False})
    model_only = images_per_second(fast, model_cfg, forever(), args.steps, device)
    with_loader = images_per_second(fast, model_cfg, loader(dataset), args.steps, device)
    decoding_loader = images_per_second(fast, model_cfg, loader(decoding), args.steps, device)
    plain = images_per_second(fp32, model_cfg, forever(), args.steps, device)
    h, w = model_cfg.input_size
    fast_name = "channels_last + bf16" if bf16_supported(device) else "channels_last (no bf16 here: fp32)"
    rows = [("model alone, fp32", f"{plain:.1f}"),
            (f"model alone, {fast_name}", f"{model_only:.1f}"),
            ("real loader, frames preloaded" + ("" if cached else " (did NOT fit)"), f"{with_loader:.1f}"),
            ("real loader, decoding every item", f"{decoding_loader:.1f}"),
            (f"speed-up {fast_name} vs fp32", f"{model_only / plain:.2f}x"),
            ("loader cost, preloaded (goal <= 0.10)", f"{1 - with_loader / model_only:.2f}"),
            ("loader cost, decoding every item", f"{1 - decoding_loader / model_only:.2f}")]
    text = (f"# Pose training throughput (`python -m benchmarks.bench_train`)\n\n{model_cfg.backbone} {h}x{w}, "
            f"{model_cfg.deconv_channels} deconvolution channels, batch {b}, {train_cfg.workers} loader workers, "
            f"bf16 supported: {bf16_supported(device)}, {describe(device)}, "
            f"{args.steps} steps per row\n\n| measure | img/s or ratio |\n|---|---|\n"
            + "".join(f"| {k} | {v} |\n" for k, v in rows))
    atomic_write_text(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
