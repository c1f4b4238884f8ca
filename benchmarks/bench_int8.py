"""The networks' inference in int8 against fp32 at the default profile's sizes, network alone: ms per image of
the pose network (a batch of crops) and of the detector's dense part (one frame), eager torch fp32 (channels_last,
as the application runs it), ONNX Runtime
and OpenVINO in fp32 and int8 (`ropose.quantize`; ropose runs int8 on ONNX Runtime only, the OpenVINO int8 row
says what that leaves), measured in this one run. The networks are untrained (the
speed is the architecture's; accuracy in int8 is what bench_app's rows measure on trained networks). Writes
reports/bench/int8.md (or --out); not a test.

    python -m benchmarks.bench_int8 [--params params.yaml] [--repeats 10] [--out F]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from benchmarks.machine import describe
from benchmarks.report import publish
from pipeline.params import load_params
from ropose.detect.model import build_detector
from ropose.exported import _Dense, export, session
from ropose.pose.model import build_pose_model
from ropose.quantize import quantize
from ropose.runtime import configure_threads


def best_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # the first run chooses kernels
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * min(times)


def rows(name: str, module: nn.Module, x: np.ndarray, calib: list[np.ndarray], folder: Path, repeats: int,
         outputs: list[str], any_size: bool) -> list[tuple[str, str, float]]:
    fp32 = folder / f"{name}.onnx"
    source = folder / f"{name}.pt"
    torch.save(module.state_dict(), source)  # export stamps the file it came from
    export(module, torch.from_numpy(x[:1]), fp32, source, outputs, any_size)
    int8 = quantize(fp32, calib)  # before the eager row: channels_last must not reach the export
    tensor = torch.from_numpy(x).contiguous(memory_format=torch.channels_last)  # as `Detector` runs it
    with torch.no_grad():
        out = [(name, "eager torch fp32", best_ms(lambda: module.to(memory_format=torch.channels_last)(tensor),
                                                  repeats))]
    for runtime, label in (("onnx", "ONNX Runtime"), ("openvino", "OpenVINO")):
        for path, precision in ((fp32, "fp32"), (int8, "int8")):
            s = session(path, runtime)
            unused = " (not used: see docs/app.md)" if (runtime, precision) == ("openvino", "int8") else ""
            out.append((name, f"{label} {precision}{unused}", best_ms(lambda s=s: s.run(None, {"x": x}), repeats)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--calibration", type=int, default=8, help="random inputs the int8 files calibrate on")
    ap.add_argument("--out", type=Path, default=Path("reports/bench/int8.md"))
    args = ap.parse_args()
    params = load_params(args.params)
    configure_threads(params.run.threads)
    pose_cfg = params.pose_configs()[0].without_start_weights()
    det_cfg = params.detector_configs()[0]
    rng = np.random.default_rng(0)
    crops, batch = pose_cfg.input_size, 8

    def inputs(n: int, shape: tuple[int, ...]) -> list[np.ndarray]:
        return [rng.normal(0, 1, shape).astype(np.float32) for _ in range(n)]

    torch.manual_seed(0)
    pose, detector = build_pose_model(pose_cfg).eval(), build_detector(det_cfg).eval()
    names = [f"level{i}" for i in range(len(detector.anchor_generator.sizes))]
    with tempfile.TemporaryDirectory() as tmp:
        found = rows("pose", pose, inputs(1, (batch, 3, *crops))[0], inputs(args.calibration, (batch, 3, *crops)),
                     Path(tmp), args.repeats, ["maps"], False)
        frame = (1, 3, *det_cfg.input_size)
        found += rows("detector", _Dense(detector).eval(), inputs(1, frame)[0], inputs(args.calibration, frame),
                      Path(tmp), args.repeats, ["cls_logits", "bbox_regression", "bbox_ctrness", *names], True)
    lines = [f"# Inference in int8 against fp32, network alone ({describe(torch.device('cpu'))})", "",
             f"Profile `{params.run.profile}`'s sizes, untrained networks: the pose network ({pose_cfg.backbone}, "
             f"{crops[0]}x{crops[1]}) on a batch of {batch} crops, per crop; the detector's backbone and head "
             f"({det_cfg.family}, {det_cfg.input_size[0]}x{det_cfg.input_size[1]}) on one frame. int8: ONNX "
             "Runtime's static QDQ quantisation, weights per channel, calibrated on random inputs (the speed does "
             f"not depend on them). Best of {args.repeats} runs each, in this one run.", "",
             "| network | path | ms per image | x eager fp32 |", "|---|---|---|---|"]
    base = {n: ms for n, p, ms in found if p == "eager torch fp32"}
    per = {"pose": batch, "detector": 1}
    lines += [f"| {n} | {p} | {ms / per[n]:.1f} | {base[n] / ms:.2f} |" for n, p, ms in found]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
