"""DVC stage `train_detector`: the robot and person detector on data/composite/{train,val} -> models/detector/."""

from __future__ import annotations

from pathlib import Path

from torch import nn

from pipeline.params import Params, load_params
from pipeline.paths import COMPOSITE_DATA, DETECTOR_MODEL, report_dir
from pipeline.resume import training_fingerprint
from pipeline.tracking import log_registered_model, stage_run
from ropose.dataset import open_split
from ropose.detect.data import DetectionDataset
from ropose.detect.model import CLASSES, EXPORT_FIELDS, backbone_state
from ropose.detect.predict import inference_views
from ropose.detect.thresholds import class_frames, evaluate_boxes, export_detector, tuned_thresholds
from ropose.detect.train import CHECKPOINT_BEST, DetectEpoch, load_detector, resumable_settings, train_detector
from ropose.evaluate.boxes import FrameBoxes, box_report
from ropose.io import atomic_write_json
from ropose.runtime import save_state

STAGE = "train_detector"
MODEL_FILE = "model.pt"
# the trained backbone alone, under torchvision ResNet names: what train_pose starts its backbone from
BACKBONE_FILE = "backbone.pt"
REGISTERED_NAME = "ropose-detector"
SCORE_KEY = "robot.ap_50"


def datasets(params: Params, data_dir: Path) -> tuple[DetectionDataset, DetectionDataset]:
    model_cfg, data_cfg, train_cfg = params.detector_configs()
    train = DetectionDataset([open_split(data_dir / "train")], data_cfg, model_cfg.input_size, True, train_cfg.seed)
    val = DetectionDataset([open_split(data_dir / "val")], data_cfg, model_cfg.input_size, False, train_cfg.seed)
    return train, val


def _tuned(frames: dict[str, list[FrameBoxes]], what: str) -> dict[str, float]:
    tuned = tuned_thresholds(frames)
    print(f"{what}: " + ", ".join(f"{k} {c:.4f} (val F1@0.5 {f:.3f})" for k, (c, f) in tuned.items()))
    return {name: cut for name, (cut, _) in tuned.items()}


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
                                       data_cfg.model_dump_json(),
                                       resumable_settings(train_cfg))
    counts = train_set.instance_counts()
    logged = {"detector": params.detector.model_dump(mode="json"), "train_frames": len(train_set),
              "val_frames": len(val_set), **{f"train_{k}": v for k, v in counts.items()}}
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile, logged) as mlf:

        def validate(model: nn.Module) -> dict[str, float]:
            return evaluate_boxes(model, val_set, model_cfg.score_threshold, train_cfg.device, train_cfg.bf16,
                                  train_cfg.batch_size)

        def on_epoch(e: DetectEpoch) -> None:
            print(f"epoch {e.epoch}: loss {e.train_loss:.4f} val robot AP50 {e.val['robot.ap_50']:.3f} "
                  f"best F1@0.5 {e.val['robot.best_f1_0.5']:.3f} person AP50 {e.val['person.ap_50']:.3f} "
                  f"({e.images_per_second:.1f} img/s)", flush=True)
            mlf.log_metrics({"train_loss": e.train_loss, "lr": e.lr, "images_per_second": e.images_per_second,
                             **{f"train_{k}": v for k, v in e.losses.items()},
                             **{f"val_{k}": v for k, v in e.val.items() if "." in k}}, step=e.epoch)

        result = train_detector(model_cfg, train_cfg, train_set, out / "checkpoints", validate, SCORE_KEY,
                                resume=resume, on_epoch=on_epoch, fingerprint=fingerprint)
        best = out / "checkpoints" / CHECKPOINT_BEST
        # the cuts are tuned at the views the exported model runs at, and for one view alone (a live stream)
        best_model = load_detector(best)[0]
        frames = class_frames(best_model, val_set, train_cfg.device, train_cfg.bf16, train_cfg.batch_size,
                              inference_views(model_cfg))
        thresholds = {c.value: t for c, t in model_cfg.min_scores().items()}
        single: dict[str, float] = {}
        if train_cfg.tune_threshold:
            thresholds = _tuned(frames, "score thresholds")
            if model_cfg.has_test_views:
                single = _tuned(class_frames(best_model, val_set, train_cfg.device, train_cfg.bf16,
                                             train_cfg.batch_size), "single-view score thresholds")
        model_cfg = export_detector(best, out / MODEL_FILE, thresholds, model_cfg, single)
        model, _ = load_detector(out / MODEL_FILE)
        save_state(out / BACKBONE_FILE, backbone_state(model, model_cfg))
        metrics: dict[str, float] = {"best_epoch": result.best_epoch, "train_frames": len(train_set),
                                     **{f"score_threshold.{k}": v for k, v in thresholds.items()},
                                     **{f"score_threshold_single_view.{k}": v for k, v in single.items()},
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
        # a run into another --out dir (an ablation) must not overwrite the pipeline's DVC metric
        atomic_write_json((report_dir(STAGE, root) if out_dir is None else out) / "metrics.json", metrics)
        mlf.log_metrics({k: float(v) for k, v in metrics.items()})
        import mlflow.pytorch  # noqa: F401  (mlf.pytorch)

        # pickled, not pt2: a detector takes a list of images of any size, which torch.export cannot trace
        log_registered_model(mlf, model, REGISTERED_NAME, out_dir is None, serialization_format="pickle")
    return metrics
