"""What makes a training stage's run resumable: one fingerprint of its settings, its code and its data."""

from __future__ import annotations

from pathlib import Path

from ropose.dataset import open_split
from ropose.fingerprint import closure_hash, combine, file_hash

# imported by the predictors only for their exported runtimes (ONNX Runtime, OpenVINO), which a training never
# runs (it validates in eager torch): an edit there does not restart a training. DVC still reruns the stage on
# it (a dep), which continues the finished run's checkpoint: no epoch, the same weights.
INFERENCE_ONLY = ("ropose.exported",)

def training_fingerprint(data_dir: Path, *settings: str, code: str, splits: tuple[str, ...] = ("train", "val")
                         ) -> str:
    """Settings (JSON dumps, without what may change mid-run, like the epoch count), the source of the ``code``
    module and all it imports from ropose, and each data split (its generating config; the hash of its label
    files where it has none, as a split in the original RoPose format): a checkpoint with another fingerprint is
    never continued, so a code edit starts the training afresh instead of re-exporting the old weights (an edit
    to `INFERENCE_ONLY` code excepted)."""
    data = combine(*(_split_hash(data_dir / s) for s in splits))
    return combine(*settings, closure_hash(code, INFERENCE_ONLY), data)


def _split_hash(split: Path) -> str:
    made_by = open_split(split).metadata.config_hash
    if made_by:
        return made_by
    return combine(*(f"{f.relative_to(split).as_posix()}:{file_hash(f)}" for f in sorted(split.rglob("*.json"))))
