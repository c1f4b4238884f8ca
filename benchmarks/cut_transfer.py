"""Does the detector's val-tuned score cut transfer to test? Per class: F1@0.5 on test at the cut the
model runs at (tuned on val by train_detector) against the best cut test itself would choose, and
the val F1 at its own cut. The difference is what the threshold costs; the rest of the val/test gap
is the model. Measured in this one run; not a test (test is never used to choose anything).
Writes reports/bench/cut_transfer.md.

    python -m benchmarks.cut_transfer [--model models/detector/model.pt] [--data data/composite]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torch import nn

from benchmarks.report import publish
from ropose.dataset import open_split
from ropose.detect.config import DetectDataConfig, DetectorConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.model import load_detector
from ropose.detect.predict import inference_views
from ropose.detect.thresholds import class_frames, tuned_thresholds
from ropose.metrics.boxes import FrameBoxes, box_report


def split_frames(model: nn.Module, cfg: DetectorConfig, data: Path, split: str) -> dict[str, list[FrameBoxes]]:
    dataset = DetectionDataset([open_split(data / split)], DetectDataConfig(), cfg.input_size, train=False, seed=0)
    return class_frames(model, dataset, views=inference_views(cfg))  # at the views the cut was tuned for


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=Path("models/detector/model.pt"))
    ap.add_argument("--data", type=Path, default=Path("data/composite"))
    ap.add_argument("--out", type=Path, default=Path("reports/bench/cut_transfer.md"))
    args = ap.parse_args()
    model, cfg = load_detector(args.model)
    cuts = {c.value: t for c, t in cfg.min_scores().items()}
    val, test = (split_frames(model, cfg, args.data, s) for s in ("val", "test"))
    best_val, best_test = tuned_thresholds(val), tuned_thresholds(test)
    lines = [f"# Score cut: val-tuned against test-best ({args.model}; `python -m benchmarks.cut_transfer`)\n",
             "| class | model's cut | val F1@0.5 | test F1@0.5 at it | test-best cut | test F1@0.5 at that | cost |",
             "|---|---|---|---|---|---|---|"]
    for name in cuts:
        at_model = box_report(test[name], cuts[name])["f1_0.5"]
        cut, best = best_test[name]
        lines.append(f"| {name} | {cuts[name]:.4f} | {best_val[name][1]:.4f} | {at_model:.4f} | {cut:.4f} | "
                     f"{best:.4f} | {best - at_model:.4f} |")
    publish(args.out, lines)


if __name__ == "__main__":
    main()
