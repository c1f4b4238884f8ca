"""What makes a training stage's run resumable: one fingerprint of its settings and its data."""

from __future__ import annotations

from pathlib import Path

from ropose.dataset import open_split
from ropose.fingerprint import combine


def training_fingerprint(data_dir: Path, *settings: str, splits: tuple[str, ...] = ("train", "val")) -> str:
    """Settings (JSON dumps, without what may change mid-run, like the epoch count) and the generating
    config of each data split: a checkpoint with another fingerprint is never continued."""
    data = combine(*(open_split(data_dir / s).metadata.config_hash or "" for s in splits))
    return combine(*settings, data)
