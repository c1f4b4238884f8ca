"""The `ropose` command: one subcommand per pipeline stage, the same function dvc.yaml runs."""

from __future__ import annotations

import atexit
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, NoReturn, TypeVar

import typer

from pipeline.paths import PARAMS_DIR, PARAMS_FILE, repo_root
from ropose.errors import RoposeError
from ropose.structures import Category

app = typer.Typer(help="ropose: robot and human keypoints from RGB cameras, as a reproducible pipeline.",
                  no_args_is_help=True, pretty_exceptions_enable=False)

ParamsOpt = Annotated[Path, typer.Option("--params", help="params.yaml to read")]
CategoryOpt = Annotated[Category, typer.Option(help="which keypoint network: robot (params pose) or person "
                                                    "(pose_person over pose)")]


def _fail(exc: Exception) -> NoReturn:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(code=2)


T = TypeVar("T")


def _run(stage: Callable[[], T]) -> T:
    """Run a stage; its deliberate errors become one line on stderr and exit code 2."""
    try:
        return stage()
    except RoposeError as exc:
        _fail(exc)


@app.command()
def sim(
    params: ParamsOpt = Path(PARAMS_FILE),
    out: Annotated[Path | None, typer.Option(help="output folder (default data/sim)")] = None,
    workers: Annotated[int | None, typer.Option(min=1, help="render processes (overrides sim.workers)")] = None,
) -> None:
    """Render simulated UR10 frames (and humans) on a green screen, with labels and masks."""
    from stages import sim as stage

    metrics = _run(lambda: stage.run(params, repo_root(), out_dir=out, workers=workers))
    typer.echo(f"sim: {int(metrics['frames_rendered'])} frames in {metrics['seconds']} s")


@app.command()
def composite(
    params: ParamsOpt = Path(PARAMS_FILE),
    source: Annotated[Path | None, typer.Option("--in", help="green-screen splits (default data/sim)")] = None,
    out: Annotated[Path | None, typer.Option(help="output folder (default data/composite)")] = None,
    workers: Annotated[int | None, typer.Option(min=1, help="processes (overrides composite.workers)")] = None,
) -> None:
    """Replace the green screen with backgrounds, paste clutter robots, randomise appearance."""
    from stages import composite as stage

    metrics = _run(lambda: stage.run(params, repo_root(), in_dir=source, out_dir=out, workers=workers))
    typer.echo(f"composite: {int(metrics['images_composited'])} images in {metrics['seconds']} s")


@app.command("train-pose")
def train_pose(
    params: ParamsOpt = Path(PARAMS_FILE),
    data: Annotated[Path | None, typer.Option(help="folder with train/ and val/ (default data/composite)")] = None,
    out: Annotated[Path | None, typer.Option(help="model folder (default models/pose_CATEGORY)")] = None,
    resume: Annotated[bool, typer.Option(help="continue an interrupted run with the same settings")] = True,
    category: CategoryOpt = Category.ROBOT,
) -> None:
    """Train a keypoint network (simple baseline on a ResNet): the robot's (params `pose`) or a person's
    (`pose_person` over it); runs under torchrun too."""
    from stages import train_pose as stage

    metrics = _run(lambda: stage.run(params, repo_root(), data_dir=data, out_dir=out, resume=resume,
                                     category=category.value))
    typer.echo(f"train-pose ({category.value}): best epoch {int(metrics['best_epoch'])}, "
               f"{int(metrics['skipped_train_instances'])} training instances skipped (too few joints in view)")


@app.command("train-detector")
def train_detector(
    params: ParamsOpt = Path(PARAMS_FILE),
    data: Annotated[Path | None, typer.Option(help="folder with train/ and val/ (default data/composite)")] = None,
    out: Annotated[Path | None, typer.Option(help="model folder (default models/detector)")] = None,
    resume: Annotated[bool, typer.Option(help="continue an interrupted run with the same settings")] = True,
) -> None:
    """Train the robot and person detector (torchvision, from scratch)."""
    from stages import train_detector as stage

    metrics = _run(lambda: stage.run(params, repo_root(), data_dir=data, out_dir=out, resume=resume))
    typer.echo(f"train-detector: best epoch {int(metrics['best_epoch'])}, "
               f"val robot AP50 {metrics.get('val_robot.ap_50', float('nan')):.3f}")


