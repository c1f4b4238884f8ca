"""Heatmap decoding on val: PCK of the trained pose network under decoding variants (upsampling,
sub-pixel refinement, DARK's smoothing, the test-time views: mirrored and turned by 180 degrees), to
choose `pose.decode` on val, never on test: the rule is the highest mean of PCK@0.2/0.5/0.8 (the table's
order, the first row the choice). One forward pass per view; measured in this one run; not a test. Writes
reports/bench/decode.md.

    python -m benchmarks.sweep_decode [--model models/pose_robot/model.pt] [--data data/composite/val]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.report import publish
from pipeline.params import load_params
from ropose.dataset import open_split
from ropose.evaluate.pose import evaluate_model
from ropose.metrics.keypoints import THRESHOLDS
from ropose.pose.config import DecodeConfig
from ropose.pose.data import PoseDataset
from ropose.pose.predict import PoseEstimator
from ropose.skeleton import get_skeleton

VARIANTS: dict[str, DecodeConfig] = {
    "argmax": DecodeConfig(upsample="none", refine="none"),
    "quarter": DecodeConfig(upsample="none", refine="quarter"),
    "dark_blur0": DecodeConfig(upsample="none", refine="dark", dark_blur_sigma=0.0),
    "dark_blur1": DecodeConfig(upsample="none", refine="dark", dark_blur_sigma=1.0),
    "dark_blur2": DecodeConfig(upsample="none", refine="dark", dark_blur_sigma=2.0),
    "bicubic_input": DecodeConfig(upsample="bicubic", refine="none"),
    "bicubic_input_quarter": DecodeConfig(upsample="bicubic", refine="quarter"),
    "bicubic_input_dark_blur1": DecodeConfig(upsample="bicubic", refine="dark", dark_blur_sigma=1.0),
    "bicubic_crop_quarter": DecodeConfig(upsample="bicubic", upsample_to="crop", refine="quarter"),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--model", type=Path, default=Path("models/pose_robot/model.pt"))
    ap.add_argument("--data", type=Path, default=Path("data/composite/val"))
    ap.add_argument("--out", type=Path, default=Path("reports/bench/decode.md"))
    args = ap.parse_args()
    params = load_params(args.params)
    model_cfg, data_cfg, train_cfg = params.pose_configs()
    estimator = PoseEstimator.load(args.model, train_cfg.device, train_cfg.bf16, train_cfg.batch_size)
    model_cfg = estimator.cfg
    data_cfg = data_cfg.model_copy(update={"input_size": model_cfg.input_size})
    reader = open_split(args.data)
    dataset = PoseDataset([reader], data_cfg, get_skeleton(reader.metadata.skeletons[data_cfg.category]),
                          train=False, seed=0)
    methods = {f"{name}{'_flip' if flip else ''}{'_rot' if rot else ''}":
               cfg.model_copy(update={"flip_test": flip, "rotate_test": rot})
               for flip in (False, True) for rot in (False, True) for name, cfg in VARIANTS.items()}
    errors = evaluate_model(estimator, dataset, methods).errors
    keys = [f"pck_{a}" for a in THRESHOLDS]
    means = {name: sum(e.pck(a)[1] for a in THRESHOLDS) / len(THRESHOLDS) for name, e in errors.items()}
    ranked = sorted(errors.items(), key=lambda kv: -means[kv[0]])
    lines = [f"# Heatmap decoding on {args.data} ({args.model}; `python -m benchmarks.sweep_decode`)\n",
             f"Chosen by the highest mean of {', '.join(keys)}: **{ranked[0][0]}**\n",
             "| decoding | " + " | ".join(keys) + " | mean | px median |", "|---|" + "---|" * (len(keys) + 2)]
    for name, e in ranked:
        lines.append(f"| {name} | " + " | ".join(f"{e.pck(a)[1]:.4f}" for a in THRESHOLDS)
                     + f" | {means[name]:.4f} | {float(e.pixel_stats()['all_median']):.3f} |")
    publish(args.out, lines)


if __name__ == "__main__":
    main()
