"""The data stages' resume fingerprints hash the source of every module their code imports."""

from __future__ import annotations

from pathlib import Path

import pytest

from ropose import fingerprint
from ropose.fingerprint import closure_hash, import_closure, module_file

ROOT = Path(__file__).resolve().parents[2]


def test_the_closure_follows_imports_through_packages() -> None:
    files = {f.relative_to(ROOT).as_posix() for f in import_closure(ROOT / "ropose/composite/runner.py")}
    # the hand-written list it replaces (composite, dataset, structures.py, io.py) missed these
    assert {"ropose/errors.py", "ropose/fingerprint.py", "ropose/composite/runner.py", "ropose/__init__.py",
            "ropose/composite/__init__.py", "ropose/dataset/frame.py"} <= files
    assert "ropose/pose/train.py" not in files and "ropose/detect/model.py" not in files


def test_the_hash_changes_with_any_module_in_the_closure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # a copy of the package, so editing a module does not touch the checkout
    import shutil

    shutil.copytree(ROOT / "ropose", tmp_path / "ropose", ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(fingerprint, "_ROOT", tmp_path)
    monkeypatch.setattr(fingerprint, "_PACKAGE", tmp_path / "ropose")
    for f in (fingerprint.closure_hash, fingerprint.imported_modules):
        f.cache_clear()
    before = closure_hash("ropose.composite.runner")
    errors = module_file("ropose.errors")
    assert errors is not None and errors.is_relative_to(tmp_path)
    errors.write_text(errors.read_text() + "\n# changed\n")
    closure_hash.cache_clear()
    assert closure_hash("ropose.composite.runner") != before
    for f in (fingerprint.closure_hash, fingerprint.imported_modules):
        f.cache_clear()
