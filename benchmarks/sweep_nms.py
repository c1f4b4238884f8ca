"""The detector's NMS IoU on val: per class AP50 and the best F1@0.5 (with its score cut) of
models/detector/model.pt at several NMS thresholds, to choose `detector.model.nms_iou`.
Measured in this one run; not a test. Writes reports/bench/nms.md.

    python -m benchmarks.sweep_nms [--model models/detector/model.pt] [--data data/composite/val]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.report import publish
from ropose.dataset import open_split
from ropose.detect.config import DetectDataConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.model import load_detector
from ropose.detect.predict import inference_views
from ropose.detect.thresholds import class_frames
from ropose.metrics.boxes import best_f1_threshold, pr_curve

NMS_IOUS = (0.6, 0.5, 0.4, 0.3, 0.2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=Path("models/detector/model.pt"))
    ap.add_argument("--data", type=Path, default=Path("data/composite/val"))
    ap.add_argument("--out", type=Path, default=Path("reports/bench/nms.md"))
    args = ap.parse_args()
    _, cfg = load_detector(args.model)
    dataset = DetectionDataset([open_split(args.data)], DetectDataConfig(), cfg.input_size, train=False, seed=0)
    dataset.preload(8 << 30)
    lines = [f"# Detector NMS IoU on {args.data} ({args.model}; `python -m benchmarks.sweep_nms`)\n",
             "| NMS IoU | class | AP50 | best F1@0.5 | at score |", "|---|---|---|---|---|"]
    for nms in NMS_IOUS:
        model, _ = load_detector(args.model, {"nms_iou": nms})
        for name, frames in class_frames(model, dataset, views=inference_views(cfg)).items():
            cut, f1 = best_f1_threshold(frames, 0.5)
            lines.append(f"| {nms} | {name} | {pr_curve(frames, 0.5)[3]:.3f} | {f1:.3f} | {cut:.3f} |")
    publish(args.out, lines)


if __name__ == "__main__":
    main()
