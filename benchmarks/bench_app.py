"""The streaming application's speed, path by path, measured in this one run on the same frames and models:
eager fp32 against bf16 + channels_last, ONNX Runtime and OpenVINO (fp32, bf16, and int8 calibrated on frames
of another split), each one-view path again pipelined (the detector on the next frame while this one is posed
and tracked, two workers of half the threads); on the fastest sequential one-view path tracking-first against
detect-every-frame (again with the other setting of `app.refit_enlarge`: a pose found in a tracker box keeps
that box, or takes the box of its joints); with the per-stage breakdown and, where the frames have labels, the
robots' and people's found fraction and PCK of what each path wrote (scored from its records, as `ropose run`'s
output is). Writes reports/bench/app.md.

    python -m benchmarks.bench_app [--source data/composite/seq_0] [--frames 60] [--size 640x480]
        [--calibrate-on data/composite/val] [--calibration-frames 40] [--passes 3]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import torch

from benchmarks.machine import describe
from benchmarks.report import publish
from pipeline.params import load_params
from pipeline.paths import DETECTOR_MODEL, MODEL_FILE, PERSON_MODEL, POSE_MODEL
from ropose.app.config import AppConfig, Runtime, Views
from ropose.app.outputs import frame_record
from ropose.app.source import SourceFrame, open_source
from ropose.app.stream import STAGES, Models, StreamApp
from ropose.dataset import open_split
from ropose.evaluate.run_records import score_records
from ropose.runtime import bf16_supported, configure_threads
from ropose.structures import Category

REFIT_ENLARGE = 0.075  # the joints' box growth that best matches the labels' (reports/bench/mined_box*.md)


@dataclass(frozen=True)
class RunPath:
    name: str
    cfg: AppConfig


def paths(base: AppConfig) -> list[RunPath]:
    single = base.model_copy(update={"detector_views": Views.SINGLE, "pose_views": Views.SINGLE, "tracking": True,
                                     "tracking_first": False})
    out = [RunPath("eager fp32, test-time views", base.model_copy(update={
               "detector_views": Views.CARD, "pose_views": Views.CARD, "bf16": False, "runtime": Runtime.TORCH,
               "tracking": True, "tracking_first": False})),
           RunPath("eager fp32", single.model_copy(update={"bf16": False, "runtime": Runtime.TORCH}))]
    if bf16_supported(torch.device("cpu")):
        out.append(RunPath("bf16 + channels_last", single.model_copy(update={"bf16": True, "runtime": Runtime.TORCH})))
    out.append(RunPath("ONNX Runtime fp32", single.model_copy(update={"bf16": False, "runtime": Runtime.ONNX})))
    out.append(RunPath("OpenVINO fp32", single.model_copy(update={"bf16": False, "runtime": Runtime.OPENVINO})))
    if bf16_supported(torch.device("cpu")):
        out.append(RunPath("OpenVINO bf16", single.model_copy(update={"bf16": True, "runtime": Runtime.OPENVINO})))
    out.append(RunPath("ONNX Runtime int8", single.model_copy(update={"runtime": Runtime.ONNX, "int8": True})))
    # each one-view path again with the detector a frame ahead (`app.pipeline`)
    return out + [RunPath(f"{p.name}, pipelined", p.cfg.model_copy(update={"pipeline": True})) for p in out[1:]]


def load_frames(source: str, count: int, size: tuple[int, int] | None) -> list[SourceFrame]:
    frames = []
    for f in open_source(source):
        if f.image is None:
            continue
        image = f.image if size is None else cv2.resize(f.image, size, interpolation=cv2.INTER_LINEAR)
        frames.append(SourceFrame(f.index, f.name, image, f.stream, f.timestamp, None, f.label))
        if len(frames) == count:
            break
    return frames


def measure(models: Models, cfg: AppConfig, params_track, frames: list[SourceFrame],  # type: ignore[no-untyped-def]
            calibration: list[SourceFrame], passes: int) -> tuple[float, dict, list]:
    if cfg.int8:  # quantised on other frames than those timed and scored, as a stream's first frames would
        app = StreamApp(models, cfg, params_track)
        for f in calibration:
            app.process(f)
        if app.calibrating:
            raise SystemExit(f"int8: {len(calibration)} calibration frames left {len(app.calibrating)} networks "
                             f"without {cfg.calibration_frames} inputs")
    app = StreamApp(models, cfg, params_track)
    for f in frames[:3]:  # warm-up: kernels chosen, ONNX sessions' first runs
        app.process(f)
    best: tuple[float, dict, list] | None = None
    for _ in range(passes):  # the best pass: the VM's noise only ever slows a pass down
        app = StreamApp(models, cfg, params_track)
        stages = dict.fromkeys(STAGES, 0.0)
        records = []
        start = time.perf_counter()
        for i, f in enumerate(frames):
            r = app.process(f, frames[i + 1] if i + 1 < len(frames) else None)  # the next: a pipeline runs ahead
            for k, v in r.seconds.items():
                stages[k] += v
            records.append(frame_record(r))
        fps = len(frames) / (time.perf_counter() - start)
        app.close()
        if best is None or fps > best[0]:
            best = fps, {k: 1000 * v / len(frames) for k, v in stages.items()} | {
                "detector runs": app.counts["detector_runs"]}, records
    assert best is not None
    return best


def rescaled(record: dict, sx: float, sy: float) -> dict:  # type: ignore[type-arg]
    """A record of a scaled frame in the original frame's pixels (so the labels score it)."""
    items = []
    for item in record["instances"]:
        box = [item["box"][0] * sx, item["box"][1] * sy, item["box"][2] * sx, item["box"][3] * sy]
        kp = [[x * sx, y * sy, c] for x, y, c in item.get("keypoints", [])]
        items.append({**item, "box": box, **({"keypoints": kp} if "keypoints" in item else {})})
    return {**record, "instances": items}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--source", default="data/composite/seq_0")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--passes", type=int, default=3, help="timed passes per path; the fastest is reported")
    ap.add_argument("--size", default="640x480", help="WxH the frames are scaled to (none: as they are)")
    ap.add_argument("--detector", type=Path, default=Path(DETECTOR_MODEL) / MODEL_FILE)
    ap.add_argument("--pose", type=Path, nargs="+", default=[Path(POSE_MODEL) / MODEL_FILE,
                                                              Path(PERSON_MODEL) / MODEL_FILE],
                    help="pose networks (robot, person); the ones that exist are used")
    ap.add_argument("--out", type=Path, default=Path("reports/bench/app.md"))
    ap.add_argument("--calibrate-on", default="data/composite/val", help="int8 rows: frames to calibrate on")
    ap.add_argument("--calibration-frames", type=int, default=40, help="int8 rows: how many of them")
    args = ap.parse_args()
    params = load_params(args.params)
    threads = configure_threads(params.run.threads)  # as `ropose run` does: the rows time what the command runs
    size = None if args.size == "none" else tuple(int(v) for v in args.size.split("x"))
    frames = load_frames(args.source, args.frames, size)  # type: ignore[arg-type]
    calibration = load_frames(args.calibrate_on, args.calibration_frames, size)  # type: ignore[arg-type]
    reader = open_split(args.source) if frames[0].label is not None else None
    scale = (1.0, 1.0)
    if reader is not None and size is not None:
        cam = reader.metadata.cameras[frames[0].stream]
        scale = (cam.width / size[0], cam.height / size[1])
    poses = [p for p in args.pose if p.is_file()]
    rows, base_fps, fastest = [], None, None

    def run(p: RunPath) -> float:
        configure_threads(p.cfg.worker_threads(threads))  # as `ropose run` does (sessions take them when made)
        models = Models.load(args.detector, poses, p.cfg, "cpu")
        fps, stages, records = measure(models, p.cfg, params.track, frames, calibration, args.passes)
        configure_threads(threads)
        scaled = [rescaled(r, *scale) for r in records]
        scores = {c: score_records(scaled, reader, c) for c in (Category.ROBOT, Category.PERSON)} if reader else {}
        rows.append((p.name, fps, stages, scores))
        return fps

    for p in paths(params.app):
        fps = run(p)
        base_fps = fps if p.name == "eager fp32" else base_fps
        # tracking-first runs on the fastest sequential path (it decides per frame whether the detector runs)
        if p.cfg.detector_views == Views.SINGLE and not p.cfg.pipeline and (fastest is None or fps > fastest[1]):
            fastest = (p, fps)
    assert fastest is not None
    first = fastest[0].cfg.model_copy(update={"tracking_first": True})
    run(RunPath(f"{fastest[0].name}, tracking-first", first))
    # the other setting of app.refit_enlarge: a tracker box's pose keeps that box, or takes its joints' box
    refit = RunPath(f"{fastest[0].name}, tracking-first, boxes refitted to the joints", first.model_copy(
        update={"refit_enlarge": REFIT_ENLARGE})) if first.refit_enlarge is None else RunPath(
        f"{fastest[0].name}, tracking-first, tracker's boxes kept", first.model_copy(update={"refit_enlarge": None}))
    run(refit)
    h, w = frames[0].image.shape[:2]  # type: ignore[union-attr]
    models = Models.load(args.detector, poses, params.app, "cpu")
    inputs = ", ".join(f"{c} {m.cfg.input_size}" for c, m in models.poses.items())
    people = sum(len(f.label.instances_of(Category.PERSON)) for f in frames if f.label is not None)
    lines = [f"# ropose run: frames/s by path ({describe(torch.device('cpu'))})", "",
             f"{len(frames)} frames of `{args.source}` at {w}x{h} ({people} people in them); detector input "
             f"{models.detector.cfg.input_size}, pose inputs {inputs} (`{args.detector}`, "
             f"{', '.join(f'`{p}`' for p in poses)}); tracking on; frames decoded beforehand (the decode is not in "
             "these figures). Ratios against eager fp32 with one view, in this run; each path's fastest of "
             f"{args.passes} passes.", "",
             "| path | frames/s | x eager fp32 | detect ms | pose ms | track ms | detector runs | robots found | "
             "robot PCK@0.5 | people found | person PCK@0.5 |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, fps, st, sc in rows:
        cells = [f"{sc[c][k]:.3f}" if sc and sc[c].get("instances", 1) and c.value in models.poses else "-"
                 for c in (Category.ROBOT, Category.PERSON) for k in ("found_fraction", "pck_0.5")]
        lines.append(f"| {name} | {fps:.1f} | {fps / base_fps:.2f} | {st['detect']:.1f} | {st['pose']:.1f} | "  # type: ignore[operator]
                     f"{st['track']:.2f} | {int(st['detector runs'])} | {' | '.join(cells)} |")
    if reader is not None:
        lines += ["", "Found (IoU >= 0.5) and PCK@0.5 (robot: J0-J1 reference; person: the evaluation's torso "
                  "reference; one not found counts its joints wrong) of each path's records against the labels, "
                  "in the labels' pixels."]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
