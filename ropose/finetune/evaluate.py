"""Before and after: a detector's boxes on the new domain's held-out part and on the original test split, at
the one pass and the single-view cuts the streaming application (and mining) run at."""

from __future__ import annotations

from pathlib import Path

from ropose.detect.config import DetectorConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.model import load_detector
from ropose.detect.thresholds import class_frames
from ropose.metrics.boxes import box_report
from ropose.runtime import resolve_device

REPORTED = ("ap_50", "coco_AP", "f1_0.2", "f1_0.5", "f1_0.8", "precision_0.5", "recall_0.5", "miou")


def single_view_cuts(cfg: DetectorConfig) -> dict[str, float]:
    """Each class's score cut at one pass (what the streaming application runs at)."""
    return {c.value: t for c, t in cfg.single_view().min_scores().items()}


def detector_report(model_file: Path, datasets: dict[str, DetectionDataset], device: str, bf16: bool,
                    batch_size: int, cuts: dict[str, float] | None = None) -> dict[str, float]:
    """``{set}.{class}.{metric}`` of one checkpoint on each named dataset, one pass, each class cut at
    ``cuts`` (default: the checkpoint's own single-view cuts): before and after compare at the parent's."""
    model, cfg = load_detector(model_file)
    cuts = cuts or single_view_cuts(cfg)
    model = model.to(resolve_device(device))
    out: dict[str, float] = {}
    for name, dataset in datasets.items():
        for category, frames in class_frames(model, dataset, device, bf16, batch_size).items():
            if not any(len(f.gt) for f in frames):
                continue
            report = box_report(frames, cuts[category])
            out |= {f"{name}.{category}.{k}": round(v, 5) for k, v in report.items() if k in REPORTED}
    return out
