"""DVC stage `calibrate`: the camera's pose from robot keypoints, measured on the seq_* splits (thesis 3.4).

For each static-camera sequence: ground-truth pixels plus Gaussian noise, and (where the pipeline has
trained them) the detector's most confident robot through the pose network, over 1..100 frames;
translation, rotation and reprojection errors against the true camera, with their plot.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.params import load_params
from pipeline.paths import COMPOSITE_DATA, DETECTOR_MODEL, MODEL_FILE, POSE_MODEL, report_dir
from pipeline.stage import write_headline, write_metrics
from pipeline.tracking import stage_run
from ropose.calib import plots as calib_plots
from ropose.calib.camera import network_finder
from ropose.calib.evaluate import (
    errors_over_frames,
    fixed_source,
    ground_truth_source,
    network_keypoints,
    sequences,
)
from ropose.dataset import open_split
from ropose.detect.predict import Detector
from ropose.errors import DataError
from ropose.evaluate.tables import rows_table
from ropose.io import atomic_write_json, atomic_write_text
from ropose.pose.predict import PoseEstimator

STAGE = "calibrate"
HEADLINE_SOURCES = ("gt_1px", "network")
HEADLINE_KEYS = ("translation_mm", "rotation_deg", "reprojection_px", "pair_translation_mm")


def run(params_file: Path, root: Path, data: Path | None = None, detector_file: Path | None = None,
        pose_file: Path | None = None, out_dir: Path | None = None) -> dict[str, float]:
    params = load_params(params_file)
    pnp = params.calibrate.pnp.model_copy(update={"seed": params.run.seed})
    cfg = params.calibrate.model_copy(update={"pnp": pnp})
    folder = data or root / COMPOSITE_DATA
    splits = sorted(p for p in folder.glob("seq_*") if p.is_dir())
    if not splits:
        raise DataError(folder, "no seq_* splits with a static camera to calibrate")
    report = out_dir or report_dir(STAGE, root)
    readers = {p.name: open_split(p) for p in splits}
    seqs = {name: sequences(r, name) for name, r in readers.items()}
    flat = [s for group in seqs.values() for s in group]
    detector = detector_file or root / DETECTOR_MODEL / MODEL_FILE
    pose = pose_file or root / POSE_MODEL / MODEL_FILE
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile,
                   {"calibrate": cfg.model_dump(mode="json"), "sequences": len(flat)}, params_file=params_file) as mlf:
        curves: dict[str, dict[int, dict[str, float]]] = {}
        for noise in cfg.noise_px:
            curves[f"gt_{noise:g}px"] = errors_over_frames(flat, ground_truth_source(noise), cfg, params.run.seed)
        if detector.is_file() and pose.is_file():
            det = Detector.load(detector, params.run.device, single_view=True)
            est = PoseEstimator.load(pose, params.run.device)
            find = network_finder(det, est, est.card.decode.threshold)
            table = {s.name: network_keypoints(readers[s.name.split("/")[0]], s, find, est.card.decode.threshold)
                     for s in flat}
            curves["network"] = errors_over_frames(flat, fixed_source(table), cfg, params.run.seed)
        metrics: dict[str, float] = {"sequences": len(flat), "frames": sum(len(s.points) for s in flat)}
        for source, by_n in curves.items():
            for n, m in by_n.items():
                metrics |= {f"{source}.frames_{n}.{k}": round(v, 5) for k, v in m.items()}
                if m["reprojection_px"] > cfg.flag_rmse_px:
                    metrics[f"{source}.frames_{n}.flagged"] = 1
        plots = report / "plots"
        for key, unit in (("translation_mm", "mm"), ("rotation_deg", "deg")):
            series = {s: np.array([by_n[n][key] for n in sorted(by_n)]) for s, by_n in curves.items() if by_n}
            frames = np.array(sorted(next(iter(curves.values()))))
            calib_plots.error_over_frames(frames, series, plots / f"{key}.png",
                                          f"camera {key.split('_')[0]} error ({unit}), median over sequences")
        atomic_write_json(plots / "translation_mm.json", [
            {"frames": n, **{s: by_n.get(n, {}).get("translation_mm") for s, by_n in curves.items()}}
            for n in cfg.frames])
        rows = [[s, n, f"{m['translation_mm']:.1f}", f"{m['rotation_deg']:.3f}", f"{m['reprojection_px']:.2f}",
                 f"{m['failed']:.2f}", f"{m.get('pair_translation_mm', float('nan')):.1f}",
                 f"{m.get('pair_rotation_deg', float('nan')):.3f}"]
                for s, by_n in curves.items() for n, m in by_n.items()]
        table = rows_table(["source", "frames", "translation mm", "rotation deg", "reprojection px", "failed",
                            "camera-to-camera mm", "camera-to-camera deg"], rows)
        title = "# Calibration from robot keypoints (seq_* splits)\n\n"
        atomic_write_text(report / "report.md", title + table + "\n")
        write_metrics(mlf, metrics, report / "metrics.json")
        most = max((n for by_n in curves.values() for n in by_n), default=0)  # the most frames every sequence has
        write_headline(report / "headline.json", metrics, tuple(f"{s}.frames_{most}.{k}" for s in HEADLINE_SOURCES
                                                                for k in HEADLINE_KEYS))
        mlf.log_artifacts(str(plots), artifact_path="plots")
    return metrics
