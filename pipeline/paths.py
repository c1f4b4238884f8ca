"""Where things live, relative to the repository root (DVC outs are fixed paths, as in dvc.yaml)."""

from __future__ import annotations

import os
from pathlib import Path

PARAMS_FILE = "params.yaml"
PARAMS_DIR = "params"
SIM_DATA = "data/sim"
COMPOSITE_DATA = "data/composite"
TRACK_DATA = "data/tracks"  # the crossings stage's sequences with two arms
POSE_MODEL = "models/pose_robot"
PERSON_MODEL = "models/pose_person"  # the person network, where one is trained
POSE_MODELS = {"robot": POSE_MODEL, "person": PERSON_MODEL}  # per category: dvc.yaml's train_pose@robot, @person
DETECTOR_MODEL = "models/detector"
DOMAIN_DATA = "data/domain"  # the finetune's new domain: sim/ and composite/ seq_* splits
SHIFT_DATA = "data/shift"  # the look-shift benchmark: photos/, sim/test, composite/test
MINED_DATA = "data/finetune/mined"  # the frames mining admitted, as a dataset split
FINETUNED_MODEL = "models/detector_finetuned"
REPORTS = "reports"
MLFLOW_DB = "mlflow.db"
MLFLOW_ARTIFACTS = "mlartifacts"


def repo_root() -> Path:
    """DVC_ROOT in queued experiments (they run in a temp copy), else the working directory."""
    return Path(os.environ.get("DVC_ROOT") or Path.cwd()).resolve()


def report_dir(stage: str, root: Path | None = None, item: str | None = None) -> Path:
    """reports/STAGE, or reports/STAGE/ITEM for one item of a foreach stage (train_pose@person)."""
    base = (root or repo_root()) / REPORTS / stage
    return base if item is None else base / item

# what the training stages write into their model folders, and the names their models are registered under
ADHOC_REPORT = "report"  # where a data stage run into another --out writes its report (inside that out)
MODEL_FILE = "model.pt"
BACKBONE_FILE = "backbone.pt"  # the detector's trained backbone (torchvision ResNet names): the pose network's start
CHECKPOINTS = "checkpoints"
POSE_REGISTERED = "ropose-pose-robot"
POSE_REGISTERED_AS = {"robot": POSE_REGISTERED, "person": "ropose-pose-person"}
DETECTOR_REGISTERED = "ropose-detector"


def trained_pose_models(root: Path) -> list[Path]:
    """The pipeline's pose networks that exist: the robot's and, where trained, the person's."""
    return [p for p in (root / POSE_MODEL / MODEL_FILE, root / PERSON_MODEL / MODEL_FILE) if p.is_file()]
