"""Resumable split writing: keep what an earlier run with the same settings finished, redo the rest."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

from ropose.dataset.schema import MANIFEST_FILE, METADATA_FILE, DatasetMetadata, Manifest, label_path
from ropose.dataset.writer import SplitWriter
from ropose.errors import DataError, RoposeError
from ropose.io import read_json, read_model
from ropose.structures import FrameLabel


@dataclass(frozen=True)
class SplitResult:
    """What a generating stage did to one split: frames made now, frames kept from an earlier run."""

    name: str
    path: Path
    manifest: Manifest
    rendered: int
    reused: int

    def counts(self) -> dict[str, int]:
        """The split's manifest counts as stage metrics: ``<split>.images``, ``<split>.redundant_frames``,
        ``<split>.instances.<category>``."""
        m = self.manifest
        return {f"{self.name}.images": m.images, f"{self.name}.redundant_frames": m.redundant_frames,
                **{f"{self.name}.instances.{c}": n for c, n in m.instances.items()}}


def prepare_split(split_dir: Path, metadata: DatasetMetadata, frames: int) -> None:
    """Keep what an earlier run with the same settings wrote; clear it otherwise."""
    meta_file = split_dir / METADATA_FILE
    if meta_file.is_file():
        try:
            old = read_model(meta_file, DatasetMetadata)
            same = old.model_dump(exclude={"generator_version"}) == metadata.model_dump(exclude={"generator_version"})
        except DataError:
            same = False
        if not same:
            shutil.rmtree(split_dir)
    (split_dir / MANIFEST_FILE).unlink(missing_ok=True)
    for cam in metadata.cameras:
        labels = split_dir / cam / "labels"
        for p in labels.glob("*.json") if labels.is_dir() else []:
            if not p.stem.isdigit() or int(p.stem) >= frames:  # frames beyond a smaller count
                p.unlink()
    SplitWriter(split_dir, metadata).write_metadata()


def done_labels(split_dir: Path, cameras: list[str], index: int) -> list[FrameLabel] | None:
    paths = [label_path(split_dir, cam, index) for cam in cameras]
    if not all(p.is_file() for p in paths):
        return None
    try:
        return [FrameLabel.model_validate(read_json(p)) for p in paths]
    except Exception:  # a damaged label is redone, not trusted
        return None


def check_writable(out_dir: Path) -> None:
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        probe = out_dir / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise RoposeError(f"output folder {out_dir} is not writable: {exc.strerror}") from None