@app.command("evaluate-detector")
def evaluate_detector(
    params: ParamsOpt = Path(PARAMS_FILE),
    data: Annotated[Path | None, typer.Option(help="test split: any dataset folder in this project's format")] = None,
    model: Annotated[Path | None, typer.Option(help="trained detector (default models/detector/model.pt)")] = None,
    out: Annotated[Path | None, typer.Option(help="report folder (default reports/evaluate_detector)")] = None,
) -> None:
    """Measure the detector: COCO AP, PR over IoU, F1, mIoU per class."""
    from stages import evaluate_detector as stage

    metrics = _run(lambda: stage.run(params, repo_root(), data=data, model_file=model, out_dir=out))
    typer.echo(f"evaluate-detector: robot AP50 {metrics['robot.ap_50']:.3f}, F1@0.5 {metrics['robot.f1_0.5']:.3f}; "
               f"person AP50 {metrics['person.ap_50']:.3f}")


@app.command()
def evaluate(
    params: ParamsOpt = Path(PARAMS_FILE),
    data: Annotated[Path | None, typer.Option(help="test split: any dataset folder, ours or original RoPose")] = None,
    model: Annotated[Path | None, typer.Option(help="trained model (default models/pose_CATEGORY/model.pt)")] = None,
    out: Annotated[Path | None, typer.Option(help="report folder (default reports/evaluate/CATEGORY)")] = None,
    train_data: Annotated[Path | None, typer.Option(help="training split for the mean-pose baseline")] = None,
    detector: Annotated[Path | None, typer.Option(help="detector for the end-to-end numbers (default "
                                                       "models/detector/model.pt, skipped if absent)")] = None,
    category: CategoryOpt = Category.ROBOT,
) -> None:
    """Measure a pose network: PCK, COCO keypoint AP (OKS), pixel errors, decoding methods, baselines."""
    from stages import evaluate as stage

    metrics = _run(lambda: stage.run(params, repo_root(), data=data, model_file=model, out_dir=out,
                                     train_data=train_data, detector_file=detector, category=category.value))
    typer.echo(f"evaluate ({category.value}): PCK@0.2 {metrics['pck_0.2']:.3f}, @0.5 {metrics['pck_0.5']:.3f}, "
               f"@0.8 {metrics['pck_0.8']:.3f}, OKS AP {metrics['oks.AP']:.3f} over "
               f"{int(metrics['test_instances'])} instances")


@app.command()
def calibrate(
    params: ParamsOpt = Path(PARAMS_FILE),
    data: Annotated[Path | None, typer.Option(help="folder with seq_* splits (default data/composite)")] = None,
    detector: Annotated[Path | None, typer.Option(help="trained detector (default models/detector/model.pt)")] = None,
    pose: Annotated[Path | None, typer.Option(help="robot pose network (default models/pose_robot/model.pt)")] = None,
    out: Annotated[Path | None, typer.Option(help="report folder (default reports/calibrate)")] = None,
) -> None:
    """Measure camera calibration from robot keypoints (EPnP + RANSAC + LM) on the static-camera sequences."""
    from stages import calibrate as stage

    metrics = _run(lambda: stage.run(params, repo_root(), data=data, detector_file=detector, pose_file=pose,
                                     out_dir=out))
    most = max((int(k.split(".")[1].split("_")[1]) for k in metrics if k.startswith("gt_1px.frames_")), default=0)
    nan = float("nan")
    typer.echo(f"calibrate: ground truth + 1 px, {most} frames: "
               f"{metrics.get(f'gt_1px.frames_{most}.translation_mm', nan):.1f} mm, "
               f"{metrics.get(f'gt_1px.frames_{most}.rotation_deg', nan):.3f} deg; network keypoints: "
               f"{metrics.get(f'network.frames_{most}.translation_mm', nan):.1f} mm; AprilTag: "
               f"{metrics.get(f'tag.frames_{most}.translation_mm', nan):.1f} mm (found in "
               f"{metrics.get('tag.detected', nan):.0%} of the frames)")


