"""Which test-time views to fuse: per class, val F1@0.5 at the val-tuned cut (and AP50) of
models/detector/model.pt for several sets of views (the mirror, larger input sizes), each view run
once and the sets fused from them. Chooses `detector.model.flip_test` and `test_scales` on val; test
is never used. Measured in this one run; not a test. Writes reports/bench/views.md.

    python -m benchmarks.sweep_views [--model models/detector/model.pt] [--data data/composite/val]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from benchmarks.report import publish
from ropose.dataset import open_split
from ropose.detect.config import CLASSES, DetectDataConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.model import load_detector, score_threshold
from ropose.detect.predict import LOWEST_SCORE, View, as_detections, fuse_views, view_outputs
from ropose.detect.thresholds import tuned_thresholds
from ropose.metrics.boxes import FrameBoxes, pr_curve
from ropose.runtime import resolve_device

SCALES = (1.0, 1.1111, 1.2222)
SETS: dict[str, list[tuple[float, bool]]] = {  # (scale, mirrored)
    "one view": [(1.0, False)],
    "+ mirror": [(1.0, False), (1.0, True)],
    "x1.11 + mirror": [(1.1111, False), (1.1111, True)],
    "x1, x1.11": [(1.0, False), (1.1111, False)],
    "x1, x1.11 + mirrors": [(s, f) for s in (1.0, 1.1111) for f in (False, True)],
    "x1, x1.22 + mirrors": [(s, f) for s in (1.0, 1.2222) for f in (False, True)],
    "x1, x1.11, x1.22 + mirrors": [(s, f) for s in SCALES for f in (False, True)],
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=Path("models/detector/model.pt"))
    ap.add_argument("--data", type=Path, default=Path("data/composite/val"))
    ap.add_argument("--out", type=Path, default=Path("reports/bench/views.md"))
    args = ap.parse_args()
    model, cfg = load_detector(args.model)
    device = resolve_device("auto")
    model = model.to(device).eval()
    dataset = DetectionDataset([open_split(args.data)], DetectDataConfig(), cfg.input_size, train=False, seed=0)
    h, w = cfg.input_size
    views = {(s, f): View((round(h * s), round(w * s)), f) for s in SCALES for f in (False, True)}
    raw: dict[tuple[float, bool], list] = {k: [] for k in views}
    with score_threshold(model, LOWEST_SCORE):
        for start in range(0, len(dataset), 8):
            images = [dataset.image(i) for i in range(start, min(start + 8, len(dataset)))]
            for key, view in views.items():
                raw[key] += view_outputs(model, images, view, device, True)
    lines = [f"# Test-time views on {args.data} ({args.model}; `python -m benchmarks.sweep_views`)\n",
             "Val F1@0.5 at the cut tuned on val itself, and AP50; fused by `ropose.detect.predict.fuse_views`.\n",
             "| views | passes | robot F1@0.5 | robot AP50 | person F1@0.5 | person AP50 |",
             "|---|---|---|---|---|---|"]
    for name, keys in SETS.items():
        detections = [as_detections(fuse_views([raw[k][i] for k in keys], cfg.nms_iou, cfg.max_detections), None)
                      for i in range(len(dataset))]
        frames = {c.value: [FrameBoxes.of(boxes[labels == n], dets, c)
                            for (boxes, labels), dets in zip(dataset.targets, detections, strict=True)]
                  for n, c in enumerate(CLASSES, start=1)}
        tuned = tuned_thresholds(frames)
        cells = [f"{tuned[c][1]:.4f} | {pr_curve(frames[c], 0.5)[3]:.4f}" for c in ("robot", "person")]
        lines.append(f"| {name} | {len(keys)} | {' | '.join(cells)} |")
    publish(args.out, lines)


if __name__ == "__main__":
    main()
