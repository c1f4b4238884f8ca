"""Calibration speed: calibrations per second over 50 frames of a static camera, the solve alone (selection,
EPnP + RANSAC, LM, with and without the bootstrap) and with the networks finding the keypoints first, measured
in this one run on a seq_* split. Writes reports/bench/calib.md; not a test.

    python -m benchmarks.bench_calib [--split data/composite/seq_0] [--frames 50] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from benchmarks.machine import describe
from benchmarks.report import publish
from pipeline.params import load_params
from pipeline.paths import DETECTOR_MODEL, MODEL_FILE, POSE_MODEL
from ropose.calib.camera import network_finder
from ropose.calib.evaluate import sequences
from ropose.calib.pnp import Calibration, Correspondences, base_translation_error, pose_errors, solve
from ropose.dataset import open_split
from ropose.detect.predict import Detector
from ropose.pose.predict import PoseEstimator


def timed(fn: Callable[[], Calibration], repeats: int) -> tuple[float, Calibration]:
    """The fastest of ``repeats`` runs (seconds) and its result."""
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    assert out is not None
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--split", type=Path, default=Path("data/composite/seq_0"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", type=Path, default=Path("reports/bench/calib.md"))
    args = ap.parse_args()
    params = load_params(args.params)
    pnp = params.calibrate.pnp
    reader = open_split(args.split)
    seq = sequences(reader, args.split.name)[0]
    n = min(args.frames, len(seq.points))
    rng = np.random.default_rng(0)
    pixels = [np.c_[p + rng.normal(0, 1.0, p.shape), np.where(i, 1.0, np.nan)]
              for p, i in zip(seq.pixels[:n], seq.in_image[:n], strict=True)]
    corr = Correspondences.of_frames(seq.points[:n], pixels)
    rows = []

    def row(name: str, seconds: float, cal: Calibration) -> str:
        mm, deg = pose_errors(cal.camera_from_base, seq.truth)
        base = base_translation_error(cal.camera_from_base, seq.truth)
        return f"| {name} | {seconds * 1000:.1f} | {1 / seconds:.2f} | {mm:.1f} | {base:.1f} | {deg:.3f} |"

    solves = (("bootstrap 50", pnp), ("no bootstrap", pnp.model_copy(update={"bootstrap": 0})))
    for name, cfg in solves:
        rows.append(row(f"solve, {name} (ground truth + 1 px)",
                        *timed(lambda cfg=cfg: solve(corr, seq.intrinsics, cfg), args.repeats)))
    det_file, pose_file = Path(DETECTOR_MODEL) / MODEL_FILE, Path(POSE_MODEL) / MODEL_FILE
    if det_file.is_file() and pose_file.is_file():
        est = PoseEstimator.load(pose_file, params.run.device)
        find = network_finder(Detector.load(det_file, params.run.device, single_view=True), est,
                              est.card.decode.threshold)
        camera = seq.name.split("/")[-1]
        images = [reader.frame(camera, f).rgb() for f in seq.frames[:n]]

        def whole() -> Calibration:
            found = [find(im) for im in images]
            kp = [k if k is not None else np.full((len(seq.points[0]), 3), np.nan) for k in found]
            return solve(Correspondences.of_frames(seq.points[:n], kp), seq.intrinsics, pnp)

        rows.append(row(f"the networks on {n} frames, then the solve (bootstrap 50)",
                        *timed(whole, max(1, args.repeats // 2))))
        found = [find(im) for im in images]
        net = Correspondences.of_frames(seq.points[:n], [k if k is not None else np.full((len(seq.points[0]), 3),
                                                                                        np.nan) for k in found])
        for name, cfg in (*solves, ("no bootstrap, unweighted", pnp.model_copy(update={"bootstrap": 0,
                                                                                       "confidence_bands": 1}))):
            rows.append(row(f"solve of the networks' keypoints, {name}",
                            *timed(lambda cfg=cfg: solve(net, seq.intrinsics, cfg), args.repeats)))
    lines = [f"# Calibration speed ({describe(torch.device('cpu'))}, profile {params.run.profile}, {args.split}, "
             f"{n} frames, best of {args.repeats})", "",
             "| what | ms per calibration | calibrations/s | camera centre error (mm) | base-in-camera error (mm) "
             "| rotation error (deg) |",
             "|---|---|---|---|---|---|", *rows]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