@app.command("calibrate-camera")
def calibrate_camera(
    source: Annotated[str, typer.Argument(help="the recording of a static camera: a video, a folder of images "
                                               "named by their time in seconds, or a glob")],
    joints: Annotated[Path, typer.Option(help="joint log: CSV (time, q0..qN) or JSON [{time, joints}]")],
    intrinsics: Annotated[Path, typer.Option(help="camera intrinsics JSON (width, height, fx, fy, cx, cy, "
                                                  "distortion)")],
    out: Annotated[Path, typer.Option(help="the calibration JSON to write (what label-recording reads)")],
    params: ParamsOpt = Path(PARAMS_FILE),
    clicked: Annotated[Path | None, typer.Option(help="hand-clicked pixels JSON {frames: [{image, pixels: "
                                                      "{J0: [u, v], ...}}]} instead of the networks")] = None,
    tag: Annotated[bool, typer.Option("--tag", help="the corners of an AprilTag on the flange instead of the "
                                                   "networks (params calibrate.tag: family, id, size, link)")] = False,
    detector: Annotated[Path | None, typer.Option(help="trained detector (default models/detector)")] = None,
    pose: Annotated[Path | None, typer.Option(help="robot pose network (default models/pose_robot)")] = None,
    frames: Annotated[int, typer.Option(min=1, help="frames the networks look at, evenly spread")] = 50,
    fps: Annotated[float | None, typer.Option(help="frame rate (default: the video's; images: their names)")] = None,
    start: Annotated[float, typer.Option(help="seconds added to every frame's time (the clocks' offset)")] = 0.0,
) -> None:
    """Calibrate a static camera to the robot base from a recording: network keypoints, clicked pixels or a tag."""
    from stages import calibrate_camera as stage

    cfg = _run(lambda: stage.settings(params))  # a bad params.yaml: one line naming the file and the key
    result, gathered = _run(lambda: stage.run(source, joints, intrinsics, out, cfg, repo_root(), clicked, detector,
                                              pose, frames, fps, start, tag))
    typer.echo(f"calibrate-camera ({result.source}, {result.frames} frames; {gathered.no_joints} without a joint "
               f"sample, {gathered.no_keypoints} without keypoints): reprojection {result.rmse_px:.2f} px, "
               f"{result.inliers} of {result.used} inliers ({result.distinct_points} distinct 3D points) -> {out}")
    if result.flagged:
        typer.echo(f"warning: {result.flagged}", err=True)


@app.command("label-recording")
def label_recording(
    source: Annotated[str, typer.Argument(help="the recording: a video, a folder of images named by their time "
                                               "in seconds, or a glob")],
    joints: Annotated[Path, typer.Option(help="joint log: CSV (time, q0..qN) or JSON [{time, joints}]")],
    intrinsics: Annotated[Path, typer.Option(help="camera intrinsics JSON (width, height, fx, fy, cx, cy, "
                                                  "distortion)")],
    calibration: Annotated[Path, typer.Option(help="calibration JSON: {camera_from_base: 4x4}")],
    out: Annotated[Path, typer.Option(help="the dataset split to write")],
    params: ParamsOpt = Path(PARAMS_FILE),
    fps: Annotated[float | None, typer.Option(help="frame rate (default: the video's; images: their names)")] = None,
    start: Annotated[float, typer.Option(help="seconds added to every frame's time (the clocks' offset)")] = 0.0,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
    allow_flagged: Annotated[bool, typer.Option("--allow-flagged", help="label with a calibration its report "
                                                                       "flags (refused otherwise)")] = False,
) -> None:
    """Label a recording of a real robot from its joint log and a calibrated camera: a dataset split."""
    from pipeline.params import load_params
    from stages import label_recording as stage

    cfg = _run(lambda: load_params(params).label_recording) if params.is_file() else stage.LabelConfig()
    summary = _run(lambda: stage.run(source, joints, intrinsics, calibration, out, cfg, start, fps, progress,
                                     allow_flagged))
    typer.echo(f"label-recording: {summary.labelled} of {summary.frames} frames labelled "
               f"({summary.no_joints} without a joint sample within {cfg.max_gap_s} s, {summary.unreadable} "
               f"unreadable) -> {out}")


