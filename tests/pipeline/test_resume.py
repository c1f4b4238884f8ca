"""A training run resumes only with the same settings, the same code and the same data."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline import resume
from pipeline.resume import training_fingerprint
from ropose.dataset.schema import DatasetMetadata
from ropose.dataset.writer import SplitWriter
from ropose.structures import CameraIntrinsics

CODE = "ropose.pose.train"


def _data(root: Path, config_hash: str | None) -> Path:
    for split in ("train", "val"):
        meta = DatasetMetadata(robot_type="ur10", simulated=True, greenscreened=False, generator="test",
                               generator_version="0", cameras={"cam0": CameraIntrinsics(width=64, height=48, fx=50,
                                                                                         fy=50, cx=32, cy=24)},
                               skeletons={"robot": "arm7"},
                               config_hash=None if config_hash is None else f"{config_hash}-{split}")
        writer = SplitWriter(root / split, meta)
        writer.write_metadata()
        writer.write_manifest([])
    return root


def test_settings_and_data_both_count(tmp_path: Path) -> None:
    a, b = _data(tmp_path / "a", "x"), _data(tmp_path / "b", "y")
    fp = training_fingerprint(a, "s1", "s2", code=CODE)
    assert fp == training_fingerprint(_data(tmp_path / "a2", "x"), "s1", "s2", code=CODE)
    assert fp != training_fingerprint(b, "s1", "s2", code=CODE)  # other data
    assert fp != training_fingerprint(a, "s1", "s3", code=CODE)  # other settings
    assert training_fingerprint(a, "s1", code=CODE) != training_fingerprint(a, "s1", code=CODE, splits=("train",))


def test_the_code_counts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    a = _data(tmp_path / "a", "x")
    fp = training_fingerprint(a, "s1", code=CODE)
    assert fp != training_fingerprint(a, "s1", code="ropose.detect.train")
    monkeypatch.setattr(resume, "closure_hash", lambda *_: "edited")  # the same module after an edit
    assert fp != training_fingerprint(a, "s1", code=CODE)


def test_data_without_a_generating_config_is_told_apart_by_its_labels(tmp_path: Path) -> None:
    a, b = _data(tmp_path / "a", None), _data(tmp_path / "b", None)
    assert training_fingerprint(a, "s1", code=CODE) == training_fingerprint(b, "s1", code=CODE)  # the same files
    (b / "train" / "label.json").write_text(json.dumps({"frame": 1}))
    assert training_fingerprint(a, "s1", code=CODE) != training_fingerprint(b, "s1", code=CODE)


def test_an_edit_to_the_exported_runtimes_keeps_a_training_and_one_to_its_code_does_not(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    from ropose import fingerprint

    root = Path(fingerprint.__file__).resolve().parents[1]
    shutil.copytree(root / "ropose", tmp_path / "ropose", ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(fingerprint, "_ROOT", tmp_path)
    monkeypatch.setattr(fingerprint, "_PACKAGE", tmp_path / "ropose")
    data = _data(tmp_path / "data", "x")
    try:
        fps = []
        for edited in (None, "exported.py", "detect/predict.py"):
            if edited is not None:
                f = tmp_path / "ropose" / edited
                f.write_text(f.read_text() + "\n# edited\n")
            for f in (fingerprint.closure_hash, fingerprint.imported_modules):
                f.cache_clear()
            fps.append(training_fingerprint(data, "s1", code="ropose.detect.train"))
    finally:
        for f in (fingerprint.closure_hash, fingerprint.imported_modules):
            f.cache_clear()
    assert fps[1] == fps[0]  # ONNX Runtime / OpenVINO code: a training never runs it
    assert fps[2] != fps[1]  # the predictor a training validates with
