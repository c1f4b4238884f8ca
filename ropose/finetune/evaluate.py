"""Before and after: a detector's boxes on the new domain's held-out part and on the original test split, at
the one pass and the single-view cuts the streaming application (and mining) run at."""

from __future__ import annotations

from pathlib import Path

from ropose.detect.data import DetectionDataset
from ropose.detect.model import load_detector
from ropose.detect.thresholds import class_frames
from ropose.metrics.boxes import box_report
from ropose.runtime import resolve_device

REPORTED = ("ap_50", "coco_AP", "f1_0.2", "f1_0.5", "f1_0.8", "precision_0.5", "recall_0.5", "miou")


def detector_report(model_file: Path, datasets: dict[str, DetectionDataset], device: str, bf16: bool,
                    batch_size: int, cuts_from: Path | None = None) -> dict[str, float]:
    """``{set}.{class}.{metric}`` of one checkpoint on each named dataset, one pass, each class cut at the
    single-view threshold of ``cuts_from`` (default: the checkpoint's own): before and after compare at
    the same cuts."""
    model, cfg = load_detector(model_file)
    cuts_cfg = load_detector(cuts_from)[1] if cuts_from is not None else cfg
    cuts = {c.value: t for c, t in cuts_cfg.single_view().min_scores().items()}
    model = model.to(resolve_device(device))
    out: dict[str, float] = {}
    for name, dataset in datasets.items():
        for category, frames in class_frames(model, dataset, device, bf16, batch_size).items():
            if not any(len(f.gt) for f in frames):
                continue
            report = box_report(frames, cuts[category])
            out |= {f"{name}.{category}.{k}": round(v, 5) for k, v in report.items() if k in REPORTED}
    return out