@app.command()
def crossings(
    params: ParamsOpt = Path(PARAMS_FILE),
    out: Annotated[Path | None, typer.Option(help="output folder (default data/tracks)")] = None,
) -> None:
    """Add a second arm crossing each sequence's (in front, behind, out of view and back): the tracker's test."""
    from stages import crossings as stage

    metrics = _run(lambda: stage.run(params, repo_root(), out_dir=out))
    typer.echo(f"crossings: {int(metrics['frames'])} frames in {metrics['seconds']} s")


@app.command()
def domain(
    params: ParamsOpt = Path(PARAMS_FILE),
    out: Annotated[Path | None, typer.Option(help="output folder (default data/domain)")] = None,
) -> None:
    """Render and composite the finetune's new domain (`finetune.domain` over the sim and composite settings)."""
    from stages import domain as stage

    metrics = _run(lambda: stage.run(params, repo_root(), out_dir=out))
    typer.echo(f"domain: {int(metrics['sequences'])} sequences, {int(metrics['frames'])} frames in "
               f"{metrics['seconds']} s")


@app.command()
def shift(
    params: ParamsOpt = Path(PARAMS_FILE),
    out: Annotated[Path | None, typer.Option(help="output folder (default data/shift)")] = None,
) -> None:
    """Render the look-shift split: the test split again, with looks and backgrounds training never uses."""
    from stages import shift as stage

    metrics = _run(lambda: stage.run(params, repo_root(), out_dir=out))
    typer.echo(f"shift: {int(metrics['frames'])} frames on {int(metrics['photos'])} photos in {metrics['seconds']} s")


@app.command("shift-gap")
def shift_gap() -> None:
    """How much the look shift costs: the shift split's detector and pose figures against the test split's."""
    from stages import shift_gap as stage

    figures = _run(lambda: stage.run(repo_root()))
    nan = float("nan")
    typer.echo(f"shift-gap: robot AP50 {figures.get('detector.robot.ap_50.test', nan):.3f} -> "
               f"{figures.get('detector.robot.ap_50.shift', nan):.3f}, PCK@0.5 "
               f"{figures.get('pose_robot.pck_0.5.test', nan):.3f} -> "
               f"{figures.get('pose_robot.pck_0.5.shift', nan):.3f}")


@app.command()
def finetune(params: ParamsOpt = Path(PARAMS_FILE)) -> None:
    """Mine the new domain with the detector, tracker and pose network, finetune the detector's heads on it,
    and measure before and after (reports/finetune)."""
    from stages import finetune as stage

    metrics = _run(lambda: stage.run(params, repo_root()))
    gain = metrics.get("gain.domain.robot.recall_0.5", 0.0)
    typer.echo(f"finetune: {int(metrics['mining.admitted'])} frames mined, held-out recall@0.5 gain {gain:+.3f}, "
               f"{metrics['seconds']} s")


@app.command("track-bench")
def track_bench(
    params: ParamsOpt = Path(PARAMS_FILE),
    data: Annotated[Path | None, typer.Option(help="folder with seq_* splits (default data/composite)")] = None,
    detector: Annotated[Path | None, typer.Option(help="trained detector (default models/detector/model.pt; "
                                                       "the network part is skipped without one)")] = None,
    pose: Annotated[list[Path] | None, typer.Option(help="pose networks (default the pipeline's)")] = None,
    out: Annotated[Path | None, typer.Option(help="report folder (default reports/track)")] = None,
) -> None:
    """Benchmark the kinematic-chain tracker on the sequences: similarities, prediction, HOTA against ByteTrack."""
    from stages import track_bench as stage

    metrics = _run(lambda: stage.run(params, repo_root(), data=data, detector_file=detector, pose_files=pose,
                                     out_dir=out))
    nan = float("nan")
    typer.echo(f"track-bench: method B F1@0.5 {metrics.get('gt.method_b.f1_0.5', nan):.3f}; crossing robots' IDF1 "
               f"kinematic {metrics.get('robot.gt.cross.kinematic.idf1', nan):.3f}, ByteTrack "
               f"{metrics.get('robot.gt.cross.bytetrack.idf1', nan):.3f}")


