"""DVC stage `calibrate`: the camera's pose from robot keypoints, measured on the seq_* splits (thesis 3.4).

For each static-camera sequence: ground-truth pixels plus Gaussian noise, (where the pipeline has trained
them) the detector's most confident robot through the pose network, and an AprilTag painted onto the flange
of the same frames, over 1..100 frames; and all of it again through a distorting lens. Translation, rotation
and reprojection errors against the true camera, with their plots.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from pipeline.params import load_params
from pipeline.paths import COMPOSITE_DATA, DETECTOR_MODEL, MODEL_FILE, POSE_MODEL, report_dir
from pipeline.stage import write_headline, write_metrics
from pipeline.tracking import stage_run
from ropose.calib import plots as calib_plots
from ropose.calib.camera import network_finder
from ropose.calib.config import CalibrateConfig
from ropose.calib.evaluate import (
    CalibrationSequence,
    Finder,
    detection_rate,
    distorted_sequence,
    errors_over_frames,
    fixed_source,
    ground_truth_source,
    network_keypoints,
    sequences,
    tag_sequence,
    view_keypoints,
)
from ropose.calib.kinematics import ForwardKinematics
from ropose.calib.lens import Lens
from ropose.calib.tag import TagDetector, TagPainter
from ropose.dataset import open_split
from ropose.dataset.frame import SplitReader
from ropose.detect.predict import Detector
from ropose.draw import contact_sheet
from ropose.errors import DataError
from ropose.evaluate.tables import rows_table
from ropose.io import atomic_write_json, atomic_write_text, write_png
from ropose.pose.predict import PoseEstimator

STAGE = "calibrate"
HEADLINE_SOURCES = ("gt_1px", "network", "tag", "lens_gt_1px", "lens_network", "lens_tag")
Curves = dict[str, dict[int, dict[str, float]]]
THESIS_SELECTION = {"max_points": 50, "min_spacing_m": 0.05}  # its curves: the sources' names + "_n50_5cm"
HEADLINE_KEYS = ("translation_mm", "base_translation_mm", "rotation_deg", "reprojection_px", "pair_translation_mm")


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
    if not flat:
        raise DataError(folder, "no seq_* frame has a robot labelled with its joint positions (the 3D points a "
                        "calibration needs)")
    detector = detector_file or root / DETECTOR_MODEL / MODEL_FILE
    pose = pose_file or root / POSE_MODEL / MODEL_FILE
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile,
                   {"calibrate": cfg.model_dump(mode="json"), "sequences": len(flat)}, params_file=params_file) as mlf:
        curves: Curves = {}
        for noise in cfg.noise_px:
            curves[f"gt_{noise:g}px"] = errors_over_frames(flat, ground_truth_source(noise), cfg, params.run.seed,
                                                          f"gt_{noise:g}px")
        thesis = cfg.model_copy(update={"pnp": pnp.model_copy(update=THESIS_SELECTION)})
        curves["gt_1px_n50_5cm"] = errors_over_frames(flat, ground_truth_source(1.0), thesis, params.run.seed,
                                                      "gt_1px_n50_5cm")
        find: Finder | None = None
        if detector.is_file() and pose.is_file():
            det = Detector.load(detector, params.run.device, single_view=True)
            est = PoseEstimator.load(pose, params.run.device)
            find = network_finder(det, est, est.card.decode.threshold)
            table = {s.name: network_keypoints(readers[s.name.split("/")[0]], s, find, est.card.decode.threshold)
                     for s in flat}
            curves["network"] = errors_over_frames(flat, fixed_source(table), cfg, params.run.seed, "network")
            curves["network_n50_5cm"] = errors_over_frames(flat, fixed_source(table), thesis, params.run.seed,
                                                           "network_n50_5cm")
        metrics: dict[str, float] = {"sequences": len(flat), "frames": sum(len(s.points) for s in flat)}
        view_curves, rates, examples = _views(readers, flat, cfg, find, params.run.seed)
        curves |= view_curves
        metrics |= rates
        write_png(report / "views.png", contact_sheet(examples, cols=4, tile_width=320))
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
        rows = [[s, n, f"{m['translation_mm']:.1f}", f"{m['base_translation_mm']:.1f}", f"{m['rotation_deg']:.3f}",
                 f"{m['reprojection_px']:.2f}",
                 f"{m['failed']:.2f}", f"{m.get('pair_translation_mm', float('nan')):.1f}",
                 f"{m.get('pair_rotation_deg', float('nan')):.3f}"]
                for s, by_n in curves.items() for n, m in by_n.items()]
        table = rows_table(["source", "frames", "camera centre mm", "base in camera mm", "rotation deg",
                            "reprojection px", "failed",
                            "camera-to-camera mm", "camera-to-camera deg"], rows)
        title = "# Calibration from robot keypoints (seq_* splits)\n\n"
        atomic_write_text(report / "report.md", title + table + "\n")
        write_metrics(mlf, metrics, report / "metrics.json")
        most = max((n for n in cfg.frames if all(len(s.points) >= n for s in flat)), default=0)  # every sequence has
        write_headline(report / "headline.json", metrics, tuple(f"{s}.frames_{most}.{k}" for s in HEADLINE_SOURCES
                                                                for k in HEADLINE_KEYS))
        mlf.log_artifacts(str(plots), artifact_path="plots")
        mlf.log_artifact(str(report / "views.png"))
    return metrics


def _views(readers: dict[str, SplitReader], flat: list[CalibrationSequence], cfg: CalibrateConfig,
           find: Finder | None, seed: int) -> tuple[Curves, dict[str, float], list]:
    """The tag painted onto the same frames, and every frame through `calibrate.distortion`'s lens: their error
    curves (`tag`, `lens_gt_1px`, `lens_gt_1px_as_pinhole`: the same pixels solved without the coefficients,
    `lens_tag`, `lens_network`), the tag's detection rates, and a few frames to look at."""
    robot = readers[flat[0].name.split("/")[0]].metadata.robot_type
    fk, painter, detector = ForwardKinematics(robot), TagPainter(robot, cfg.tag), TagDetector(cfg.tag)
    tags, lensed, tables, examples = [], [], {}, []
    try:
        for s in flat:
            lens = Lens(s.intrinsics, cfg.distortion.coefficients)
            keep = np.linspace(0, len(s.frames) - 1, 2).round().astype(int).tolist() if len(examples) < 8 else []
            views = view_keypoints(readers[s.name.split("/")[0]], s, painter, detector, lens, find, keep)
            examples += views.examples
            for source, kps in views.keypoints.items():
                tables.setdefault(source, {})[s.name] = kps
            tags.append(tag_sequence(s, fk, cfg.tag))
            lensed.append((lens, distorted_sequence(s, lens), distorted_sequence(tags[-1], lens)))
    finally:
        painter.close()
    as_pinhole = [replace(d, intrinsics=lens.pinhole) for lens, d, _ in lensed]
    curves = {"tag": errors_over_frames(tags, fixed_source(tables["tag"]), cfg, seed),
              "lens_gt_1px": errors_over_frames([d for _, d, _ in lensed], ground_truth_source(1.0), cfg, seed),
              "lens_gt_1px_as_pinhole": errors_over_frames(as_pinhole, ground_truth_source(1.0), cfg, seed),
              "lens_tag": errors_over_frames([t for _, _, t in lensed], fixed_source(tables["lens_tag"]), cfg, seed)}
    if "lens_network" in tables:
        curves["lens_network"] = errors_over_frames([d for _, d, _ in lensed], fixed_source(tables["lens_network"]),
                                                    cfg, seed)
    rates = {f"{source}.detected": round(detection_rate([k for kps in tables[source].values() for k in kps]), 5)
             for source in ("tag", "lens_tag")}
    return curves, rates, examples
