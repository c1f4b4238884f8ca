"""A progress bar for the long loops of a stage (the library takes any iterable wrapper)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def tqdm_progress(it: Iterable[T], total: int, desc: str) -> Iterable[T]:
    return tqdm(it, total=total, desc=desc, unit="frame", dynamic_ncols=True, mininterval=1.0)