def _class_scores(items: list[str] | None) -> dict[str, str] | None:
    """``--min-score robot=0.4`` options as {class: score} (the scores validated with the app's settings)."""
    if not items:
        return None
    pairs = [item.partition("=") for item in items]
    bad = [item for item, (name, eq, value) in zip(items, pairs, strict=True) if not (name and eq and value)]
    if bad:
        raise typer.BadParameter(f"{bad[0]!r}: expected CLASS=SCORE, e.g. robot=0.4", param_hint="--min-score")
    return {name: value for name, _, value in pairs}


@app.command("run")
def run_app(
    source: Annotated[str, typer.Argument(help="video file, image, folder of images, glob, camera index, or a "
                                               "dataset split (ours or the original RoPose format)")],
    params: ParamsOpt = Path(PARAMS_FILE),
    detector: Annotated[Path | None, typer.Option(help="trained detector (default models/detector, else the one "
                                                       "that ships with ropose)")] = None,
    pose: Annotated[list[Path] | None, typer.Option(help="pose network (repeatable; default models/pose_robot "
                                                         "and models/pose_person where they exist, else the "
                                                         "shipped ones)")] = None,
    out: Annotated[Path, typer.Option(help="folder for the outputs")] = Path("runs/latest"),
    jsonl: Annotated[bool, typer.Option(help="write frames.jsonl: one record per frame")] = True,
    rrd: Annotated[bool, typer.Option(help="write recording.rrd (open with `rerun recording.rrd`)")] = True,
    video: Annotated[bool, typer.Option(help="write annotated.mp4")] = False,
    images: Annotated[bool, typer.Option(help="write annotated/*.jpg")] = False,
    spawn: Annotated[bool, typer.Option(help="open a live Rerun viewer (needs a display)")] = False,
    serve: Annotated[bool, typer.Option(help="serve the recording to a Rerun viewer over gRPC")] = False,
    min_score: Annotated[list[str] | None, typer.Option(help="CLASS=SCORE: the detector's cut for a class (robot, "
                                                         "person; repeatable), in place of its tuned one")] = None,
    keypoint_score: Annotated[float | None, typer.Option(min=0, max=1, help="a keypoint at this score or above "
                                                         "counts as found (overrides track.keypoint_score)")] = None,
    tracking: Annotated[bool | None, typer.Option(help="track instances (overrides app.tracking)")] = None,
    tracking_first: Annotated[bool | None, typer.Option(help="skip the detector while tracks are confident")] = None,
    redetect_every: Annotated[int | None, typer.Option(min=1, help="tracking-first: detector every N frames")] = None,
    detector_views: Annotated[str | None, typer.Option(help="single | card (the test-time views)")] = None,
    pose_views: Annotated[str | None, typer.Option(help="single | card (the test-time views)")] = None,
    device: Annotated[str | None, typer.Option(help="auto | cpu | cuda (overrides run.device)")] = None,
    runtime: Annotated[str | None, typer.Option(help="auto (OpenVINO on a CPU, torch on CUDA) | torch | onnx "
                                                    "(ONNX Runtime) | openvino (bf16 where the CPU has it)")] = None,
    int8: Annotated[bool | None, typer.Option(help="onnx / openvino: the networks in int8, each calibrated on its "
                                                  "first inputs of the stream (run in fp32)")] = None,
    calibration_frames: Annotated[int | None, typer.Option(min=1, help="int8: inputs each network calibrates on")
                                  ] = None,
    int8_check_every: Annotated[int | None, typer.Option(min=0, help="int8: compare with fp32 on inputs 1, 2, "
                                                                 "4 ... then every N (0: never)")] = None,
    int8_drift: Annotated[float | None, typer.Option(min=0, max=1, help="int8: drift from fp32 (a fraction of the "
                                                                   "box) that recalibrates a network")] = None,
    int8_recalibrations: Annotated[int | None, typer.Option(min=0, help="int8: recalibrations before a network "
                                                                    "runs fp32 for good")] = None,
    pipeline: Annotated[bool | None, typer.Option(help="run the detector on the next frame while this one is "
                                                      "posed and tracked (two workers, half the threads each)")
                        ] = None,
    limit: Annotated[int | None, typer.Option(min=1, help="stop after this many frames")] = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar")] = True,
    finetune_every: Annotated[int, typer.Option(min=0, help="finetune the detector's heads in the background on "
                                                       "every N frames mined (0: off; settings: params finetune)")] = 0,
    calibration: Annotated[Path | None, typer.Option(help="a calibration file: draw the robot base frame into the "
                                                          "video, images and Rerun recording")] = None,
    intrinsics: Annotated[Path | None, typer.Option(help="the camera's intrinsics JSON, where the calibration "
                                                         "file has none")] = None,
) -> None:
    """Run the detector, pose networks and tracker on your own video, images or camera."""
    from stages import run_app as stage

    overrides = {k: v for k, v in {"tracking": tracking, "tracking_first": tracking_first,
                                   "redetect_every": redetect_every, "detector_views": detector_views,
                                   "pose_views": pose_views, "runtime": runtime, "int8": int8,
                                   "calibration_frames": calibration_frames, "int8_check_every": int8_check_every,
                                   "int8_drift": int8_drift, "int8_recalibrations": int8_recalibrations,
                                   "pipeline": pipeline,
                                   "min_scores": _class_scores(min_score)}.items()
                 if v is not None}
    track = {} if keypoint_score is None else {"keypoint_score": keypoint_score}
    outputs = stage.Outputs(jsonl=jsonl, rrd=rrd, video=video, images=images, spawn=spawn, serve=serve)
    try:
        summary = stage.run(source, params, repo_root(), detector, pose or [], out, outputs, overrides, device,
                            limit, progress, finetune_every, calibration, intrinsics,
                            say=lambda line: typer.echo(line, err=True), track_overrides=track)
    except (RoposeError, ValueError, OSError) as exc:
        _fail(exc)
    typer.echo(stage.summary_text(summary, out))
    if summary.stopped == "interrupted":
        raise typer.Exit(code=130)
    if not summary.ok:
        typer.echo(f"error: {summary.stopped}", err=True)
        raise typer.Exit(code=1)


