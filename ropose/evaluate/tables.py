"""Markdown tables of report rows (the decoding comparison, PCK by reference length, detector groups)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence


def _cell(v: object) -> str:
    return f"{v:.4f}" if isinstance(v, float) else str(v)


def markdown_table(rows: Mapping[str, Mapping[str, object]], keys: Sequence[str], first: str = "") -> str:
    """One row per entry of ``rows`` (its name first), one column per key."""
    head = (f"| {first} | " if first else "| | ") + " | ".join(keys) + " |\n|---|" + "---|" * len(keys) + "\n"
    return head + "".join(f"| {name} | " + " | ".join(_cell(r[k]) for k in keys) + " |\n" for name, r in rows.items())


def rows_table(head: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A header and rows of cells, as they are."""
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows])
