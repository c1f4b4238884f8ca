"""Tracker speed: updates per second (and the box prediction the application asks for each frame) with 1,
5 and 20 instances of a 7-joint chain moving through the image, greedy and Hungarian, measured in this
one run. Writes reports/bench/track.md; not a test.

    python -m benchmarks.bench_track [--frames 400] [--rounds 5]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.machine import describe
from benchmarks.report import publish
from ropose.instances import Instances
from ropose.track.config import Assignment, TrackerConfig
from ropose.track.tracker import Tracker

SIZE = (640, 480)


def bounce(start: np.ndarray, velocity: np.ndarray, frames: np.ndarray, lo: np.ndarray, hi: np.ndarray
           ) -> np.ndarray:
    """(F, n, 2) positions moving at ``velocity`` from ``start`` and reflected off [lo, hi] (a triangle wave)."""
    span = hi - lo
    u = np.mod(start - lo + velocity * frames[:, None, None], 2 * span)
    return lo + np.where(u <= span, u, 2 * span - u)


def scene(n: int, frames: int, seed: int = 0) -> list[Instances]:
    """n chains of random shapes drifting with their own velocities and bouncing off the image's borders, so
    every chain stays wholly in the image all along (some cross), all joints found."""
    rng = np.random.default_rng(seed)
    reach = 6 * 25.0 + 8  # the chain's links and the box margin: how far a joint may lie from its origin
    lo, hi = np.full(2, reach), np.array(SIZE, dtype=np.float64) - reach
    shapes, origins = rng.uniform(-np.pi, np.pi, (n, 6)), rng.uniform(lo, hi, (n, 2))
    velocity = rng.uniform(-3, 3, (n, 2))
    paths = bounce(origins, velocity, np.arange(frames, dtype=np.float64), lo, hi)
    out = []
    for f in range(frames):
        angles = shapes + 0.01 * f
        steps = 25.0 * np.stack([np.cos(angles), np.sin(angles)], axis=2)
        xy = np.concatenate([paths[f][:, None], paths[f][:, None] + np.cumsum(steps, axis=1)], axis=1)
        kp = np.concatenate([xy, np.ones((n, 7, 1))], axis=2)
        boxes = np.concatenate([xy.min(axis=1) - 8, xy.max(axis=1) + 8], axis=1)
        out.append(Instances(boxes, np.ones(n), np.array(["robot"] * n), kp))
    return out


def per_frame_ms(frames: list[Instances], assignment: Assignment) -> float:
    tracker = Tracker(TrackerConfig(assignment=assignment), {"robot": 7, "person": 15})
    for f, inst in enumerate(frames[:20]):  # warm-up
        tracker.update(f, inst, SIZE)
    tracker = Tracker(TrackerConfig(assignment=assignment), {"robot": 7, "person": 15})
    start = time.perf_counter()
    for f, inst in enumerate(frames):
        tracker.predict(f, SIZE)
        tracker.update(f, inst, SIZE)
    return 1000 * (time.perf_counter() - start) / len(frames)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--rounds", type=int, default=5, help="best of this many passes (a shared VM's noise)")
    ap.add_argument("--out", type=Path, default=Path("reports/bench/track.md"))
    args = ap.parse_args()
    lines = [f"# Tracker speed ({describe(torch.device('cpu'))})", "",
             f"Per frame: `Tracker.predict` (the boxes the application adds) and `Tracker.update`, {args.frames} "
             "frames of 640x480, 7-joint chains with every joint found, each wholly in the image all along (they "
             f"bounce off its borders), robots and people tracked (no people here); best of {args.rounds} passes.",
             "", "| instances | greedy ms/frame | greedy updates/s | Hungarian ms/frame | Hungarian updates/s |",
             "|---|---|---|---|---|"]
    for n in (1, 5, 20):
        frames = scene(n, args.frames)
        g, h = (min(per_frame_ms(frames, a) for _ in range(args.rounds))
                for a in (Assignment.GREEDY, Assignment.HUNGARIAN))
        lines.append(f"| {n} | {g:.3f} | {1000 / g:.0f} | {h:.3f} | {1000 / h:.0f} |")
    publish(args.out, lines)


if __name__ == "__main__":
    main()
