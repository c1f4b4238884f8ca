"""DVC stage `train_detector`: the robot and person detector on data/composite/{train,val} -> models/detector/."""

from __future__ import annotations

from pathlib import Path

from pipeline.params import Params, load_params
from pipeline.paths import (
    BACKBONE_FILE,
    CHECKPOINTS,
    COMPOSITE_DATA,
    DETECTOR_MODEL,
    DETECTOR_REGISTERED,
    MODEL_FILE,
    report_dir,
)
from pipeline.resume import training_fingerprint
from pipeline.stage import log_epoch, write_curve, write_metrics
from pipeline.tracking import log_registered_model, stage_run
from ropose.dataset import open_split
from ropose.detect.config import CLASSES, EXPORT_FIELDS
from ropose.detect.data import DetectionDataset
from ropose.detect.model import backbone_state, load_detector
from ropose.detect.thresholds import finish_detector
from ropose.detect.train import train_detector
from ropose.io import atomic_write_json
from ropose.metrics.boxes import box_report
from ropose.runtime import save_state
from ropose.training import CHECKPOINT_BEST, resumable_settings

STAGE = "train_detector"
VAL_KEYS = ("ap_50", "coco_AP", "f1_0.5", "precision_0.5", "recall_0.5", "miou")


def datasets(params: Params, data_dir: Path) -> tuple[DetectionDataset, DetectionDataset]:
    model_cfg, data_cfg, train_cfg = params.detector_configs()
    train = DetectionDataset([open_split(data_dir / "train")], data_cfg, model_cfg.input_size, True, train_cfg.seed)
    val = DetectionDataset([open_split(data_dir / "val")], data_cfg, model_cfg.input_size, False, train_cfg.seed)
    return train, val


def run(params_file: Path, root: Path, data_dir: Path | None = None, out_dir: Path | None = None,
        resume: bool = True) -> dict[str, float]:
    params = load_params(params_file)
    model_cfg, data_cfg, train_cfg = params.detector_configs()
    data_dir = data_dir or root / COMPOSITE_DATA
    out = out_dir or root / DETECTOR_MODEL
    train_set, val_set = datasets(params, data_dir)
    train_set.preload(params.cache_bytes)
    val_set.preload(params.cache_bytes)
    # the score cuts are set after training, and the test-time views only apply to the export: none of
    # them may make a finished run look like another one
    fingerprint = training_fingerprint(data_dir, model_cfg.model_dump_json(exclude=set(EXPORT_FIELDS)),
                                       data_cfg.model_dump_json(), resumable_settings(train_cfg),
                                       code="ropose.detect.train")
    counts = train_set.instance_counts()
    logged = {"detector": {"model": model_cfg.model_dump(mode="json"), "data": data_cfg.model_dump(mode="json"),
                           "train": train_cfg.model_dump(mode="json")}, "train_frames": len(train_set),
              "val_frames": len(val_set), **{f"train_{k}": v for k, v in counts.items()}}
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile, logged, params_file=params_file) as mlf:
        result = train_detector(model_cfg, train_cfg, train_set, out / CHECKPOINTS, val_set, resume=resume,
                                on_epoch=lambda e: log_epoch(mlf, e), fingerprint=fingerprint)
        # the cuts are tuned at the views the exported model runs at, and for one view alone (a live stream)
        done = finish_detector(out / CHECKPOINTS / CHECKPOINT_BEST, out / MODEL_FILE, val_set, model_cfg,
                               train_cfg.tune_threshold, train_cfg.device, train_cfg.bf16, train_cfg.batch_size)
        print(f"score thresholds {done.thresholds}, one view {done.single_view_thresholds}; val F1@0.5 "
              + ", ".join(f"{k} {f:.3f}" for k, f in done.val_f1.items()))
        model, _ = load_detector(out / MODEL_FILE)
        save_state(out / BACKBONE_FILE, backbone_state(model, done.cfg))
        metrics: dict[str, float] = {"best_epoch": result.best_epoch, "train_frames": len(train_set),
                                     **{f"score_threshold.{k}": v for k, v in done.thresholds.items()},
                                     **{f"score_threshold_single_view.{k}": v
                                        for k, v in done.single_view_thresholds.items()},
                                     **{f"train_{k}": v for k, v in counts.items()},
                                     **{f"skipped_{k}": v for k, v in sorted(train_set.skipped.items())},
                                     "unreadable_frames": len(train_set.unreadable) + len(val_set.unreadable)}
        if result.epochs:
            metrics["train_images_per_second"] = round(result.epochs[-1].images_per_second, 2)
            metrics["final_train_loss"] = round(result.epochs[-1].train_loss, 5)
        for name, fs in done.frames.items():  # the saved model on val, at the thresholds it runs at
            metrics |= {f"val_{name}.{k}": round(v, 5) for k, v in box_report(fs, done.thresholds[name]).items()
                        if k in VAL_KEYS}
        atomic_write_json(out / "card.json", {
            "model": done.cfg.model_dump(mode="json"), "data": data_cfg.model_dump(mode="json"),
            "train": train_cfg.model_dump(mode="json"), "classes": [c.value for c in CLASSES],
            "best_epoch": result.best_epoch, "fingerprint": fingerprint, "epochs": [e.__dict__ for e in result.epochs]})
        # a run into another --out dir (an ablation) must not overwrite the pipeline's DVC metric
        report = report_dir(STAGE, root) if out_dir is None else out
        write_metrics(mlf, metrics, report / "metrics.json")
        write_curve(report / "curve.json", result.epochs)
        import mlflow.pytorch  # noqa: F401  (mlf.pytorch)

        # pickled, not pt2: a detector takes a list of images of any size, which torch.export cannot trace
        log_registered_model(mlf, model, DETECTOR_REGISTERED, out_dir is None, serialization_format="pickle")
    return metrics
