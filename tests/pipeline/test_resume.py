"""A training run resumes only with the same settings and the same data."""

from __future__ import annotations

from pathlib import Path

from pipeline.resume import training_fingerprint
from ropose.dataset.schema import DatasetMetadata
from ropose.dataset.writer import SplitWriter
from ropose.structures import CameraIntrinsics


def _data(root: Path, config_hash: str) -> Path:
    for split in ("train", "val"):
        meta = DatasetMetadata(robot_type="ur10", simulated=True, greenscreened=False, generator="test",
                               generator_version="0", cameras={"cam0": CameraIntrinsics(width=64, height=48, fx=50,
                                                                                         fy=50, cx=32, cy=24)},
                               skeletons={"robot": "arm7"}, config_hash=f"{config_hash}-{split}")
        writer = SplitWriter(root / split, meta)
        writer.write_metadata()
        writer.write_manifest([])
    return root


def test_settings_and_data_both_count(tmp_path: Path) -> None:
    a, b = _data(tmp_path / "a", "x"), _data(tmp_path / "b", "y")
    assert training_fingerprint(a, "s1", "s2") == training_fingerprint(_data(tmp_path / "a2", "x"), "s1", "s2")
    assert training_fingerprint(a, "s1", "s2") != training_fingerprint(b, "s1", "s2")  # other data
    assert training_fingerprint(a, "s1", "s2") != training_fingerprint(a, "s1", "s3")  # other settings
    assert training_fingerprint(a, "s1") != training_fingerprint(a, "s1", splits=("train",))
