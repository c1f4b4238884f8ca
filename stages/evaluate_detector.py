"""DVC stage `evaluate_detector`: the detector on the held-out test split.

Per class: COCO AP (pycocotools), AP as the area under the PR curve at IoU 0.5, precision / recall /
F1 at IoU 0.2, 0.5, 0.8 at each class's score threshold (tuned on val), mIoU with misses at 0; PR curves and
F1 over IoU. `ropose evaluate-detector --data DIR --model FILE` runs it on any dataset folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from torch import nn

from pipeline.params import load_params
from pipeline.paths import COMPOSITE_DATA, DETECTOR_MODEL, report_dir
from pipeline.tracking import stage_run
from ropose.dataset import open_split
from ropose.detect.data import DetectionDataset, frame_boxes
from ropose.detect.model import DetectorConfig
from ropose.detect.predict import inference_views
from ropose.detect.thresholds import class_frames
from ropose.detect.train import load_detector
from ropose.evaluate import plots
from ropose.evaluate.boxes import IOU_THRESHOLDS, box_report, f1_over_iou, pr_curve
from ropose.evaluate.groups import error_kinds, recall_by_group
from ropose.io import atomic_write_json, atomic_write_text
from ropose.runtime import resolve_device
from ropose.structures import Category, Visibility
from stages.train_detector import MODEL_FILE

STAGE = "evaluate_detector"


SINGLE_VIEW_KEYS = ("ap_50", "coco_AP", "f1_0.5", "precision_0.5", "recall_0.5")


def single_view_metrics(model: nn.Module, cfg: DetectorConfig, dataset: DetectionDataset, device: str, bf16: bool,
                        batch_size: int) -> dict[str, float]:
    cuts = {c.value: t for c, t in cfg.single_view().min_scores().items()}
    frames = class_frames(model, dataset, device, bf16, batch_size)
    return {f"{name}.single_view.{k}": round(v, 5) for name, fs in frames.items()
            for k, v in box_report(fs, cuts[name]).items() if k in SINGLE_VIEW_KEYS}


def run(params_file: Path, root: Path, data: Path | None = None, model_file: Path | None = None,
        out_dir: Path | None = None) -> dict[str, float]:
    params = load_params(params_file)
    _, data_cfg, train_cfg = params.detector_configs()
    test_dir = data or root / COMPOSITE_DATA / "test"
    report = out_dir or report_dir(STAGE, root)
    model_file = model_file or root / DETECTOR_MODEL / MODEL_FILE
    model, cfg = load_detector(model_file)
    thresholds = {c.value: t for c, t in cfg.min_scores().items()}  # what it runs at (tuned on val)
    dataset = DetectionDataset([open_split(test_dir)], data_cfg, cfg.input_size, train=False, seed=0)
    logged = {"data": str(test_dir), "test_frames": len(dataset),
              **{f"score_threshold.{k}": v for k, v in thresholds.items()}}
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile, logged) as mlf:
        model = model.to(resolve_device(train_cfg.device))
        views = inference_views(cfg)
        frames = class_frames(model, dataset, train_cfg.device, train_cfg.bf16, train_cfg.batch_size, views)
        metrics: dict[str, float] = {"test_frames": len(dataset), "test_views": len(views),
                                     **{f"skipped_{k}": v for k, v in sorted(dataset.skipped.items())}}
        if cfg.has_test_views:  # what one pass alone gives, at its own val-tuned cuts
            metrics |= single_view_metrics(model, cfg, dataset, train_cfg.device, train_cfg.bf16, train_cfg.batch_size)
        curves, f1_series = {}, {}
        out = report / "plots"
        for name, fs in frames.items():
            metrics |= {f"{name}.{k}": round(v, 5) for k, v in box_report(fs, thresholds[name]).items()}
            precision, recall, _, ap = pr_curve(fs, 0.5)
            curves[name] = (precision, recall, ap)
            iou, p, r, f1 = f1_over_iou(fs, thresholds[name])
            f1_series |= {f"{name} F1": f1, f"{name} precision": p, f"{name} recall": r}
            # one file per class: `dvc plots show` draws one series per file
            atomic_write_json(out / f"f1_over_iou_{name}.json",
                              [{"iou": float(t), "precision": float(a), "recall": float(b), "f1": float(c)}
                               for t, a, b, c in zip(iou, p, r, f1, strict=True)])
        plots.pr_curves(curves, out / "pr_curves.png", "precision-recall at IoU 0.5 (test)")
        plots.over_iou(np.array(IOU_THRESHOLDS), f1_series, out / "f1_over_iou.png",
                       "at each class's score threshold (test)")
        masks = robot_groups(dataset, data_cfg.min_box_side)
        # recall at IoU 0.2 beside 0.5: a miss at both is no box at all, a miss at 0.5 only a loose box
        groups = recall_by_group(frames["robot"], masks, thresholds["robot"], iou_thresholds=(0.5, 0.2))
        for name, g in groups.items():
            metrics |= {f"robot.groups.{name}.instances": g.instances,
                        f"robot.groups.{name}.recall": round(g.recall[0.5], 5),
                        f"robot.groups.{name}.recall_0.2": round(g.recall[0.2], 5)}
        errors = error_kinds(frames["robot"], frames["person"], thresholds["robot"])
        metrics |= {f"robot.errors.{k}": v for k, v in errors.items()}
        atomic_write_text(report / "robot_groups.md", "# Robot recall by kind of ground truth (test, at the "
                          "model's robot cut)\n\n| group | instances | recall@0.5 | recall@0.2 |\n|---|---|---|---|\n"
                          + "".join(f"| {k} | {g.instances} | {g.recall[0.5]:.4f} | {g.recall[0.2]:.4f} |\n"
                                    for k, g in groups.items())
                          + "\n## Robot false positives and misses at IoU 0.5, by kind (`ropose.evaluate.groups."
                          "error_kinds`)\n\n| kind | count |\n|---|---|\n"
                          + "".join(f"| {k} | {v} |\n" for k, v in errors.items()))
        atomic_write_json(report / "metrics.json", metrics)
        mlf.log_metrics({k: float(v) for k, v in metrics.items() if np.isfinite(v)})
        mlf.log_artifacts(str(out), artifact_path="plots")
        mlf.log_artifact(str(report / "robot_groups.md"))
    return metrics


def robot_groups(dataset: DetectionDataset, min_box_side: float) -> dict[str, list[np.ndarray]]:
    """Masks over each frame's robot ground truth (in `DetectionDataset.targets` order): robots of the
    simulation or pasted by composite (named in the frame's clutter provenance), pasted in front of it or behind,
    alone in the frame or not, cut by the image border or not, by how many joints show (occluded or
    outside the image count as hidden), and quartiles of box area."""
    attrs = []  # per frame: (pasted, crowded, border, area, in front, hidden joints) per robot box
    for (r, camera, index), (w, h) in zip(dataset.keys, dataset.sizes, strict=True):
        label = dataset.readers[r].frame(camera, index).label
        front = {c.get("instance_id"): bool(c.get("front")) for c in label.provenance.get("clutter", [])}  # pasted
        kept = [i for i in label.instances if i.category == Category.ROBOT
                and len(frame_boxes([i], w, h, min_box_side)[0]) == 1]  # the boxes the dataset kept
        rows = []
        for inst in kept:
            b = inst.box.clip(w, h)  # type: ignore[union-attr]  (kept boxes exist)
            rows.append((inst.instance_id in front, len(kept) > 1,
                         b.x0 <= 1 or b.y0 <= 1 or b.x1 >= w - 1 or b.y1 >= h - 1, b.area,
                         front.get(inst.instance_id, False),
                         sum(k.visibility != Visibility.VISIBLE for k in inst.keypoints)))
        attrs.append(np.array(rows, dtype=np.float64).reshape(-1, 6))
    areas = np.concatenate([a[:, 3] for a in attrs]) if attrs else np.zeros(0)
    edges = np.quantile(areas, [0.25, 0.5, 0.75]) if len(areas) else np.zeros(3)
    out: dict[str, list[np.ndarray]] = {
        "simulated": [a[:, 0] == 0 for a in attrs], "pasted": [a[:, 0] == 1 for a in attrs],
        "pasted_in_front": [(a[:, 0] == 1) & (a[:, 4] == 1) for a in attrs],
        "pasted_behind": [(a[:, 0] == 1) & (a[:, 4] == 0) for a in attrs],
        "alone": [a[:, 1] == 0 for a in attrs], "with_other_robots": [a[:, 1] == 1 for a in attrs],
        "inside_image": [a[:, 2] == 0 for a in attrs], "cut_by_border": [a[:, 2] == 1 for a in attrs]}
    for name, lo, hi in (("joints_hidden_0", 0, 0), ("joints_hidden_1_2", 1, 2), ("joints_hidden_3_plus", 3, 99)):
        out[name] = [(a[:, 5] >= lo) & (a[:, 5] <= hi) for a in attrs]
    for q, (lo, hi) in enumerate(zip([-np.inf, *edges], [*edges, np.inf], strict=True)):
        out[f"area_q{q + 1}"] = [(a[:, 3] > lo) & (a[:, 3] <= hi) for a in attrs]
    return out
