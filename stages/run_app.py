"""`ropose run SOURCE`: the streaming application on a user's own frames (not a DVC stage: the product).

Reads `app` and `track` from params.yaml (the library's defaults where there is no params file: the
command also works outside a checkout), loads the pipeline's models unless others are named, and
writes what was asked into the out folder: frames.jsonl, recording.rrd, annotated.mp4, annotated/.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from pipeline.params import format_validation_error, load_params
from pipeline.paths import DETECTOR_MODEL, MODEL_FILE, PERSON_MODEL, POSE_MODEL, trained_pose_models
from ropose.app.config import AppConfig, Runtime
from ropose.app.outputs import ImagesSink, JsonLinesSink, RerunSink, Sink, VideoSink
from ropose.app.overlay import BaseFrame
from ropose.app.runner import RunSummary, run_stream
from ropose.app.source import open_source
from ropose.app.stream import Models, StreamApp
from ropose.calib.config import CameraCalibration
from ropose.errors import ConfigError, DataError
from ropose.finetune.config import FinetuneConfig
from ropose.finetune.mine import Referee
from ropose.finetune.online import OnlineFinetuner
from ropose.io import read_model
from ropose.runtime import configure_threads
from ropose.shipped import DETECTOR, POSE_PERSON, POSE_ROBOT, ShippedCard, shipped
from ropose.skeleton import ARM_7, HUMANOID_15
from ropose.structures import CameraIntrinsics, Category
from ropose.track.config import TrackerConfig

JSONL_FILE, RRD_FILE, VIDEO_FILE, IMAGES_DIR = "frames.jsonl", "recording.rrd", "annotated.mp4", "annotated"
FINETUNE_DIR = "finetune"  # --finetune-every: each round's mined frames and detector
TRAINED_POSE = {POSE_ROBOT: POSE_MODEL, POSE_PERSON: PERSON_MODEL}  # a shipped pose network: the out it stands in for


@dataclass(frozen=True)
class Outputs:
    jsonl: bool = True
    rrd: bool = True
    video: bool = False
    images: bool = False
    spawn: bool = False
    serve: bool = False


def settings(params_file: Path, overrides: dict[str, Any], device: str | None,
             track_overrides: dict[str, Any] | None = None) -> tuple[AppConfig, TrackerConfig, str]:
    """The app's and tracker's settings and the device: params.yaml's where it exists, with the CLI's
    overrides (of `app` and of `track`) validated the same way; its run.threads set for this process (half of
    them with the app's pipeline, whose two workers run at once)."""
    if params_file.is_file():
        params = load_params(params_file)
        app_cfg, track_cfg, run_device, threads = params.app, params.track, params.run.device, params.run.threads
    else:
        app_cfg, track_cfg, run_device, threads = AppConfig(), TrackerConfig(), "auto", "auto"
    try:
        app_cfg = AppConfig.model_validate({**app_cfg.model_dump(), **overrides})
        track_cfg = TrackerConfig.model_validate({**track_cfg.model_dump(), **(track_overrides or {})})
    except ValidationError as exc:
        raise ConfigError(format_validation_error("ropose run", exc)) from None
    configure_threads(app_cfg.worker_threads(configure_threads(threads)))  # sessions take the count when made
    return app_cfg, track_cfg, device or run_device


def model_files(root: Path, detector: Path | None, poses: list[Path]) -> tuple[Path, list[Path], list[str]]:
    """The detector and the pose networks: those named, else the pipeline's (the person network where it was
    trained), else those that ship with the package (`ropose.shipped`), with a line saying so; a named file that
    is missing is an error."""
    notes = []
    if detector is None:
        detector = root / DETECTOR_MODEL / MODEL_FILE
        if not detector.is_file() and (found := shipped(DETECTOR)) is not None:
            detector = found[0]
            notes.append(shipped_note(*found, root / DETECTOR_MODEL))
    if not poses:
        poses = trained_pose_models(root)
        if not poses:
            ready = {n: found for n in (POSE_ROBOT, POSE_PERSON) if (found := shipped(n)) is not None}
            poses = [path for path, _ in ready.values()]
            notes += [shipped_note(*found, root / TRAINED_POSE[n]) for n, found in ready.items()]
        if not poses:
            raise DataError(root / POSE_MODEL / MODEL_FILE, "no pose network: train one (`dvc repro`) or pass --pose")
    for path in (detector, *poses):
        if not path.is_file():
            raise DataError(path, "model file is missing")
    return detector, poses, notes


def shipped_note(path: Path, card: ShippedCard, trained: Path) -> str:
    return (f"using the shipped {card.name} {path} (profile {card.profile}, commit {card.commit[:10]}): {trained} "
            "has no trained model (`dvc repro`)")


def sinks(out: Path, outputs: Outputs, models: Models, fps: float | None, keypoint_score: float,
          overlay: BaseFrame | None = None) -> list[Sink]:
    skeletons = {c: est.card.skeleton for c, est in models.poses.items()}
    found: list[Sink] = []
    try:
        if outputs.jsonl:
            found.append(JsonLinesSink(out / JSONL_FILE))
        if outputs.rrd or outputs.spawn or outputs.serve:
            found.append(RerunSink(out / RRD_FILE if outputs.rrd else None, skeletons, keypoint_score,
                                   spawn=outputs.spawn, serve=outputs.serve, overlay=overlay))
        if outputs.video:
            found.append(VideoSink(out / VIDEO_FILE, fps or 10.0, skeletons, keypoint_score, overlay))
        if outputs.images:
            found.append(ImagesSink(out / IMAGES_DIR, skeletons, keypoint_score, overlay))
    except BaseException:  # a sink that cannot open (a viewer that will not spawn) closes those opened before it
        for sink in found:
            sink.close()
        raise
    return found


def base_frame(calibration: Path, intrinsics: Path | None) -> BaseFrame:
    """The overlay of `--calibration`: its camera, with the intrinsics it carries (calibrate-camera writes
    them) or those of `--intrinsics`."""
    cal = read_model(calibration, CameraCalibration)
    k = read_model(intrinsics, CameraIntrinsics) if intrinsics is not None else cal.intrinsics
    if k is None:
        raise DataError(calibration, "has no intrinsics: pass --intrinsics (or calibrate with "
                        "`ropose calibrate-camera`, which writes them)", field="intrinsics")
    return BaseFrame(cal.matrix(calibration), k)


def online_finetuner(params_file: Path, models: Models, every: int, out: Path, app_cfg: AppConfig
                     ) -> OnlineFinetuner:
    """`--finetune-every N`: mining and finetune settings from params.yaml's `finetune` (the library's
    defaults without one); each round's detector in out/finetune."""
    cfg = load_params(params_file).finetune if params_file.is_file() else FinetuneConfig()
    skeletons = {Category.ROBOT.value: ARM_7.name, Category.PERSON.value: HUMANOID_15.name,
                 **{c: est.card.skeleton for c, est in models.poses.items()}}
    ft = FinetuneConfig.model_validate(cfg.model_dump(include=set(FinetuneConfig.model_fields)))
    # the person network, where the run has one, referees the robots mined, unless the application has already
    # left out every robot it calls a person (asking again would be a second pass that finds none)
    person = None if app_cfg.referee_joints is not None else models.poses.get(Category.PERSON.value)
    return OnlineFinetuner(models.detector, ft, every, out / FINETUNE_DIR, skeletons,
                           referee=Referee.from_config(person, ft.mining))


def run(source: str, params_file: Path, root: Path, detector: Path | None, poses: list[Path], out: Path,
        outputs: Outputs, overrides: dict[str, Any], device: str | None = None, limit: int | None = None,
        progress: bool = True, finetune_every: int = 0, calibration: Path | None = None,
        intrinsics: Path | None = None, say: Callable[[str], None] = print,
        track_overrides: dict[str, Any] | None = None) -> RunSummary:
    """``detector`` None: the pipeline's, else the shipped one; ``say`` gets a line where a shipped model runs."""
    app_cfg, track_cfg, device_name = settings(params_file, overrides, device, track_overrides)
    if finetune_every and app_cfg.int8:
        raise ValueError("--finetune-every trains the torch detector in place: it cannot run with app.int8")
    if finetune_every and app_cfg.pipeline:
        raise ValueError("--finetune-every trains the detector in place between frames: it cannot run with "
                         "app.pipeline, which runs the detector ahead on the next frame")
    if finetune_every and app_cfg.runtime == Runtime.AUTO:  # finetuning trains the torch detector in place
        app_cfg = app_cfg.model_copy(update={"runtime": Runtime.TORCH})
    detector, poses, notes = model_files(root, detector, poses)
    for note in notes:
        say(note)
    stream = open_source(source)
    models = Models.load(detector, poses, app_cfg, device_name)
    app = StreamApp(models, app_cfg, track_cfg)
    overlay = base_frame(calibration, intrinsics) if calibration is not None else None
    # the finetuner first: it can refuse the models, and the sinks would already have replaced earlier outputs
    finetuner = online_finetuner(params_file, models, finetune_every, out, app_cfg) if finetune_every else None
    found = sinks(out, outputs, models, stream.fps, track_cfg.keypoint_score, overlay)
    if finetuner is not None:
        found.append(finetuner)
    summary = run_stream(stream, app, found, progress, limit)
    for event in app.int8_events:
        say(event)
    if app.calibrating:
        say(f"int8: still fp32 (fewer than {app_cfg.calibration_frames} inputs seen): "
            + ", ".join(str(n.path) for n in app.calibrating))
    if app.recalibrating:
        say("int8: still fp32, recording again after a drift: "
            + ", ".join(str(n.fp32_path) for n in app.recalibrating))
    return summary


def summary_text(summary: RunSummary, out: Path) -> str:
    """The run's line: frames/s over all frames and after the warm-up (exports, int8 calibration), and the
    stages' ms per frame after the warm-up where any frame came after it."""
    seconds, label = (summary.steady, "after it") if summary.steady else (summary.seconds, "")
    ms = ", ".join(f"{k} {v * 1000:.1f}" for k, v in seconds.items() if k != "total")
    after = f" ({summary.steady_fps:.1f} after the first {summary.warmup}, which warm up)" if summary.steady else ""
    return (f"run: {summary.frames} frames ({summary.failed} unreadable) at {summary.fps:.1f} frames/s{after}, "
            f"detector on {summary.detector_runs}; ms per frame{' ' + label if label else ''}: {ms}; outputs in {out}")
