"""DVC stage `train_detector`: the robot and person detector on data/composite/{train,val} -> models/detector/."""

from __future__ import annotations

import math
from pathlib import Path

from torch import nn

from pipeline.params import Params, load_params
from pipeline.paths import COMPOSITE_DATA, DETECTOR_MODEL, report_dir
from pipeline.tracking import stage_run
from ropose.dataset import open_split
from ropose.detect.data import DetectionDataset
from ropose.detect.model import CLASSES, score_threshold
from ropose.detect.predict import detect_dataset
from ropose.detect.train import CHECKPOINT_BEST, DetectEpoch, load_detector, load_detector_state, train_detector
from ropose.evaluate.boxes import FrameBoxes, best_f1_threshold, box_report
from ropose.fingerprint import combine
from ropose.io import atomic_write_json
from ropose.runtime import resolve_device, save_state

STAGE = "train_detector"
MODEL_FILE = "model.pt"
REGISTERED_NAME = "ropose-detector"
SCORE_KEY = "robot.ap_50"
LOWEST_SCORE = 0.01


def datasets(params: Params, data_dir: Path) -> tuple[DetectionDataset, DetectionDataset]:
    model_cfg, data_cfg, train_cfg = params.detector_configs()
    train = DetectionDataset([open_split(data_dir / "train")], data_cfg, model_cfg.input_size, True, train_cfg.seed)
    val = DetectionDataset([open_split(data_dir / "val")], data_cfg, model_cfg.input_size, False, train_cfg.seed)
    return train, val


def class_frames(model: nn.Module, dataset: DetectionDataset, device: str = "auto", bf16: bool = True,
                 batch_size: int = 8) -> dict[str, list[FrameBoxes]]:
    """Per class, every frame's ground truth and detections down to score 0.01 (the PR curve needs them)."""
    with score_threshold(model, LOWEST_SCORE):
        detections = detect_dataset(model, dataset, resolve_device(device), bf16, batch_size)
    return {category.value: [FrameBoxes.of(boxes[labels == c], dets, category)
                             for (boxes, labels), dets in zip(dataset.targets, detections, strict=True)]
            for c, category in enumerate(CLASSES, start=1)}


def evaluate_boxes(model: nn.Module, dataset: DetectionDataset, threshold: float, device: str = "auto",
                   bf16: bool = True, batch_size: int = 8) -> dict[str, float]:
    """Per class, `box_report` of the model on an unaugmented dataset (keys like robot.f1_0.5); AP
    from every detection down to score 0.01, F1 and mIoU at ``threshold``."""
    return {f"{name}.{k}": v for name, frames in class_frames(model, dataset, device, bf16, batch_size).items()
            for k, v in box_report(frames, threshold).items()}


def tuned_thresholds(frames: dict[str, list[FrameBoxes]]) -> dict[str, float]:
    """Per class, the score cut maximising F1@0.5 on val: chosen there, the test split never sees it."""
    out = {}
    for name, fs in frames.items():
        cut, f1 = best_f1_threshold(fs, 0.5)
        out[name] = max(LOWEST_SCORE, math.floor(cut * 1e4) / 1e4)  # floored: the cut keeps its own detection
        print(f"{name}: score threshold {out[name]:.4f}, F1@0.5 {f1:.3f} on val", flush=True)
    return out


def write_model(best: Path, target: Path, thresholds: dict[str, float]) -> None:
    """The best checkpoint, without optimiser state, with the class score thresholds it will run at."""
    state = load_detector_state(best)
    state["detector_config"] = {**state["detector_config"], "score_threshold": min(thresholds.values()),
                                "class_thresholds": thresholds}
    save_state(target, state)


def _data_fingerprint(data_dir: Path) -> str:
    return combine(*(open_split(data_dir / s).metadata.config_hash or "" for s in ("train", "val")))


