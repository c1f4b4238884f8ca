"""Training img/s per arithmetic path on this CPU, model alone (synthetic tensors, the default profile's
sizes and batches): fp32 in NCHW and channels_last, torch.compile (inductor's CPU backend), bf16 where the CPU
has it, and the lighter variants (the pose network at a smaller input; the detector on MobileNetV3, as FCOS and
as SSDlite, and at a smaller input).
For choosing the path per CPU class (bf16 / AVX-512 without bf16 / AVX2); run it under
`ONEDNN_MAX_CPU_ISA=AVX2 ATEN_CPU_CAPABILITY=avx2` to stand in for an AVX2-only CPU. Measured in this one run;
not a test. Writes reports/bench/paths.md (or --out).

    python -m benchmarks.bench_paths [--params params.yaml] [--steps 5] [--rounds 2] [--out F]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from benchmarks.machine import cpu_name
from benchmarks.rates import BF16, COMPILED, FP32, FP32_CL, TrainPath, best_of, detector_rate, pose_rate, smaller_input
from benchmarks.report import publish
from pipeline.params import load_params
from ropose.detect.config import DetectorConfig
from ropose.pose.config import PoseModelConfig
from ropose.runtime import bf16_supported, resolve_device

LIGHTER_DETECTORS = ("fcos_mobilenet_v3", "ssdlite_mobilenet_v3")


def _one(spec: dict[str, Any]) -> float:
    """One row's rate, in this process: ``spec`` from `_spec`."""
    device = resolve_device(spec["device"])
    path = TrainPath(**spec["path"])
    if spec["kind"] == "pose":
        return pose_rate(PoseModelConfig.model_validate(spec["cfg"]), path, spec["batch"], spec["steps"], device)
    return detector_rate(DetectorConfig.model_validate(spec["cfg"]), path, spec["batch"], spec["steps"], device)


def _spec(kind: str, cfg: PoseModelConfig | DetectorConfig, path: TrainPath, batch: int, steps: int,
          device: str) -> dict[str, Any]:
    return {"kind": kind, "cfg": cfg.model_dump(mode="json"), "path": asdict(path), "batch": batch, "steps": steps,
            "device": device}


def _measure(spec: dict[str, Any]) -> float:
    """A fresh process per row: rows do not share caches, and a crash (inductor's CPU backend has aborted
    with a double free on an AVX-512 CPU after other rows ran) costs its row only (reported as 0)."""
    out = subprocess.run([sys.executable, "-m", "benchmarks.bench_paths", "--one", json.dumps(spec)],
                         capture_output=True, text=True, env=os.environ.copy())
    lines = out.stdout.strip().splitlines()
    rate = float(lines[-1]) if out.returncode == 0 and lines else 0.0
    print(f"  {spec['kind']} {spec['path']['name']}: {rate:.1f} img/s" + ("" if rate else f" (failed: exit "
          f"{out.returncode}, {out.stderr.strip().splitlines()[-1:]})"), flush=True)
    return rate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=2, help="interleaved repeats; the best rate counts")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=Path("reports/bench/paths.md"))
    args = ap.parse_args()
    if args.one:
        print(_one(json.loads(args.one)))
        return
    params = load_params(args.params)
    device = resolve_device(params.run.device)
    pose_cfg, _, pose_train = params.pose_configs()
    pose_cfg = pose_cfg.without_start_weights()
    det_cfg, _, det_train = params.detector_configs()
    paths = [FP32, FP32_CL, COMPILED] + ([BF16] if bf16_supported(device) else [])
    h, w = pose_cfg.input_size
    small = pose_cfg.model_copy(update={"input_size": smaller_input(pose_cfg.input_size)})
    pose_rows = [(f"{p.name}, {h}x{w}", pose_cfg, p) for p in paths]
    pose_rows += [(f"{FP32_CL.name}, {small.input_size[0]}x{small.input_size[1]} (lighter)", small, FP32_CL)]
    det_rows = [(f"{det_cfg.family}, {p.name}", det_cfg, p) for p in paths if not p.compile]
    for family in LIGHTER_DETECTORS:
        lite = det_cfg.model_copy(update={"family": family})
        det_rows += [(f"{family}, {p.name} (lighter)", lite, p) for p in (FP32, FP32_CL)]
    det_small = det_cfg.model_copy(update={"input_size": smaller_input(det_cfg.input_size)})
    det_rows += [(f"{det_cfg.family}, {FP32_CL.name}, {det_small.input_size[0]}x{det_small.input_size[1]} (lighter)",
                  det_small, FP32_CL)]
    dev = params.run.device
    pose = best_of(args.rounds, [lambda c=c, p=p: _measure(_spec("pose", c, p, pose_train.batch_size, args.steps,
                                                                 dev)) for _, c, p in pose_rows])
    det = best_of(args.rounds, [lambda c=c, p=p: _measure(_spec("detector", c, p, det_train.batch_size, args.steps,
                                                                dev)) for _, c, p in det_rows])
    isa = os.environ.get("ONEDNN_MAX_CPU_ISA", "all")
    lines = ["# Training img/s per path, model alone (`python -m benchmarks.bench_paths`)\n",
             f"cpu: {cpu_name()}, {torch.get_num_threads()} torch threads, oneDNN ISA cap {isa}, ATen capability "
             f"{torch.backends.cpu.get_cpu_capability()}, bf16 {'native' if bf16_supported(device) else 'not used'}; "
             f"best of {args.rounds} rounds of {args.steps} steps, each in a fresh process (0: it failed).\n",
             f"Pose network {pose_cfg.backbone}, {pose_cfg.deconv_channels} deconvolution channels, batch "
             f"{pose_train.batch_size}:\n", "| path | img/s | vs fp32 |", "|---|---|---|"]
    lines += [f"| {n} | {r:.1f} | {r / pose[0]:.2f} |" for (n, _, _), r in zip(pose_rows, pose, strict=True)]
    lines += ["", f"Detector at {det_cfg.input_size[0]}x{det_cfg.input_size[1]}, batch {det_train.batch_size}, two "
              "boxes per image:\n", "| path | img/s | vs fp32 |", "|---|---|---|"]
    lines += [f"| {n} | {r:.1f} | {r / det[0]:.2f} |" for (n, _, _), r in zip(det_rows, det, strict=True)]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
