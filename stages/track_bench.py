"""DVC stage `track_bench`: the kinematic-chain tracker measured on the `seq_*` splits (thesis 5.6).

On ground truth: the similarity of each instance between consecutive frames, clean, with displaced
joints and with joints dropped, against pairs of different instances (fig. 5.9), a t-SNE of the
descriptors (fig. 5.8), the predicted-joint error over k (fig. 5.10), and F1 / mIoU of the predicted
boxes of methods A, B and C (the Kalman filter; table 5.7). Multi-object HOTA / MOTA / IDF1 of the kinematic tracker
(greedy and Hungarian), a plain IoU tracker and ByteTrack, all fed the same corrupted ground truth.
With the trained detector and pose network (where they exist): the detector's misses without and
with the tracker's boxes (table 5.8), and the same trackers on the detector's own output against
the whole application.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.params import Params, load_params
from pipeline.paths import COMPOSITE_DATA, DETECTOR_MODEL, MODEL_FILE, TRACK_DATA, report_dir, trained_pose_models
from pipeline.stage import write_headline, write_metrics
from pipeline.tracking import stage_run
from ropose.app.source import open_source
from ropose.app.stream import FrameResult, Models, StreamApp
from ropose.dataset import open_split
from ropose.errors import DataError
from ropose.evaluate import track_plots
from ropose.evaluate import tracking as T
from ropose.evaluate.tables import rows_table
from ropose.instances import Instances
from ropose.io import atomic_write_json, atomic_write_text
from ropose.metrics.boxes import iou_matrix
from ropose.structures import Category
from ropose.track.config import Assignment, Method, TrackBenchConfig, TrackerConfig
from ropose.track.descriptor import describe

STAGE = "track_bench"
REPORT = "track"  # reports/track
HEADLINE = ("gt.method_a.f1_0.5", "gt.method_b.f1_0.5", "gt.method_b.displaced.f1_0.5",
            "robot.gt.cross.kinematic.idf1", "robot.gt.cross.bytetrack.idf1", "robot.gt.cross.kinematic.id_switches",
            "robot.gt.cross.bytetrack.id_switches", "net.misses_without_tracking", "net.misses_with_tracking",
            "net.recovered_fraction", "net.tracker_box_precision")


def sequence_splits(data: Path) -> list[Path]:
    found = sorted(p for p in data.glob("seq_*") if p.is_dir())
    if not found:
        raise DataError(data, "no seq_* splits to track (the sim stage writes them: sim.sequences.count)")
    return found


def corruptions(bench: TrackBenchConfig, rng: np.random.Generator) -> dict[str, Any]:
    return {"displaced": lambda kp, size: T.displace(kp, rng, size, bench.noise_sigma, bench.noise_clip_px),
            "displaced + invisible": lambda kp, size: T.displace(kp, rng, size, bench.noise_sigma,
                                                                 bench.noise_clip_px, bench.p_invisible)}


def similarity_part(streams: list[T.GroundTruth], cfg: TrackerConfig, bench: TrackBenchConfig,
                    rng: np.random.Generator, out: Path) -> dict[str, float]:
    series = {"ground truth": T.consecutive_similarities(streams, cfg.weights())}
    for name, corrupt in corruptions(bench, rng).items():
        series[name] = T.consecutive_similarities(streams, cfg.weights(), corrupt)
    series["other instances"], negatives = T.other_instance_similarities(streams, cfg.weights(),
                                                                         bench.negative_pairs, rng)
    metrics = {"similarity.other_instances.same_frame": int(negatives.startswith("same frame"))}
    for name, v in series.items():
        key = name.replace(" + ", "_").replace(" ", "_")
        ok = v[np.isfinite(v)]
        if len(ok):
            metrics[f"similarity.{key}.mean"] = round(float(ok.mean()), 5)
            metrics[f"similarity.{key}.above_threshold"] = round(float((ok >= cfg.similarity_threshold).mean()), 5)
    track_plots.similarity_histograms(series, cfg.similarity_threshold, out / "similarity.png",
                                      "robot pose similarity between consecutive frames (seq_*)")
    return metrics


def tsne_part(streams: list[T.GroundTruth], bench: TrackBenchConfig, seed: int, out: Path) -> None:
    """Descriptors of fully visible robots, embedded (fig. 5.8)."""
    rows, groups = [], []
    for gt in streams:
        for inst in gt.instances:
            if len(inst) and inst.keypoints is not None:
                d = describe(inst.keypoints, inst.boxes, gt.image_size, 0.5)
                full = d.valid.all(axis=1)
                rows += [np.concatenate([np.cos(d.angles[full]), np.sin(d.angles[full]), d.lengths[full]], axis=1)]
                groups += [gt.name] * int(full.sum())
    if not rows or bench.tsne_samples == 0:
        return
    x, g = np.concatenate(rows), np.array(groups)
    pick = np.random.default_rng(seed).permutation(len(x))[: bench.tsne_samples]
    if len(pick) < 10:
        return
    from sklearn.manifold import TSNE

    emb = TSNE(n_components=2, perplexity=min(30.0, len(pick) / 4), random_state=seed, init="pca").fit_transform(
        x[pick])
    track_plots.embedding(emb, g[pick], out / "tsne.png", "t-SNE of robot pose descriptors, by sequence")


def prediction_part(streams: list[T.GroundTruth], cfg: TrackerConfig, bench: TrackBenchConfig,
                    rng: np.random.Generator, out: Path) -> tuple[dict[str, float], list[list[str]]]:
    windows = {"clean": T.history_windows(streams, cfg.history),
               "displaced": T.history_windows(streams, cfg.history, corruptions(bench, rng)["displaced"])}
    metrics: dict[str, float] = {"gt.windows": len(windows["clean"].at)}
    if len(windows["clean"].at) == 0:
        return metrics, []
    decays = np.array(bench.decays)
    errors = {name: np.array([np.nanmean(T.joint_errors(w, k)) for k in decays]) for name, w in windows.items()}
    best = float(decays[int(np.nanargmin(errors["displaced"]))])
    for name, e in errors.items():
        metrics |= {f"gt.joint_error_px.{name}.k_{k:g}": round(float(v), 4) for k, v in zip(decays, e, strict=True)}
    metrics["gt.best_decay.displaced"] = best
    track_plots.error_over_decay(decays, errors, best, out / "prediction_error.png",
                                 f"predicted joints, H = {cfg.history} (seq_*)")
    table = []
    for method, letter in ((Method.JOINTS, "a"), (Method.CORNERS, "b"), (Method.KALMAN, "c")):
        for name, w in windows.items():
            boxes, _ = T.predict_windows(w, method, cfg.decay, cfg.box_enlarge)
            ious = T.box_ious(boxes, w.truth_boxes)
            suffix = "" if name == "clean" else ".displaced"
            f1 = {t: T.box_f1(ious, t) for t in (0.2, 0.5, 0.8)}
            metrics |= {f"gt.method_{letter}{suffix}.f1_{t}": round(v, 5) for t, v in f1.items()}
            metrics[f"gt.method_{letter}{suffix}.miou"] = round(float(ious.mean()), 5)
            table.append([f"{letter.upper()} ({method.value})", name, *(f"{v:.3f}" for v in f1.values()),
                          f"{ious.mean():.3f}"])
    return metrics, table


def corrupted_detections(gt: T.GroundTruth, bench: TrackBenchConfig, rng: np.random.Generator) -> list[Instances]:
    """Ground truth as a detector and pose network might deliver it: boxes jittered, some dropped,
    joints displaced and some not found."""
    out = []
    for inst in gt.instances:
        keep = rng.random(len(inst)) >= bench.p_missed
        inst = inst[keep]
        size = np.repeat(inst.boxes[:, 2:] - inst.boxes[:, :2], 2, axis=0).reshape(-1, 4)
        boxes = inst.boxes + rng.normal(0, bench.box_jitter, inst.boxes.shape) * size
        boxes = np.concatenate([np.minimum(boxes[:, :2], boxes[:, 2:]), np.maximum(boxes[:, :2], boxes[:, 2:])], 1)
        kp = T.displace(inst.keypoints, rng, gt.image_size, bench.noise_sigma, bench.noise_clip_px,  # type: ignore
                        bench.p_invisible)
        out.append(Instances(boxes, inst.scores, inst.categories, kp, inst.track_ids))
    return out


def trackers(cfg: TrackerConfig, joints: int, category: str, fps: float) -> dict[str, T.TrackFn]:
    """The kinematic tracker as configured; without re-identification (ByteTrack's lifecycle: a track lost is
    gone); with method B's corner motion instead of its box filter; matching as the thesis did (greedy, one
    pass, no IoU second pass); with a Hungarian assignment. The plain IoU tracker (same lifecycle and motion);
    ByteTrack."""
    one_pass = cfg.model_copy(update={"assignment": Assignment.GREEDY, "iou_fallback": None})
    corners = cfg.model_copy(update={"method": Method.CORNERS})
    hungarian = cfg.model_copy(update={"assignment": Assignment.HUNGARIAN})
    no_reid = cfg.model_copy(update={"reid_frames": 0})
    return {"kinematic": T.kinematic_tracker(cfg, joints, category),
            "kinematic_no_reid": T.kinematic_tracker(no_reid, joints, category),
            "kinematic_corners": T.kinematic_tracker(corners, joints, category),
            "kinematic_one_pass": T.kinematic_tracker(one_pass, joints, category),
            "kinematic_hungarian": T.kinematic_tracker(hungarian, joints, category),
            "iou": T.iou_tracker(cfg, category), "bytetrack": T.bytetrack(fps)}


def lifecycles(cfg: TrackerConfig, fps: float) -> str:
    """How long each tracker keeps an unseen track: the IDF1 comparison is like for like only between equal
    lifecycles."""
    return (f"Lifecycles: kinematic lost after {cfg.max_missed} frames unseen, then re-identified by pose for "
            f"{cfg.reid_frames} more (kinematic_no_reid: none; within the {cfg.max_missed} frames it matches by "
            f"predicted box and pose); ByteTrack keeps a lost track {T.bytetrack_lost_frames(fps)} frames at "
            f"{fps:g} fps (supervision's lost_track_buffer), matched by its predicted box alone.")


def group_of(gt: T.GroundTruth) -> str:
    """seq (one arm, people standing) or cross (a second arm crossing it): ``seq_0/cam0`` -> ``seq``."""
    return gt.name.split("_", 1)[0]


def mot_part(per_category: dict[str, list[T.GroundTruth]], cfg: TrackerConfig, bench: TrackBenchConfig,
             rng: np.random.Generator, fps: float) -> tuple[dict[str, float], list[list[str]]]:
    """Every tracker on the same corrupted ground truth, per category and per group of sequences."""
    metrics: dict[str, float] = {}
    table = []
    for category, streams in per_category.items():
        runs: Runs = {}
        for gt in streams:
            dets = corrupted_detections(gt, bench, rng)
            joints = next((d.keypoints.shape[1] for d in dets if d.keypoints is not None), 0)
            for name, fn in trackers(cfg, joints, category, fps).items():
                truth, tracked, members = runs.setdefault((group_of(gt), name), ([], [], []))
                truth += gt.instances
                tracked += T.run_tracker(fn, dets, gt.frames, gt.image_size)
                members.append(gt)
        scored, rows = score_runs(runs, category, "gt")
        metrics |= scored
        table += rows
    return metrics, table


Runs = dict[tuple[str, str], tuple[list[Instances], list[Instances], list[T.GroundTruth]]]


def score_runs(runs: Runs, category: str, source: str) -> tuple[dict[str, float], list[list[str]]]:
    """Each (group, tracker)'s truth and tracks scored: metrics under ``{category}.{source}.{group}.{tracker}``
    and a report row."""
    metrics: dict[str, float] = {}
    rows = []
    for (group, name), (truth, tracked, members) in sorted(runs.items()):
        m = T.mot_over_streams(streams_of(truth, tracked, members))
        metrics |= {f"{category}.{source}.{group}.{name}.{k}": round(v, 5) for k, v in m.items()}
        if m:
            rows.append([category, group, name, *(f"{m[k]:.3f}" for k in ("hota", "mota", "idf1")),
                         str(int(m["id_switches"]))])
    return metrics, rows


def streams_of(truth: list[Instances], tracked: list[Instances], streams: list[T.GroundTruth]
               ) -> list[tuple[list[Instances], list[Instances]]]:
    """Frame lists concatenated over ``streams``, cut back into one (truth, tracked) pair per stream."""
    bounds = np.cumsum([0, *(len(gt.frames) for gt in streams)])
    return [(truth[a:b], tracked[a:b]) for a, b in itertools.pairwise(bounds)]


def network_part(params: Params, root: Path, splits: list[Path], detector: Path, poses: list[Path],
                 per_category: dict[str, list[T.GroundTruth]]) -> tuple[dict[str, float], list[list[str]]]:
    """The trained networks through the application on every sequence: table 5.8, and every tracker on
    the detector's own output against the application's tracks (which add the predicted boxes)."""
    # torch, whatever app.runtime says: the benchmark's figures must not depend on the runtime a CPU picks
    app_cfg = params.app.model_copy(update={"tracking": True, "tracking_first": False, "runtime": "torch"})
    models = Models.load(detector, poses, app_cfg, params.run.device)
    results: list[FrameResult] = []
    for split in splits:
        results += list(map(StreamApp(models, app_cfg, params.track).process, open_source(split)))
    metrics: dict[str, float] = {}
    robots_seen = misses = recovered = added = added_right = 0
    recovered_iou: list[float] = []
    for r in results:
        truth = [i for i in (r.frame.label.instances_of(Category.ROBOT) if r.frame.label else []) if i.box]
        gt = np.array([i.box.as_xyxy() for i in truth]).reshape(-1, 4)  # type: ignore[union-attr]
        robots, extra = r.instances.get("robot", Instances.empty()), r.from_tracker.get("robot", np.zeros(0, bool))
        det_iou = iou_matrix(gt, robots.boxes[~extra]).max(axis=1, initial=0.0)
        to_tracker = iou_matrix(gt, robots.boxes[extra])
        trk_iou = to_tracker.max(axis=1, initial=0.0)
        missed = det_iou < params.track_bench.recover_iou
        found = missed & (trk_iou >= params.track_bench.recover_iou)
        robots_seen += len(gt)
        added += int(extra.sum())
        added_right += int((to_tracker.max(axis=0, initial=0.0) >= params.track_bench.recover_iou).sum())
        misses += int(missed.sum())
        recovered += int(found.sum())
        recovered_iou += trk_iou[found].tolist()
    metrics |= {"net.robots": robots_seen, "net.misses_without_tracking": misses,
                "net.misses_with_tracking": misses - recovered,
                "net.recovered_fraction": round(recovered / misses, 5) if misses else 1.0,
                "net.recovered_miou": round(float(np.mean(recovered_iou)), 5) if recovered_iou else 0.0,
                "net.tracker_boxes": added,  # the boxes the tracker added, and the share of them on a robot
                "net.tracker_box_precision": round(added_right / added, 5) if added else 1.0}
    table = []
    fps = params.sim.sequences.fps
    for category, streams in per_category.items():
        offsets = np.cumsum([0, *(len(s.frames) for s in streams)])
        runs: Runs = {}
        for s, gt in enumerate(streams):
            mine = results[offsets[s]:offsets[s + 1]]
            dets = [r.instances.get(category, Instances.empty())[~r.from_tracker.get(category, np.zeros(0, bool))]
                    for r in mine]
            joints = next((d.keypoints.shape[1] for d in dets if d.keypoints is not None and len(d)), 0)
            dets = [d if d.keypoints is not None else d.with_keypoints(np.zeros((len(d), joints, 3))) for d in dets]
            outputs = {"application": [r.instances.get(category, Instances.empty()) for r in mine]}
            outputs |= {name: T.run_tracker(fn, dets, gt.frames, gt.image_size)
                        for name, fn in trackers(params.track, joints, category, fps).items()}
            for name, tracked in outputs.items():
                truth, found, members = runs.setdefault((group_of(gt), name), ([], [], []))
                truth += gt.instances
                found += tracked
                members.append(gt)
        scored, rows = score_runs(runs, category, "net")
        metrics |= scored
        table += rows
    return metrics, table


def run(params_file: Path, root: Path, data: Path | None = None, detector_file: Path | None = None,
        pose_files: list[Path] | None = None, out_dir: Path | None = None) -> dict[str, float]:
    params = load_params(params_file)
    cfg, bench = params.track, params.track_bench
    splits = sequence_splits(data or root / COMPOSITE_DATA)
    if data is None and (root / TRACK_DATA).is_dir():
        splits += sorted(p for p in (root / TRACK_DATA).glob("cross_*") if p.is_dir())
    report = out_dir or report_dir(REPORT, root)
    plots = report / "plots"
    readers = [open_split(p) for p in splits]
    per_category = {c.value: [s for p, r in zip(splits, readers, strict=True) for s in T.ground_truth(r, c, p.name)]
                    for c in (Category.ROBOT, Category.PERSON)}
    detector = detector_file or root / DETECTOR_MODEL / MODEL_FILE
    poses = pose_files or trained_pose_models(root)
    logged = {"sequences": len(splits), "frames": sum(len(r) for r in readers), "detector": str(detector)}
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile, logged, params_file=params_file) as mlf:
        rng = np.random.default_rng(params.run.seed)
        robots = per_category["robot"]
        metrics: dict[str, float] = {"sequences": len(splits), "frames": sum(len(r) for r in readers)}
        metrics |= similarity_part(robots, cfg, bench, rng, plots)
        tsne_part(robots, bench, params.run.seed, plots)
        pred, box_table = prediction_part(robots, cfg, bench, rng, plots)
        metrics |= pred
        mot, gt_table = mot_part(per_category, cfg, bench, rng, params.sim.sequences.fps)
        metrics |= mot | {"bytetrack.lost_frames": T.bytetrack_lost_frames(params.sim.sequences.fps)}
        net_table: list[list[str]] = []
        if detector.is_file() and poses:
            net, net_table = network_part(params, root, splits, detector, poses, per_category)
            metrics |= net
        head = ["category", "sequences", "tracker", "HOTA", "MOTA", "IDF1", "ID switches"]
        text = ["# Tracking benchmark (seq_* and cross_* splits)", "",
                "Predicted boxes on ground truth (thesis table 5.7):", "",
                rows_table(["method", "history", "F1@0.2", "F1@0.5", "F1@0.8", "mIoU"], box_table), "",
                "Trackers on the same corrupted ground truth (jittered boxes, dropped detections, displaced joints):",
                "", rows_table(head, gt_table), "", lifecycles(cfg, params.sim.sequences.fps), ""]
        if net_table:
            missed, left = int(metrics["net.misses_without_tracking"]), int(metrics["net.misses_with_tracking"])
            text += [f"With the trained networks: robots the detector missed {missed}, after the tracker's boxes "
                     f"{left} (recovered mIoU {metrics['net.recovered_miou']:.3f}); of the "
                     f"{int(metrics['net.tracker_boxes'])} boxes the tracker added, "
                     f"{metrics['net.tracker_box_precision']:.3f} lie on a robot (IoU "
                     f"{params.track_bench.recover_iou:g}).", "",
                     rows_table(head, net_table), ""]
        atomic_write_text(report / "report.md", "\n".join(text))
        atomic_write_json(plots / "prediction_error.json", [
            {"k": k, **{n: metrics.get(f"gt.joint_error_px.{n}.k_{k:g}") for n in ("clean", "displaced")}}
            for k in bench.decays])
        write_metrics(mlf, metrics, report / "metrics.json")
        write_headline(report / "headline.json", metrics, HEADLINE)
        mlf.log_artifacts(str(plots), artifact_path="plots")
        mlf.log_artifact(str(report / "report.md"))
    return metrics