@app.command()
def compose(
    profile: Annotated[str, typer.Option(help="ci, default or full")] = "default",
    out: Annotated[Path, typer.Option(help="file to write")] = Path(PARAMS_FILE),
    override: Annotated[list[str] | None, typer.Option(help="Hydra override key=value (repeatable)")] = None,
) -> None:
    """Compose params/ (Hydra) into params.yaml for a profile, validating the result."""
    from pipeline.compose import compose as compose_params
    from pipeline.compose import write_params
    from pipeline.params import validate_params

    try:
        data = compose_params(repo_root() / PARAMS_DIR, profile, override or [])
        validate_params(data, f"profile {profile}")
    except RoposeError as exc:
        _fail(exc)
    except Exception as exc:  # Hydra's own errors (unknown profile, bad override)
        _fail(RoposeError(f"cannot compose profile '{profile}': {exc}"))
    write_params(data, out)
    typer.echo(f"wrote {out} (profile {profile})")


def main() -> NoReturn:
    """The `ropose` command. After the command and the exit handlers, the process ends without the interpreter's
    teardown: freeing torch, torchvision and MLflow's modules takes 1.3-1.9 s, paid by every stage of the DAG
    (docs/pipeline.md); what must reach disk is closed by then (the stages write atomically, sinks close)."""
    try:
        app(prog_name="ropose")
        code = 0
    except SystemExit as exc:  # typer ends every command so; an unexpected error propagates as usual
        code = _exit_code(exc.code)
    for thread in threading.enumerate():  # what a normal exit waits for first (a background finetune round)
        if thread is not threading.main_thread() and not thread.daemon:
            thread.join()
    atexit._run_exitfuncs()  # then MLflow's, logging's, multiprocessing's handlers, as a normal exit runs them
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _exit_code(code: object) -> int:
    if code is None or isinstance(code, int):
        return code or 0
    print(code, file=sys.stderr)  # sys.exit("message"): printed, status 1, as Python does
    return 1


if __name__ == "__main__":
    main()
