"""Per-class score cuts chosen on validation data, and the exported model that runs at them.

Training picks the best epoch; this module measures that model's PR curve on val, cuts each class
where its F1@0.5 peaks, and writes the checkpoint users load (train_detector, and the finetune).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from torch import nn

from ropose.detect.config import CLASSES, TEST_TIME_FIELDS, DetectorConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.model import load_detector, load_detector_state, score_threshold
from ropose.detect.predict import LOWEST_SCORE, View, detect_dataset, inference_views
from ropose.metrics.boxes import FrameBoxes, best_f1_threshold, box_report
from ropose.runtime import resolve_device, save_state


def class_frames(model: nn.Module, dataset: DetectionDataset, device: str = "auto", bf16: bool = True,
                 batch_size: int = 8, views: Sequence[View] | None = None) -> dict[str, list[FrameBoxes]]:
    """Per class, every frame's ground truth and detections down to LOWEST_SCORE (each view's; fused
    given test-time ``views``)."""
    with score_threshold(model, LOWEST_SCORE):
        detections = detect_dataset(model, dataset, resolve_device(device), bf16, batch_size, views=views)
    return {category.value: [FrameBoxes.of(boxes[labels == c], dets, category)
                             for (boxes, labels), dets in zip(dataset.targets, detections, strict=True)]
            for c, category in enumerate(CLASSES, start=1)}


def evaluate_boxes(model: nn.Module, dataset: DetectionDataset, threshold: float, device: str = "auto",
                   bf16: bool = True, batch_size: int = 8) -> dict[str, float]:
    """Per class, `box_report` of the model on an unaugmented dataset (keys like robot.f1_0.5); AP
    from every detection down to LOWEST_SCORE, F1 and mIoU at ``threshold``."""
    return {f"{name}.{k}": v for name, frames in class_frames(model, dataset, device, bf16, batch_size).items()
            for k, v in box_report(frames, threshold).items()}


def tuned_thresholds(frames: dict[str, list[FrameBoxes]]) -> dict[str, tuple[float, float]]:
    """Per class, (score cut, its F1@0.5): the cut maximising F1@0.5 on these (val) frames."""
    out = {}
    for name, fs in frames.items():
        cut, f1 = best_f1_threshold(fs, 0.5)
        out[name] = (max(LOWEST_SCORE, math.floor(cut * 1e4) / 1e4), f1)  # floored: the cut keeps its own box
    return out


def export_detector(best: Path, target: Path, thresholds: dict[str, float], test_time: DetectorConfig | None = None,
                    single_view: dict[str, float] | None = None) -> DetectorConfig:
    """Write the ``best`` checkpoint, without optimiser state, as ``target`` with the class score
    thresholds it will run at, tuned at the test-time views of ``test_time`` (default: the
    checkpoint's own), and the ``single_view`` ones; returns the exported model's config."""
    state = load_detector_state(best)
    state["optimizer"] = None
    views = {} if test_time is None else test_time.model_dump(mode="json", include=set(TEST_TIME_FIELDS))
    lowest = min([*thresholds.values(), *(single_view or {}).values()])  # the model's own cut keeps both sets' boxes
    state["model_config"] = {**state["model_config"], **views, "score_threshold": lowest,
                                "class_thresholds": thresholds, "single_view_thresholds": single_view or {}}
    cfg = DetectorConfig.model_validate(state["model_config"])
    save_state(target, state)
    return cfg


@dataclass(frozen=True)
class FinishedDetector:
    """The exported model's config, the cuts it runs at (at its test-time views, and for one view alone),
    each cut's val F1@0.5, and the val frames at the views (for the stage's val metrics)."""

    cfg: DetectorConfig
    thresholds: dict[str, float]
    single_view_thresholds: dict[str, float]
    val_f1: dict[str, float]
    frames: dict[str, list[FrameBoxes]]


def finish_detector(best: Path, target: Path, val_set: DetectionDataset, model_cfg: DetectorConfig, tune: bool,
                    device: str = "auto", bf16: bool = True, batch_size: int = 8) -> FinishedDetector:
    """After training: the ``best`` checkpoint measured on val at ``model_cfg``'s test-time views, each class cut
    where its F1@0.5 peaks there (and for one view alone, for a live stream) when ``tune``, else at the model's
    own cuts; written as ``target`` (`export_detector`)."""
    model = load_detector(best)[0]
    frames = class_frames(model, val_set, device, bf16, batch_size, inference_views(model_cfg))
    thresholds = {c.value: t for c, t in model_cfg.min_scores().items()}
    single: dict[str, float] = {}
    val_f1: dict[str, float] = {}
    if tune:
        tuned = tuned_thresholds(frames)
        thresholds = {name: cut for name, (cut, _) in tuned.items()}
        val_f1 = {name: f1 for name, (_, f1) in tuned.items()}
        if model_cfg.has_test_views:
            one = tuned_thresholds(class_frames(model, val_set, device, bf16, batch_size))
            single = {name: cut for name, (cut, _) in one.items()}
            val_f1 |= {f"{name}.single_view": f1 for name, (_, f1) in one.items()}
    cfg = export_detector(best, target, thresholds, model_cfg, single)
    return FinishedDetector(cfg, thresholds, single, val_f1, frames)