def run(params_file: Path, root: Path, data_dir: Path | None = None, out_dir: Path | None = None,
        resume: bool = True) -> dict[str, float]:
    params = load_params(params_file)
    model_cfg, data_cfg, train_cfg = params.detector_configs()
    data_dir = data_dir or root / COMPOSITE_DATA
    out = out_dir or root / DETECTOR_MODEL
    train_set, val_set = datasets(params, data_dir)
    train_set.preload(params.cache_bytes)
    val_set.preload(params.cache_bytes)
    # class_thresholds are set after training: they must not make a finished run look like another one
    fingerprint = combine(model_cfg.model_dump_json(exclude={"class_thresholds"}), data_cfg.model_dump_json(),
                          train_cfg.model_dump_json(exclude={"epochs", "workers", "tune_threshold"}),
                          _data_fingerprint(data_dir))
    counts = train_set.instance_counts()
    logged = {"detector": params.detector.model_dump(mode="json"), "train_frames": len(train_set),
              "val_frames": len(val_set), **{f"train_{k}": v for k, v in counts.items()}}
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile, logged) as mlf:

        def validate(model: nn.Module) -> dict[str, float]:
            return evaluate_boxes(model, val_set, model_cfg.score_threshold, train_cfg.device, train_cfg.bf16,
                                  train_cfg.batch_size)

        def on_epoch(e: DetectEpoch) -> None:
            print(f"epoch {e.epoch}: loss {e.train_loss:.4f} val robot AP50 {e.val['robot.ap_50']:.3f} "
                  f"F1@0.5 {e.val['robot.f1_0.5']:.3f} person AP50 {e.val['person.ap_50']:.3f} "
                  f"({e.images_per_second:.1f} img/s)", flush=True)
            mlf.log_metrics({"train_loss": e.train_loss, "lr": e.lr, "images_per_second": e.images_per_second,
                             **{f"train_{k}": v for k, v in e.losses.items()},
                             **{f"val_{k}": v for k, v in e.val.items() if "." in k}}, step=e.epoch)

        result = train_detector(model_cfg, train_cfg, train_set, out / "checkpoints", validate, SCORE_KEY,
                                resume=resume, on_epoch=on_epoch, fingerprint=fingerprint)
        model, _ = load_detector(out / "checkpoints" / CHECKPOINT_BEST)
        frames = class_frames(model, val_set, train_cfg.device, train_cfg.bf16, train_cfg.batch_size)
        thresholds = tuned_thresholds(frames) if train_cfg.tune_threshold else {
            c.value: t for c, t in model_cfg.min_scores().items()}
        write_model(out / "checkpoints" / CHECKPOINT_BEST, out / MODEL_FILE, thresholds)
        model, model_cfg = load_detector(out / MODEL_FILE)
        metrics: dict[str, float] = {"best_epoch": result.best_epoch, "train_frames": len(train_set),
                                     **{f"score_threshold.{k}": v for k, v in thresholds.items()},
                                     **{f"train_{k}": v for k, v in counts.items()},
                                     **{f"skipped_{k}": v for k, v in sorted(train_set.skipped.items())}}
        if result.epochs:
            metrics["train_images_per_second"] = round(result.epochs[-1].images_per_second, 2)
            metrics["final_train_loss"] = round(result.epochs[-1].train_loss, 5)
        for name, fs in frames.items():  # the saved model on val, at the thresholds it runs at
            metrics |= {f"val_{name}.{k}": round(v, 5) for k, v in box_report(fs, thresholds[name]).items()
                        if k in ("ap_50", "coco_AP", "f1_0.5", "precision_0.5", "recall_0.5", "miou")}
        card = {"model": model_cfg.model_dump(mode="json"), "data": data_cfg.model_dump(mode="json"),
                "train": train_cfg.model_dump(mode="json"), "classes": [c.value for c in CLASSES],
                "best_epoch": result.best_epoch, "fingerprint": fingerprint,
                "epochs": [e.__dict__ for e in result.epochs]}
        atomic_write_json(out / "card.json", card)
        atomic_write_json(report_dir(STAGE, root) / "metrics.json", metrics)
        mlf.log_metrics({k: float(v) for k, v in metrics.items()})
        import mlflow.pytorch

        # pickled, not pt2: a detector takes a list of images of any size, which torch.export cannot trace
        mlflow.pytorch.log_model(model, name="model", registered_model_name=REGISTERED_NAME,
                                 serialization_format="pickle")
    return metrics
