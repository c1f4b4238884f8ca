"""What COCO keypoint AP (OKS) asks of the pixels: OKS AP of the true poses plus Gaussian noise of a known size,
on the people (or robots) of a split, scored as `evaluate` scores a network (the same truths, areas, sigmas and
pycocotools). It says which keypoint error a goal such as OKS AP >= 0.75 needs at this data's person sizes,
to compare with a network's measured error (reports/evaluate/person/metrics.json: px_median). Not a test.

    python -m benchmarks.oks_noise [--data DIR | --frames 240] [--category person] [--out F]

Without --data it renders --frames frames of params.yaml's sim settings (its test camera and people) into a
temporary folder: the green-screen frames' labels and masks (composite's clutter would hide a little more).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from benchmarks.report import publish
from pipeline.params import load_params
from ropose.dataset import open_split
from ropose.evaluate.pose import true_poses
from ropose.metrics.oks import PredictedPose, TruePose, oks_ap, sigmas_for
from ropose.sim.recorder import generate

NOISE_PX = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0)
MEDIAN_OF_RADIUS = float(np.sqrt(2 * np.log(2)))  # a 2D isotropic Gaussian's median distance, in sigmas


def noisy(truths: list[TruePose], sigma: float, rng: np.random.Generator) -> list[PredictedPose]:
    """One prediction per true pose: its joints moved by N(0, sigma^2) per axis, every score 1."""
    return [PredictedPose(t.image, t.uv + rng.normal(0.0, sigma, t.uv.shape), 1.0) for t in truths]


def render(params: Path, frames: int, out: Path) -> Path:
    cfg = load_params(params).sim_config()
    no_sequences = cfg.sequences.model_copy(update={"count": 0})
    cfg = cfg.model_copy(update={"splits": {"test": frames}, "sequences": no_sequences})
    generate(cfg, out)
    return out / "test"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=None, help="a split folder (default: render --frames)")
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--category", default="person")
    ap.add_argument("--min-visible", type=int, default=None, help="fewer joints in the image: ignored, as "
                    "evaluate ignores them (default: the category's pose.data.min_visible in --params)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("reports/bench/oks_noise.md"))
    args = ap.parse_args()
    if args.min_visible is None:
        args.min_visible = load_params(args.params).pose_params(args.category).data.min_visible
    with tempfile.TemporaryDirectory() as tmp:
        split = args.data or render(args.params, args.frames, Path(tmp))
        reader = open_split(split)
        truths = [p for f in true_poses([reader], args.category, args.min_visible).values() for p in f.poses.values()]
        counted = [t for t in truths if not t.ignore]
        skeleton = reader.metadata.skeletons[args.category]
        sigmas = sigmas_for(skeleton, counted[0].uv.shape[0])
        scale = np.sqrt([t.area for t in counted])
        rng = np.random.default_rng(args.seed)
        # poses only for the counted instances, as `evaluate` with true boxes crops them (its pose set skips the
        # rest); a pose on an ignored instance with 0-1 joints in the image would not match it and count as false
        rows = [(s, oks_ap(truths, noisy(counted, s, rng), sigmas)) for s in NOISE_PX]
        source = split if args.data else f"{args.frames} frames rendered with {args.params}'s sim settings"
        size = reader.metadata.cameras[reader.cameras[0]]
    lines = [f"# OKS AP of true {args.category} poses plus Gaussian noise (`python -m benchmarks.oks_noise`)", "",
             f"Data: {source} ({size.width}x{size.height}); {len(counted)} {args.category} instances counted, "
             f"{len(truths) - len(counted)} ignored (fewer than {args.min_visible} joints in the image). Scale (the "
             f"square root of the visible mask's area, COCO's): median {np.median(scale):.1f} px, q10 "
             f"{np.percentile(scale, 10):.1f}, q90 {np.percentile(scale, 90):.1f}. Sigmas: `ropose.metrics.oks` "
             f"({skeleton}). Each joint moved by N(0, s^2) per axis; its median distance from the truth is "
             f"{MEDIAN_OF_RADIUS:.3f} s.", "",
             "| noise s (px per axis) | median joint error (px) | OKS AP | AP50 | AP75 |", "|---|---|---|---|---|"]
    lines += [f"| {s:g} | {MEDIAN_OF_RADIUS * s:.2f} | {r['AP']:.3f} | {r['AP50']:.3f} | {r['AP75']:.3f} |"
              for s, r in rows]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
