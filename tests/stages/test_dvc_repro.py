"""End to end: `dvc repro` of the whole DAG on the ci profile, in a temporary copy of the repo."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from pipeline.compose import compose, write_params
from pipeline.tracking import tracking_uri
from ropose.dataset import open_split
from ropose.structures import Category

pytestmark = pytest.mark.slow


def _copy_repo(src: Path, dst: Path) -> None:
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"], cwd=src,
                           capture_output=True, text=True, check=True).stdout.split("\0")
    for rel in filter(None, files):
        if (src / rel).is_file():
            (dst / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src / rel, dst / rel)


def _run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float = 900) -> str:
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(cmd)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout + proc.stderr


@pytest.fixture(scope="module")
def ci_repro(tmp_path_factory: pytest.TempPathFactory) -> Path:
    repo = Path(__file__).resolve().parents[2]
    work = tmp_path_factory.mktemp("repo")
    _copy_repo(repo, work)
    write_params(compose(work / "params", "ci"), work / "params.yaml")
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "MLFLOW_DISABLE_TELEMETRY": "true", "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t",
           "GIT_COMMITTER_NAME": "t", "GIT_COMMITTER_EMAIL": "t@t"}
    _run(["git", "init", "-q"], work, env)
    _run(["git", "add", "-A"], work, env)
    _run(["git", "commit", "-q", "-m", "ci copy"], work, env)
    # the ci DAG fitted the old 900 s on a CPU with native bf16; it takes about 30 min on one without
    # (fp32 training; measured on a 2-core Xeon @ 2.0 GHz with AVX-512 only: the detector alone 17.5 min)
    _run(["dvc", "repro"], work, env, timeout=3600)
    return work


def test_repro_writes_every_split(ci_repro: Path) -> None:
    for split in ("train", "val", "test", "seq_0"):
        reader = open_split(ci_repro / "data/sim" / split)
        assert len(reader) == reader.manifest.images > 0  # type: ignore[union-attr]
        assert reader.metadata.cameras["cam0"].width == 320
    assert (ci_repro / "dvc.lock").is_file()
    assert (ci_repro / "reports/sim/metrics.json").is_file()


def test_repro_composites_every_split(ci_repro: Path) -> None:
    for split in ("train", "val", "test", "seq_0"):
        reader = open_split(ci_repro / "data/composite" / split)
        assert len(reader) == len(open_split(ci_repro / "data/sim" / split))
        assert not reader.metadata.greenscreened
        assert (ci_repro / f"reports/composite/sheets/{split}.png").is_file()
    metrics = json.loads((ci_repro / "reports/composite/metrics.json").read_text())
    assert metrics["chroma_key_iou"] >= 0.98


def test_repro_trains_and_evaluates_the_pose_network(ci_repro: Path) -> None:
    assert (ci_repro / "models/pose_robot/model.pt").is_file()
    metrics = json.loads((ci_repro / "reports/evaluate/robot/metrics.json").read_text())
    # learned: far below the same network untrained in loss, and well above both baselines in PCK
    # (measured on this profile, fp32: PCK@0.8 0.25 against the mean pose's 0.05; median error 28 px against 33)
    assert metrics["loss"] < 0.5 * metrics["baseline.untrained.loss"]
    for alpha in ("0.5", "0.8"):
        assert metrics[f"pck_{alpha}"] > 2 * metrics[f"baseline.mean_pose.pck_{alpha}"], metrics
        assert metrics[f"pck_{alpha}"] > 4 * metrics[f"baseline.untrained.pck_{alpha}"], metrics
    assert metrics["px_median"] < metrics["baseline.mean_pose.px_median"]
    for plot in ("pck_curves.png", "pixel_errors.png", "methods.png", "pck_curve.json"):
        assert (ci_repro / "reports/evaluate/robot/plots" / plot).is_file()
    assert "A_dark" in (ci_repro / "reports/evaluate/robot/methods.md").read_text()
    assert metrics["oks.AP"] >= metrics["baseline.untrained.oks.AP"]


def test_repro_trains_and_evaluates_the_person_network(ci_repro: Path) -> None:
    from ropose.pose.predict import PoseEstimator

    estimator = PoseEstimator.load(ci_repro / "models/pose_person/model.pt", "cpu")
    assert estimator.card.skeleton == "humanoid15" and estimator.category == "person"
    assert estimator.flip_permutation[3] == 6  # the right shoulder's channel swaps with the left's in a mirror
    metrics = json.loads((ci_repro / "reports/evaluate/person/metrics.json").read_text())
    # learned from the few ci people: above the untrained network and the mean pose in PCK (OKS AP needs
    # errors of a few pixels on these small people, which the ci network does not reach: measured 0)
    assert metrics["loss"] < 0.8 * metrics["baseline.untrained.loss"], metrics
    assert metrics["pck_0.5"] > max(metrics["baseline.untrained.pck_0.5"], metrics["baseline.mean_pose.pck_0.5"])
    assert metrics["px_median"] < metrics["baseline.mean_pose.px_median"]
    assert metrics["oks.AP"] >= metrics["baseline.untrained.oks.AP"] and metrics["test_instances"] >= 20
    for key in ("pck_0.5.left_wrist", "e2e.oks.AP", "e2e.pck_0.5", "skipped_instances"):
        assert key in metrics, key


def test_repro_trains_and_evaluates_the_detector(ci_repro: Path) -> None:
    assert (ci_repro / "models/detector/model.pt").is_file()
    metrics = json.loads((ci_repro / "reports/evaluate_detector/metrics.json").read_text())
    # an untrained detector finds nothing (AP ~0); the ci one must have learned to find robots
    # (measured on this profile, fp32 on a Zen 4 EPYC capped to AVX2: robot AP50 0.31)
    assert metrics["robot.ap_50"] > 0.15, metrics
    for key in ("robot.coco_AP", "robot.f1_0.5", "robot.miou", "person.ap_50"):
        assert key in metrics
    # the model runs at each class's score threshold tuned on val
    trained = json.loads((ci_repro / "reports/train_detector/metrics.json").read_text())
    from ropose.detect.model import load_detector

    cfg = load_detector(ci_repro / "models/detector/model.pt")[1]
    for name in ("robot", "person"):
        assert 0.01 <= trained[f"score_threshold.{name}"] < 1
        assert cfg.class_thresholds[name] == trained[f"score_threshold.{name}"]
    for plot in ("pr_curves.png", "f1_over_iou.png", "f1_over_iou_robot.json", "f1_over_iou_person.json"):
        assert (ci_repro / "reports/evaluate_detector/plots" / plot).is_file()
    # the recall groups split the robot ground truth; a looser IoU never finds fewer
    def count(group: str) -> float:
        return metrics[f"robot.groups.{group}.instances"]

    assert count("simulated") + count("pasted") == metrics["robot.ground_truth"]
    hidden = ("joints_hidden_0", "joints_hidden_1_2", "joints_hidden_3_plus")
    assert sum(count(g) for g in hidden) == metrics["robot.ground_truth"]
    for group in ("pasted", "cut_by_border", *hidden):
        if count(group):
            assert metrics[f"robot.groups.{group}.recall_0.2"] >= metrics[f"robot.groups.{group}.recall"]
    # every miss has one kind: the kinds add up to the robots the groups count as missed
    missed = sum(count(g) * (1 - metrics[f"robot.groups.{g}.recall"]) for g in ("simulated", "pasted") if count(g))
    assert sum(metrics[f"robot.errors.miss.{k}"] for k in ("taken", "scored_low", "loose", "no_box")) == round(missed)
    pose = json.loads((ci_repro / "reports/evaluate/robot/metrics.json").read_text())
    assert 0 < pose["e2e.found_fraction"] <= 1 and "e2e.pck_0.5" in pose


def test_repro_benchmarks_the_tracker(ci_repro: Path) -> None:
    metrics = json.loads((ci_repro / "reports/track/metrics.json").read_text())
    # on ground truth the corner motion predicts the next box (measured on this profile: F1@0.5 0.864, mIoU 0.834,
    # the misses where the crossing arm enters or leaves at a border; method A's box 0.658)
    assert metrics["gt.method_b.f1_0.5"] >= 0.8 and metrics["gt.method_b.miou"] > metrics["gt.method_a.miou"]
    # consecutive poses are more alike than other instances' (the descriptor separates them)
    assert metrics["similarity.ground_truth.mean"] > 0.9
    # on the same corrupted ground truth of one arm it keeps the robot's id as well as ByteTrack (measured: equal)
    assert metrics["robot.gt.seq.kinematic.idf1"] >= metrics["robot.gt.seq.bytetrack.idf1"] - 0.02 > 0.5
    assert metrics["robot.gt.seq.kinematic.id_switches"] <= metrics["robot.gt.seq.bytetrack.id_switches"]
    # the crossings were tracked too (their figures on this tiny profile: docs/experiments.md)
    assert 0 < metrics["robot.gt.cross.kinematic.idf1"] <= 1 and "robot.gt.cross.bytetrack.hota" in metrics
    assert "net.misses_without_tracking" in metrics and metrics["net.robots"] > 0
    crossings = json.loads((ci_repro / "reports/crossings/metrics.json").read_text())
    assert crossings["cross_0.frames_with_two_robots"] > 0 and open_split(ci_repro / "data/tracks/cross_1")
    for plot in ("similarity.png", "prediction_error.png", "prediction_error.json"):
        assert (ci_repro / "reports/track/plots" / plot).is_file()


def test_repro_measures_calibration(ci_repro: Path) -> None:
    metrics = json.loads((ci_repro / "reports/calibrate/metrics.json").read_text())
    # ground-truth pixels: less noise and more frames give a better camera (measured on this profile,
    # 20 frames: 0.5 px 27 mm against 4 px 372 mm; 1 px: 1 frame 304 mm, 20 frames 54 mm, and 118 mm with the
    # thesis's 50 points 5 cm apart)
    assert metrics["gt_0.5px.frames_20.translation_mm"] < metrics["gt_4px.frames_20.translation_mm"]
    assert metrics["gt_1px.frames_20.translation_mm"] < metrics["gt_1px.frames_1.translation_mm"]
    assert metrics["gt_1px.frames_20.translation_mm"] < metrics["gt_1px_n50_5cm.frames_20.translation_mm"]
    assert metrics["gt_0.5px.frames_20.reprojection_px"] < 1.5 and "network.frames_20.failed" in metrics
    # through a barrel lens the coefficients recover the pinhole figure; ignoring them costs (measured on this
    # profile, 20 frames, ground truth + 1 px: 54 mm pinhole, 55 mm through the lens, 282 mm taken as pinhole)
    lens = metrics["lens_gt_1px.frames_20.translation_mm"]
    assert lens < 1.3 * metrics["gt_1px.frames_20.translation_mm"]
    assert metrics["lens_gt_1px_as_pinhole.frames_20.translation_mm"] > 2 * lens
    # the ci sequence's flange faces away from its camera: the tag is looked for in every frame and never found
    assert 0 <= metrics["tag.detected"] <= 1 and "lens_network.frames_20.failed" in metrics
    assert (ci_repro / "reports/calibrate/views.png").stat().st_size > 0
    assert (ci_repro / "reports/calibrate/plots/translation_mm.png").is_file()


def test_repro_finetunes_the_detector_on_what_it_mined(ci_repro: Path) -> None:
    metrics = json.loads((ci_repro / "reports/finetune/metrics.json").read_text())
    # every frame of the 3 mining sequences was looked at, and each is admitted or rejected for one reason
    assert metrics["mining.frames"] == 180
    rejected = sum(v for k, v in metrics.items() if k.startswith("mining.rejected."))
    assert metrics["mining.admitted"] + rejected == 180
    mined = open_split(ci_repro / "data/finetune/mined")
    assert len(mined) == metrics["mining.admitted"] and (ci_repro / "reports/finetune/mined.png").is_file()
    for key in ("before.domain.robot.recall_0.5", "after.domain.robot.ap_50", "gain.original.robot.ap_50"):
        assert key in metrics
    parent = (ci_repro / "models/detector/model.pt").read_bytes()
    if not metrics["mining.admitted"]:  # the ci networks may mine nothing on some CPUs: then nothing changes
        assert metrics["finetuned"] == 0 and (ci_repro / "models/detector_finetuned/model.pt").read_bytes() == parent
        return
    # measured (fp32, Zen 4 EPYC capped to AVX2): 49 of 180 frames, 19 of 52 boxes right at IoU 0.5 (a weak pose net)
    assert metrics["finetuned"] == 1 and 0 <= metrics["self_supervision.precision_0.5"] <= 1
    assert all(f.label.provenance["parent_model"] for f in mined)
    curve = json.loads((ci_repro / "reports/finetune/curve.json").read_text())
    curve_epochs = yaml.safe_load((ci_repro / "params.yaml").read_text())["finetune"]["curve_epochs"]
    assert [r["epoch"] for r in curve] == list(range(curve_epochs + 1))
    (run,) = _runs(ci_repro, "finetune")
    import mlflow

    versions = mlflow.MlflowClient().search_model_versions("name='ropose-detector'")
    tagged = [v for v in versions if v.tags.get("lineage") == "finetune"]
    assert len(tagged) == 1 and tagged[0].tags["parent_model"] == run.data.params["parent_model"]


def test_ropose_run_on_a_sequence_writes_what_the_evaluation_scores(ci_repro: Path) -> None:
    from ropose.app.outputs import read_records
    from ropose.evaluate.run_records import score_records

    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    # the card's views, as the evaluation runs: with one view the weak ci detector's val-tuned cut found no robot
    # of seq_0 in a network trained on a Zen 4 EPYC (0.93 found in one trained on an AMX Xeon)
    run = ["ropose", "run", "data/composite/seq_0", "--no-progress", "--detector-views", "card"]
    _run([*run, "--out", "runs/ci", "--video"], ci_repro, env)
    _run([*run, "--out", "runs/ci_untracked", "--no-tracking", "--no-rrd"], ci_repro, env)
    records = list(read_records(ci_repro / "runs/ci/frames.jsonl"))
    seq = open_split(ci_repro / "data/composite/seq_0")
    assert len(records) == len(seq) and (ci_repro / "runs/ci/annotated.mp4").stat().st_size > 0
    _run([str(Path(sys.executable).parent / "rerun"), "rrd", "verify", "runs/ci/recording.rrd"], ci_repro, env)
    # at IoU 0.3 (the ci detector's boxes are loose) the app finds robots or people, and for each the tracker's
    # boxes find at least what the detector alone finds. Which of the two the weak ci detector finds in seq_0
    # depends on the CPU that trained it (robots: 0.93 on an AMX Xeon's network, 0.70 on a later one; none on a Zen 5,
    # whose network put its robot boxes on the person, found 0.41 tracked against 0.35 alone)
    untracked = list(read_records(ci_repro / "runs/ci_untracked/frames.jsonl"))
    scored = {c: score_records(records, seq, c, match_iou=0.3) for c in Category}
    alone = {c: score_records(untracked, seq, c, match_iou=0.3) for c in Category}
    assert all(scored[c]["found_fraction"] >= alone[c]["found_fraction"] for c in Category), (scored, alone)
    assert sum(s["found_fraction"] for s in scored.values()) > 0, scored
    assert scored[Category.ROBOT]["instances"] == len(seq), scored
    # instances carry track ids once confirmed (two matches): only the detector's new boxes may lack one (measured:
    # 9 of 104 robots on the ci networks, their one-frame false positives and flickers), never a tracker's box
    shown = [i for r in records for i in r["instances"]]
    unconfirmed = [i for i in shown if i.get("track_id", -1) < 1]
    assert len(unconfirmed) <= 0.2 * len(shown) and all(i["source"] == "detector" for i in unconfirmed), unconfirmed


def test_int8_recalibrates_a_detector_that_calibrated_on_a_dark_start(ci_repro: Path) -> None:
    import dataclasses

    import numpy as np

    from ropose.app.config import AppConfig
    from ropose.app.source import open_source
    from ropose.app.stream import Models, StreamApp
    from ropose.exported import exported_nets
    from ropose.track.config import TrackerConfig

    frames = [f for f in open_source(str(ci_repro / "data/composite/seq_0")) if f.image is not None]
    cfg = AppConfig(bf16=False, runtime="onnx", int8=True, int8_check_every=1, tracking=False)

    def run(stream: list) -> StreamApp:  # type: ignore[type-arg]
        models = Models.load(ci_repro / "models/detector/model.pt", [ci_repro / "models/pose_robot/model.pt"], cfg,
                             "cpu")
        app = StreamApp(models, cfg, TrackerConfig())
        for frame in stream:
            app.process(frame)
        return app

    # calibrated on the stream's first 16 frames as they are: every later input checked, none drifts (measured
    # on the ci networks, Zen 3: the detector's checks 0.005-0.011 of the box, the pose network's 0)
    normal = run(frames)
    assert len(frames) > cfg.calibration_frames + 2 and not any("drifted" in e for e in normal.int8_events)
    # calibrated on them at a tenth of their brightness: the detector's boxes on the normal frames after move by
    # 4.6-7.1 % of their size (measured; 3.9-6.7 % at a quarter), over its limit of 2.5 %, and it calibrates again
    dark = [dataclasses.replace(f, image=(f.image * 0.1).astype(np.uint8)) for f in frames[:16]]
    darkened = run(dark + frames[16:])
    (detector,) = exported_nets(darkened.models.detector.model)
    assert detector in darkened.recalibrating, darkened.int8_events
    assert any("drifted" in e and "calibrating again, on its 16 inputs" in e for e in darkened.int8_events)


def _runs(root: Path, stage: str) -> list:  # type: ignore[type-arg]
    import mlflow

    mlflow.set_tracking_uri(tracking_uri(root))
    runs = mlflow.search_runs(experiment_names=["ropose"], output_format="list")
    return [r for r in runs if r.data.tags.get("dvc.stage") == stage]


def test_repro_measures_the_look_shift(ci_repro: Path) -> None:
    import numpy as np

    # the shift split is the test split again: the same arms, people and cameras, other looks and backgrounds
    shifted, normal = open_split(ci_repro / "data/shift/sim/test"), open_split(ci_repro / "data/sim/test")
    assert len(shifted) == len(normal) == 60
    for a, b in zip(shifted, normal, strict=True):
        assert all(np.allclose(x.uv(), y.uv()) for x, y in zip(a.label.instances, b.label.instances, strict=True))
    gap = json.loads((ci_repro / "reports/shift/gap.json").read_text())
    # measured on this profile (fp32): robot AP50 0.312 -> 0.082, PCK@0.5 0.144 -> 0.113
    assert gap["detector.robot.ap_50.shift"] < gap["detector.robot.ap_50.test"]
    assert gap["pose_robot.pck_0.5.gap"] == round(gap["pose_robot.pck_0.5.test"] - gap["pose_robot.pck_0.5.shift"], 5)
    (evaluate,) = _runs(ci_repro, "evaluate@robot on data/shift/composite/test")
    assert evaluate.data.params["data"].endswith("data/shift/composite/test")
    assert (ci_repro / "reports/shift/sheet.png").stat().st_size > 0


def test_repro_logged_an_mlflow_run_per_stage(ci_repro: Path) -> None:
    (sim,) = _runs(ci_repro, "sim")
    assert sim.data.tags["profile"] == "ci" and len(sim.data.tags["git.commit"]) == 40
    assert sim.data.params["sim.robot"] == "ur10"
    assert sim.data.metrics["train.images"] == 300
    (composite,) = _runs(ci_repro, "composite")
    assert composite.data.metrics["chroma_key_iou"] >= 0.98
    assert composite.data.params["composite.foreground"] == "mask"
    for category in ("robot", "person"):
        (train,) = _runs(ci_repro, f"train_pose@{category}")
        assert train.data.metrics["val_loss"] > 0 and train.data.params["pose.data.category"] == category
        (evaluate,) = _runs(ci_repro, f"evaluate@{category}")
        assert "pck_0.2" in evaluate.data.metrics and "oks.AP" in evaluate.data.metrics
    (detector,) = _runs(ci_repro, "train_detector")
    assert "val_robot.ap_50" in detector.data.metrics and detector.data.params["detector.model.family"]
    (evaluate_detector,) = _runs(ci_repro, "evaluate_detector")
    assert "robot.coco_AP" in evaluate_detector.data.metrics
    (track,) = _runs(ci_repro, "track_bench")
    assert "gt.method_b.f1_0.5" in track.data.metrics


def test_repro_writes_curves_and_headlines_people_read(ci_repro: Path) -> None:
    for stage, model, score in (("train_pose/robot", "pose_robot", "val_pck_0_2"),
                                ("train_pose/person", "pose_person", "val_pck_0_2"),
                                ("train_detector", "detector", "val_robot_ap_50")):
        curve = json.loads((ci_repro / f"reports/{stage}/curve.json").read_text())
        card = json.loads((ci_repro / f"models/{model}/card.json").read_text())
        assert [r["epoch"] for r in curve] == list(range(len(card["epochs"]))) and score in curve[0]
    for stage in ("evaluate/robot", "evaluate/person", "evaluate_detector", "track"):
        headline = json.loads((ci_repro / f"reports/{stage}/headline.json").read_text())
        full = json.loads((ci_repro / f"reports/{stage}/metrics.json").read_text())
        assert 4 <= len(headline) < len(full) and all(full[k] == v for k, v in headline.items())
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    shown = _run(["dvc", "metrics", "show"], ci_repro, env)
    assert "reports/evaluate/robot/headline.json" in shown and "reports/evaluate/robot/metrics.json" not in shown


def test_second_repro_is_a_no_op(ci_repro: Path) -> None:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    out = _run(["dvc", "repro"], ci_repro, env)
    assert "didn't change" in out or "up to date" in out
