"""Reading a split, in this project's format or the original RoPose format, into the same frames."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from ropose.dataset.frame import Frame, SplitReader
from ropose.dataset.original import OriginalSplitReader
from ropose.dataset.schema import (
    LABEL_DIR,
    MANIFEST_FILE,
    METADATA_FILE,
    RGB_DIR,
    DatasetMetadata,
    Manifest,
    label_path,
)
from ropose.errors import DataError
from ropose.io import read_json, read_model
from ropose.structures import FrameLabel


class RoposeSplitReader:
    """A split in this project's format (docs/dataset_format.md)."""

    def __init__(self, root: Path, require_complete: bool = True) -> None:
        self.root = root
        self.metadata = read_model(root / METADATA_FILE, DatasetMetadata)
        manifest_file = root / MANIFEST_FILE
        if require_complete and not manifest_file.is_file():
            raise DataError(manifest_file, "missing: the split was never finished (interrupted run?)")
        self.manifest: Manifest | None = read_model(manifest_file, Manifest) if manifest_file.is_file() else None
        self._indices = {cam: self._scan(cam) for cam in self.metadata.cameras}

    def _scan(self, camera: str) -> list[int]:
        folder = self.root / camera / LABEL_DIR
        if not folder.is_dir():
            return []
        out = []
        for p in folder.glob("*.json"):
            if not p.stem.isdigit():
                raise DataError(p, "label file name is not a frame number")
            out.append(int(p.stem))
        return sorted(out)

    @property
    def cameras(self) -> list[str]:
        return list(self.metadata.cameras)

    def indices(self, camera: str) -> list[int]:
        return self._indices[camera]

    def frame(self, camera: str, index: int) -> Frame:
        path = label_path(self.root, camera, index)
        label = read_model(path, FrameLabel)
        if label.camera != camera or label.frame != index:
            raise DataError(path, f"label says camera {label.camera} frame {label.frame}", field="frame")
        cam_dir = self.root / camera
        return Frame(
            label=label,
            intrinsics=self.metadata.cameras[camera],
            image_path=cam_dir / label.image,
            mask_path=None if label.mask is None else cam_dir / label.mask,
        )

    def __iter__(self) -> Iterator[Frame]:
        for cam in self.cameras:
            for idx in self._indices[cam]:
                yield self.frame(cam, idx)

    def __len__(self) -> int:
        return sum(len(v) for v in self._indices.values())


def is_original_format(root: Path) -> bool:
    """The original RoPose layout has `world_transforms/` and a metadata file without our format_version."""
    meta = root / METADATA_FILE
    if not (root / "world_transforms").is_dir() or not meta.is_file():
        return False
    data = read_json(meta)
    return isinstance(data, dict) and "format_version" not in data


def looks_like_split(root: Path) -> bool:
    """A folder with camera folders of either format in it (labels/ or rgb/ inside a subfolder, or a manifest)."""
    if (root / MANIFEST_FILE).is_file():
        return True
    return any(c.is_dir() and ((c / LABEL_DIR).is_dir() or (c / RGB_DIR).is_dir()) for c in root.iterdir())


def open_split(root: Path | str, require_complete: bool = True) -> SplitReader:
    """Open a split folder in either format; the format is detected from its files."""
    root = Path(root)
    if not root.is_dir():
        raise DataError(root, "dataset folder does not exist")
    if is_original_format(root):
        return OriginalSplitReader(root)
    return RoposeSplitReader(root, require_complete=require_complete)
