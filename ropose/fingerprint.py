"""Hashes of settings and source code, so a resumed run never mixes output of other code or settings."""

from __future__ import annotations

import ast
import hashlib
from functools import cache
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_ROOT = _PACKAGE.parent


def module_file(module: str) -> Path | None:
    """The file of a ropose module or package (its __init__.py); None if there is none."""
    path = _ROOT.joinpath(*module.split("."))
    for candidate in (path / "__init__.py", path.with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


@cache
def imported_modules(file: Path, packages: tuple[str, ...] = ("ropose",)) -> frozenset[str]:
    """The modules of ``packages`` (top-level packages beside ropose) a file imports anywhere in it
    (``from ropose.x import y`` names y too where y is a module)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(file.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in packages:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names if module_file(f"{node.module}.{a.name}")}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] in packages}
    return frozenset(out)


def import_closure(*files: Path, packages: tuple[str, ...] = ("ropose",), leave_out: tuple[str, ...] = ()
                   ) -> list[Path]:
    """Every module of ``packages`` the files import, directly or not, with the packages' __init__ files that
    importing them runs (and the files themselves where they are ropose modules): what their behaviour depends
    on. The data stages' resume fingerprints hash ropose's alone. ``leave_out``: modules neither listed nor
    followed (what only they import stays out too)."""
    seen: set[str] = set()
    todo = [m for f in files for m in imported_modules(f.resolve(), packages)]
    while todo:
        module = todo.pop()
        if module in seen or module in leave_out:
            continue
        seen.add(module)
        parts = module.split(".")
        todo += [".".join(parts[:i]) for i in range(1, len(parts))]
        file = module_file(module)
        if file is not None:
            todo += imported_modules(file, packages)
    found = {f for f in (module_file(m) for m in seen) if f is not None}
    found |= {f.resolve() for f in files if f.resolve().is_relative_to(_PACKAGE)}
    return sorted(found)


@cache
def closure_hash(module: str, leave_out: tuple[str, ...] = ()) -> str:
    """Hash of the source of a module and of everything it imports from ropose (`import_closure`, without the
    modules in ``leave_out``)."""
    file = module_file(module)
    if file is None:
        raise ValueError(f"no ropose module {module}")
    digest = hashlib.sha256()
    for f in import_closure(file, leave_out=leave_out):
        digest.update(str(f.relative_to(_ROOT)).encode())
        digest.update(f.read_bytes())
    return digest.hexdigest()[:16]


def combine(*parts: str) -> str:
    return hashlib.sha256("|".join(parts).encode()).hexdigest()[:16]


def file_hash(path: Path) -> str:
    """Short hash of one file's bytes (e.g. weights a training starts from)."""
    return file_sha256(path)[:16]


def file_sha256(path: Path) -> str:
    """The sha256 of one file's bytes, in full (what a model card publishes)."""
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()
