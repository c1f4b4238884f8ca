"""DVC stage `train_pose`: the robot keypoint network on data/composite/{train,val} -> models/pose_robot/."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from pipeline.params import Params, load_params
from pipeline.paths import COMPOSITE_DATA, POSE_MODEL, report_dir
from pipeline.resume import training_fingerprint
from pipeline.tracking import log_registered_model, stage_run
from ropose.dataset import open_split
from ropose.errors import ConfigError, DataError
from ropose.fingerprint import file_hash
from ropose.io import atomic_write_json
from ropose.pose.data import PoseDataset
from ropose.pose.model import PoseModelConfig
from ropose.pose.train import CHECKPOINT_BEST, EpochResult, load_model, resumable_settings, train_pose
from ropose.skeleton import get_skeleton

STAGE = "train_pose"
MODEL_FILE = "model.pt"
REGISTERED_NAME = "ropose-pose-robot"


def datasets(params: Params, data_dir: Path) -> tuple[PoseDataset, PoseDataset]:
    model_cfg, data_cfg, train_cfg = params.pose_configs()
    train_reader, val_reader = open_split(data_dir / "train"), open_split(data_dir / "val")
    skeleton = get_skeleton(train_reader.metadata.skeletons[data_cfg.category])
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
        resume: bool = True) -> dict[str, float]:
    params = load_params(params_file)
    model_cfg, data_cfg, train_cfg = params.pose_configs()
    data_dir = data_dir or root / COMPOSITE_DATA
    out = out_dir or root / POSE_MODEL
    start_cfg, start_hash = _start_weights(model_cfg, root)
    train_set, val_set = datasets(params, data_dir)
    train_set.preload(params.cache_bytes)
    val_set.preload(params.cache_bytes)
    fingerprint = training_fingerprint(data_dir, model_cfg.model_dump_json(exclude={"pretrained_weights"}),
                                       data_cfg.model_dump_json(), resumable_settings(train_cfg), start_hash)
    logged = {"pose": params.pose.model_dump(mode="json"), "train_instances": len(train_set),
              "val_instances": len(val_set)}
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile, logged) as mlf:

        def on_epoch(e: EpochResult) -> None:
            print(f"epoch {e.epoch}: loss {e.train_loss:.6f} val {e.val_loss:.6f} "
                  f"val PCK@0.2 {e.val_pck['pck_0.2']:.3f} @0.5 {e.val_pck['pck_0.5']:.3f} "
                  f"({e.images_per_second:.1f} img/s)", flush=True)
            mlf.log_metrics({"train_loss": e.train_loss, "val_loss": e.val_loss, "lr": e.lr,
                             "images_per_second": e.images_per_second,
                             **{f"val_{k}": v for k, v in e.val_pck.items()}}, step=e.epoch)

        result = train_pose(start_cfg, train_cfg, train_set, val_set, out / "checkpoints", resume=resume,
                            on_epoch=on_epoch, fingerprint=fingerprint)
        best = out / "checkpoints" / CHECKPOINT_BEST
        shutil.copyfile(best, out / f".{MODEL_FILE}.tmp")
        (out / f".{MODEL_FILE}.tmp").replace(out / MODEL_FILE)
        model, _ = load_model(out / MODEL_FILE, model_cfg)
        last_epoch = result.epochs[-1] if result.epochs else None
        metrics: dict[str, float] = {"best_epoch": result.best_epoch, "train_instances": len(train_set)}
        if last_epoch is not None:
            metrics.update(final_train_loss=round(last_epoch.train_loss, 7),
                           final_val_loss=round(last_epoch.val_loss, 7),
                           train_images_per_second=round(last_epoch.images_per_second, 2),
                           **{f"final_val_{k}": round(v, 5) for k, v in last_epoch.val_pck.items()})
        card = {"model": model_cfg.model_dump(mode="json"), "data": data_cfg.model_dump(mode="json"),
                "train": train_cfg.model_dump(mode="json"), "skeleton": train_set.skeleton.name,
                "best_epoch": result.best_epoch, "epochs": [e.__dict__ for e in result.epochs],
                "fingerprint": fingerprint}
        atomic_write_json(out / "card.json", card)
        # a run into another --out dir (an ablation) must not overwrite the pipeline's DVC metric
        atomic_write_json((report_dir(STAGE, root) if out_dir is None else out) / "metrics.json", metrics)
        mlf.log_metrics({k: float(v) for k, v in metrics.items()})
        import mlflow.pytorch  # noqa: F401  (mlf.pytorch)

        example = np.zeros((1, 3, *model_cfg.input_size), dtype=np.float32)
        log_registered_model(mlf, model, REGISTERED_NAME, out_dir is None, input_example=example)
    return metrics
