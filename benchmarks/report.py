"""How every benchmark publishes its table: written atomically to its report file, and printed."""

from __future__ import annotations

from pathlib import Path

from ropose.io import atomic_write_text


def publish(path: Path, lines: list[str]) -> None:
    atomic_write_text(path, "\n".join(lines) + "\n")
    print("\n".join(lines))
