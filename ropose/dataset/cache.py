"""Decoded frames held in memory, shared by the DataLoader's forked workers.

Decoding a 640x480 PNG costs ~6 ms, most of what a training item costs. Loading every frame once
before the loader starts lets each worker read the parent's arrays (copy-on-write, never written)
instead of decoding them again every epoch.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ropose.dataset.frame import SplitReader
from ropose.structures import FrameKey


class FrameCache:
    def __init__(self) -> None:
        self._frames: dict[FrameKey, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self._frames)

    def get(self, key: FrameKey) -> np.ndarray | None:
        return self._frames.get(key)

    def load(self, readers: Sequence[SplitReader], keys: Iterable[FrameKey], max_bytes: int, threads: int = 2) -> bool:
        """Decode the frames if they fit in ``max_bytes``; whether they were loaded."""
        keys = sorted(set(keys))
        need = 0
        for r, camera, _ in keys:
            size = readers[r].metadata.cameras[camera]
            need += size.width * size.height * 3
        if need > max_bytes:
            return False

        def decode(key: FrameKey) -> np.ndarray:
            return readers[key[0]].frame(key[1], key[2]).rgb()

        with ThreadPoolExecutor(max_workers=max(threads, 1)) as pool:  # OpenCV decoding releases the GIL
            self._frames = dict(zip(keys, pool.map(decode, keys), strict=True))
        return True
