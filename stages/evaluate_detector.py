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
from pipeline.paths import COMPOSITE_DATA, DETECTOR_MODEL, MODEL_FILE, report_dir
from pipeline.stage import run_tag, write_headline, write_metrics
from pipeline.tracking import stage_run
from ropose.dataset import open_split
from ropose.detect.config import DetectorConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.model import load_detector
from ropose.detect.predict import inference_views
from ropose.detect.thresholds import class_frames
from ropose.evaluate import plots
from ropose.evaluate.groups import error_kinds, groups_markdown, recall_by_group, robot_groups
from ropose.io import atomic_write_json, atomic_write_text
from ropose.metrics.boxes import IOU_THRESHOLDS, box_report, f1_over_iou, pr_curve
from ropose.runtime import resolve_device

STAGE = "evaluate_detector"


HEADLINE = ("robot.ap_50", "robot.coco_AP", "robot.f1_0.5", "robot.miou", "robot.single_view.f1_0.5",
            "person.ap_50", "person.f1_0.5")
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
    with stage_run(run_tag(STAGE, data, root), root, params.mlflow.experiment, params.run.profile, logged,
                   params_file=params_file) as mlf:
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
        atomic_write_text(report / "robot_groups.md", groups_markdown(groups, errors))
        write_metrics(mlf, metrics, report / "metrics.json")
        write_headline(report / "headline.json", metrics, HEADLINE)
        mlf.log_artifacts(str(out), artifact_path="plots")
        mlf.log_artifact(str(report / "robot_groups.md"))
    return metrics
