"""DVC stage `train_pose@robot` / `train_pose@person`: one keypoint network per category on
data/composite/{train,val} -> models/pose_robot/, models/pose_person/ (params `pose`, `pose_person` over it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.params import Params, load_params
from pipeline.paths import CHECKPOINTS, COMPOSITE_DATA, MODEL_FILE, POSE_MODELS, POSE_REGISTERED_AS, report_dir
from pipeline.resume import training_fingerprint
from pipeline.stage import log_epoch, write_curve, write_metrics
from pipeline.tracking import log_registered_model, stage_run
from ropose.dataset import open_split
from ropose.errors import ConfigError, DataError
from ropose.fingerprint import file_hash
from ropose.io import atomic_write_json
from ropose.pose.config import PoseModelConfig
from ropose.pose.data import PoseDataset
from ropose.pose.model import PoseCard, load_pose_model
from ropose.pose.train import export_pose_model, train_pose
from ropose.skeleton import get_skeleton
from ropose.training import CHECKPOINT_BEST, resumable_settings

STAGE = "train_pose"


def datasets(params: Params, data_dir: Path, category: str = "robot") -> tuple[PoseDataset, PoseDataset]:
    model_cfg, data_cfg, train_cfg = params.pose_configs(category)
    train_reader, val_reader = open_split(data_dir / "train"), open_split(data_dir / "val")
    labelled = train_reader.metadata.skeletons.get(data_cfg.category)
    if labelled is None:
        raise DataError(data_dir / "train", f"metadata.skeletons: no {data_cfg.category} skeleton in this dataset")
    skeleton = get_skeleton(labelled)
    if data_cfg.flip_pairs is not None:
        skeleton = skeleton.with_flip_pairs(data_cfg.flip_pairs)
    if skeleton.num_keypoints != model_cfg.num_joints:
        raise ConfigError(f"pose.model.num_joints is {model_cfg.num_joints} but the data's {data_cfg.category} "
                          f"skeleton '{skeleton.name}' has {skeleton.num_keypoints} keypoints")
    return (PoseDataset([train_reader], data_cfg, skeleton, train=True, seed=train_cfg.seed),
            PoseDataset([val_reader], data_cfg, skeleton, train=False, seed=train_cfg.seed))


def _start_weights(model_cfg: PoseModelConfig, root: Path) -> tuple[PoseModelConfig, str]:
    """The backbone weights the run starts from, a relative path taken from the repository root (the
    default: the detector's trained backbone, models/detector/backbone.pt), and their content hash:
    a retrained detector must not let an old finished pose run pass for current."""
    if model_cfg.pretrained_weights is None:
        return model_cfg, ""
    path = Path(model_cfg.pretrained_weights)
    path = path if path.is_absolute() else root / path
    if not path.is_file():
        raise DataError(path, "pose.model.pretrained_weights: file not found (the detector's backbone.pt is "
                              "written by `ropose train-detector`; set null to start from random weights)")
    return model_cfg.model_copy(update={"pretrained_weights": str(path)}), file_hash(path)


def run(params_file: Path, root: Path, data_dir: Path | None = None, out_dir: Path | None = None,
        resume: bool = True, category: str = "robot") -> dict[str, float]:
    params = load_params(params_file)
    model_cfg, data_cfg, train_cfg = params.pose_configs(category)
    data_dir = data_dir or root / COMPOSITE_DATA
    out = out_dir or root / POSE_MODELS[category]
    start_cfg, start_hash = _start_weights(model_cfg, root)
    train_set, val_set = datasets(params, data_dir, category)
    train_set.preload(params.cache_bytes)
    val_set.preload(params.cache_bytes)
    fingerprint = training_fingerprint(data_dir, model_cfg.model_dump_json(exclude={"pretrained_weights"}),
                                       data_cfg.model_dump_json(), resumable_settings(train_cfg), start_hash,
                                       code="ropose.pose.train")
    # the effective settings (the crops follow the model's input; seed and device come from run)
    decode = params.pose_params(category).decode
    logged = {"pose": {"model": model_cfg.model_dump(mode="json"), "data": data_cfg.model_dump(mode="json"),
                       "train": train_cfg.model_dump(mode="json"),
                       "decode": decode.model_dump(mode="json")},
              "train_instances": len(train_set),
              "val_instances": len(val_set),
              "skipped_instances": train_set.skipped + val_set.skipped}
    with stage_run(f"{STAGE}@{category}", root, params.mlflow.experiment, params.run.profile, logged,
                   params_file=params_file) as mlf:
        result = train_pose(start_cfg, train_cfg, train_set, val_set, out / CHECKPOINTS, resume=resume,
                            on_epoch=lambda e: log_epoch(mlf, e), fingerprint=fingerprint)
        card = PoseCard(skeleton=train_set.skeleton.name, category=data_cfg.category, box_enlarge=data_cfg.box_enlarge,
                        detection_enlarge=data_cfg.detection_enlarge, flip_pairs=data_cfg.flip_pairs, decode=decode)
        export_pose_model(out / CHECKPOINTS / CHECKPOINT_BEST, out / MODEL_FILE, card)
        model, _ = load_pose_model(out / MODEL_FILE, model_cfg)
        last_epoch = result.epochs[-1] if result.epochs else None
        metrics: dict[str, float] = {"best_epoch": result.best_epoch, "train_instances": len(train_set),
                                     "skipped_train_instances": train_set.skipped,
                                     "unreadable_frames": len(train_set.unreadable) + len(val_set.unreadable)}
        if last_epoch is not None:
            metrics.update(final_train_loss=round(last_epoch.train_loss, 7),
                           final_val_loss=round(last_epoch.val["loss"], 7),
                           train_images_per_second=round(last_epoch.images_per_second, 2),
                           **{f"final_val_{k}": round(v, 5) for k, v in last_epoch.val.items() if k != "loss"})
        atomic_write_json(out / "card.json", {
            "model": model_cfg.model_dump(mode="json"), "data": data_cfg.model_dump(mode="json"),
            "train": train_cfg.model_dump(mode="json"), "card": card.model_dump(mode="json"),
            "skeleton": train_set.skeleton.name, "best_epoch": result.best_epoch,
            "epochs": [e.__dict__ for e in result.epochs], "fingerprint": fingerprint})
        # a run into another --out dir (an ablation) must not overwrite the pipeline's DVC metric
        report = report_dir(STAGE, root, category) if out_dir is None else out
        write_metrics(mlf, metrics, report / "metrics.json")
        write_curve(report / "curve.json", result.epochs)
        import mlflow.pytorch  # noqa: F401  (mlf.pytorch)

        example = np.zeros((1, 3, *model_cfg.input_size), dtype=np.float32)
        log_registered_model(mlf, model, POSE_REGISTERED_AS[category], out_dir is None, input_example=example)
    return metrics
