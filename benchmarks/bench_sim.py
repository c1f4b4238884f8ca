"""Simulator throughput: frames/s with 1 and 2 render workers, and what a frame costs beyond the
bare pybullet render call. Prints ratios measured in this one run; not a test.

    python -m benchmarks.bench_sim [--frames 200] [--repeat 3] [--params params.yaml]
                                   [--renderer auto|egl|tiny] [--out F]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from pipeline.params import load_params
from ropose.io import atomic_write_text
from ropose.sim.config import SimConfig
from ropose.sim.planning import plan_random_split
from ropose.sim.recorder import generate
from ropose.sim.scene import Scene


def bare_render_seconds(config: SimConfig, frames: int) -> tuple[float, str]:
    """Mean seconds of Scene.render alone (state set beforehand, nothing written)."""
    scene = Scene(config)
    plans = plan_random_split(scene, "bench", frames)
    total = 0.0
    for plan in plans:
        scene.set_robot(plan.joints)  # type: ignore[arg-type]
        scene.set_humans(list(plan.humans))
        for pose in plan.cameras:
            start = time.perf_counter()
            scene.render(pose, config.intrinsics)
            total += time.perf_counter() - start
    renderer = scene.renderer
    scene.close()
    return total / (frames * config.cameras_per_scene), renderer


def generate_seconds(config: SimConfig, frames: int, workers: int) -> float:
    """Wall seconds of a whole generate() call: planning, rendering, labels, PNG and JSON writes."""
    cfg = config.model_copy(update={"workers": workers, "splits": {"bench": frames},
                                    "sequences": config.sequences.model_copy(update={"count": 0})})
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        generate(cfg, Path(tmp))
        return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs per measure")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--renderer", choices=["auto", "egl", "tiny"], default=None)
    ap.add_argument("--out", type=Path, default=None, help="also write the table as Markdown here")
    args = ap.parse_args()
    config = load_params(args.params).sim_config()
    if args.renderer:
        config = config.model_copy(update={"renderer": args.renderer})
    k = config.intrinsics
    # best of --repeat runs each: the least disturbed by whatever else the machine is doing
    render_s, renderer = min(bare_render_seconds(config, args.frames) for _ in range(args.repeat))
    config = config.model_copy(update={"renderer": renderer})
    one = min(generate_seconds(config, args.frames, 1) for _ in range(args.repeat))
    two = min(generate_seconds(config, args.frames, 2) for _ in range(args.repeat))
    per_frame = one / args.frames
    rows = [
        ("bare render call (ms/frame)", f"{1000 * render_s:.1f}"),
        ("1 worker: total (ms/frame)", f"{1000 * per_frame:.1f}"),
        ("1 worker: frames/s", f"{args.frames / one:.2f}"),
        ("2 workers: frames/s", f"{args.frames / two:.2f}"),
        ("speed-up 2 vs 1 workers (goal >= 1.7)", f"{one / two:.2f}"),
        ("total / render, 1 worker (goal <= 1.3)", f"{per_frame / render_s:.2f}"),
    ]
    title = (f"sim benchmark: {args.frames} frames (best of {args.repeat}), {k.width}x{k.height}, renderer {renderer}, "
             f"humans {config.humans.count[0]}-{config.humans.count[1]}, {os.cpu_count()} CPUs")
    print(title)
    for name, value in rows:
        print(f"{name:<40}{value:>12}")
    if args.out:
        table = "\n".join([f"{title}\n", "| measure | value |", "|---|---|", *(f"| {n} | {v} |" for n, v in rows)])
        atomic_write_text(args.out, f"<!-- written by `python -m benchmarks.bench_sim --out {args.out}` -->\n{table}\n")

if __name__ == "__main__":
    main()
