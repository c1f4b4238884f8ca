"""Atomic writes: the file appears whole or not at all, with the permissions of any other file."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from ropose.io import atomic_write_bytes, atomic_write_json


def test_atomic_files_get_ordinary_permissions(tmp_path: Path) -> None:
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    atomic_write_bytes(tmp_path / "a.bin", b"data")
    atomic_write_json(tmp_path / "m.json", {"k": 1})
    expected = plain.stat().st_mode & 0o777
    assert (tmp_path / "a.bin").stat().st_mode & 0o777 == expected
    assert (tmp_path / "m.json").stat().st_mode & 0o777 == expected
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def test_json_files_hold_no_nan_or_infinity(tmp_path: Path) -> None:
    path = tmp_path / "metrics.json"
    atomic_write_json(path, {"recall": math.nan, "ok": 0.5, "rows": [1.0, math.inf, {"x": -math.inf}], "n": 3})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"recall": None, "ok": 0.5, "rows": [1.0, None, {"x": None}], "n": 3}
