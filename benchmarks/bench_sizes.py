"""Training speed of the model alone (synthetic tensors, channels_last + bf16 autocast) over head
widths and input sizes, for choosing the default profile's sizes on a CPU budget: pose network
(deconvolution channels x input) and detector (input size). Measured in this one run; not a test.
Writes reports/bench/sizes.md.

    python -m benchmarks.bench_sizes [--params params.yaml] [--steps 6] [--rounds 2]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.rates import BF16, best_of, detector_rate, pose_rate
from benchmarks.report import publish
from pipeline.params import load_params
from ropose.runtime import resolve_device

POSE_VARIANTS = ((256, (256, 192)), (128, (256, 192)), (128, (224, 160)), (64, (224, 160)))
DETECTOR_SIZES = ((288, 384), (256, 352), (192, 256))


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
        update={"deconv_channels": c, "input_size": s}), BF16, pose_train.batch_size, args.steps, device)
        for c, s in POSE_VARIANTS])
    lines += [f"| {c} | {s[0]}x{s[1]} | {r:.1f} | {r / rates[0]:.2f} |" for (c, s), r in zip(POSE_VARIANTS, rates,
                                                                                             strict=True)]
    lines += ["", f"Detector {det_cfg.family}, FPN {det_cfg.fpn_channels}, batch {det_train.batch_size}, "
              "two boxes per image:\n",
              "| input (HxW) | img/s | vs first row |", "|---|---|---|"]
    rates = best_of(args.rounds, [lambda s=s: detector_rate(det_cfg.model_copy(update={"input_size": s}), BF16,
                                                            det_train.batch_size, args.steps, device)
                                  for s in DETECTOR_SIZES])
    lines += [f"| {s[0]}x{s[1]} | {r:.1f} | {r / rates[0]:.2f} |" for s, r in zip(DETECTOR_SIZES, rates, strict=True)]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
