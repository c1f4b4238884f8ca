"""Hashes of settings and source code, so a resumed run never mixes output of other code or settings."""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


@cache
def source_hash(*subpaths: str) -> str:
    """Hash of the .py files under the given paths of the ropose package (e.g. "sim", "dataset")."""
    digest = hashlib.sha256()
    for sub in subpaths:
        root = _PACKAGE / sub
        files = sorted(root.rglob("*.py")) if root.is_dir() else [root]
        for f in files:
            digest.update(str(f.relative_to(_PACKAGE)).encode())
            digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


def combine(*parts: str) -> str:
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


def file_hash(path: Path) -> str:
    """Hash of one file's bytes (e.g. weights a training starts from)."""
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()[:16]
