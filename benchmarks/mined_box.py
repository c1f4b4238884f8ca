"""How far a mined box (the found joints' box) must grow to match a label's box (the arm's visible pixels):
IoU of the joints' box grown by each factor x its diagonal per side against the ground-truth box, over the
robots (or people) of a split whose joints are all in the image. Writes reports/bench/mined_box.md (people:
mined_box_person.md); chooses `finetune.mining.box_enlarge` and `app.refit_enlarge` on a training-side split,
never on test.

    python -m benchmarks.mined_box [--split data/composite/val] [--frames 400] [--category person]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from benchmarks.report import publish
from ropose.dataset import open_split
from ropose.metrics.boxes import iou_matrix
from ropose.pose.crop import enlarge_box, keypoint_box
from ropose.structures import Category, Visibility

FACTORS = (0.0, 0.05, 0.075, 0.1, 0.15, 0.2, 0.25)


def ious(split: Path, frames: int, category: Category) -> dict[float, np.ndarray]:
    reader = open_split(split)
    out: dict[float, list[float]] = {f: [] for f in FACTORS}
    for k, frame in enumerate(reader):
        if k >= frames:
            break
        size = reader.metadata.cameras[frame.label.camera]
        for inst in frame.label.instances_of(category):
            if inst.box is None or (inst.visibility() == Visibility.OUTSIDE).any():
                continue
            joints = keypoint_box(inst, size.width, size.height)
            assert joints is not None
            gt = np.array([inst.box.as_xyxy()])
            for f in FACTORS:
                grown = np.array([enlarge_box(joints, f, size.width, size.height).as_xyxy()])
                out[f].append(float(iou_matrix(grown, gt)[0, 0]))
    return {f: np.array(v) for f, v in out.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", type=Path, default=Path("data/composite/val"))
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--category", type=Category, default=Category.ROBOT)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    found = ious(args.split, args.frames, args.category)
    n = len(next(iter(found.values())))
    out = args.out or Path("reports/bench/mined_box.md" if args.category == Category.ROBOT
                           else f"reports/bench/mined_box_{args.category.value}.md")
    lines = [f"# Mined box: the joints' box grown against the label's box ({args.split}, {n} {args.category.value}s)",
             "",
             "| grown by (x diagonal per side) | median IoU | IoU >= 0.5 | IoU >= 0.7 |", "|---|---|---|---|"]
    lines += [f"| {f} | {np.median(v):.3f} | {np.mean(v >= 0.5):.3f} | {np.mean(v >= 0.7):.3f} |"
              for f, v in found.items()]
    publish(out, lines)


if __name__ == "__main__":
    main()
