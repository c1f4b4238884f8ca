"""Writing a split: metadata first, then frames (each file atomic, the label last), manifest at the end."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from ropose.dataset.schema import (
    MANIFEST_FILE,
    METADATA_FILE,
    DatasetMetadata,
    Manifest,
    label_path,
    mask_relpath,
    rgb_relpath,
)
from ropose.errors import DataError
from ropose.io import atomic_write_bytes, atomic_write_model, encode_png, read_model
from ropose.structures import FrameLabel


class SplitWriter:
    """Writes one split folder. A frame is complete once its label file exists (written last)."""

    def __init__(self, split_dir: Path, metadata: DatasetMetadata | None = None) -> None:
        self.split_dir = split_dir
        self.metadata = metadata

    def write_metadata(self) -> None:
        if self.metadata is None:
            raise ValueError("SplitWriter has no metadata to write")
        atomic_write_model(self.split_dir / METADATA_FILE, self.metadata)

    def is_done(self, camera: str, index: int) -> bool:
        return label_path(self.split_dir, camera, index).is_file()

    def write_frame(self, label: FrameLabel, rgb: np.ndarray, mask: np.ndarray | None) -> None:
        cam_dir = self.split_dir / label.camera
        atomic_write_bytes(cam_dir / label.image, encode_png(rgb))
        if mask is not None:
            if label.mask is None:
                raise ValueError("a mask was given but the label names no mask path")
            atomic_write_bytes(cam_dir / label.mask, encode_png(mask))
        atomic_write_model(label_path(self.split_dir, label.camera, label.frame), label)

    def write_manifest(self, labels: list[FrameLabel]) -> Manifest:
        """Mark the split complete; only the run whose settings its metadata.json records may (another run that
        wrote into the same folder meanwhile is an error, not a mixed split marked complete)."""
        if self.metadata is not None:
            on_disk = read_model(self.split_dir / METADATA_FILE, DatasetMetadata)
            if on_disk.config_hash != self.metadata.config_hash:
                raise DataError(self.split_dir / METADATA_FILE, "the split was rewritten by a run with other settings "
                                f"(config_hash {on_disk.config_hash}, this run's {self.metadata.config_hash}); "
                                "not marking it complete", field="config_hash")
        counts: Counter[str] = Counter(i.category.value for lab in labels for i in lab.instances)
        cameras = sorted({lab.camera for lab in labels}) or sorted(self.metadata.cameras if self.metadata else [])
        manifest = Manifest(
            frames=len({lab.frame for lab in labels}),
            cameras=cameras,
            images=len(labels),
            instances=dict(sorted(counts.items())),
            redundant_frames=sum(1 for lab in labels if lab.redundant and lab.camera == cameras[0]),
            sequences=sorted({lab.sequence for lab in labels if lab.sequence}),
        )
        atomic_write_model(self.split_dir / MANIFEST_FILE, manifest)
        return manifest


def frame_paths(index: int, with_mask: bool = True) -> tuple[str, str | None]:
    """Relative image and mask paths of frame ``index`` inside a camera folder."""
    return rgb_relpath(index), (mask_relpath(index) if with_mask else None)
