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
from ropose.errors import DataError
from ropose.structures import FrameKey


class FrameCache:
    def __init__(self) -> None:
        self._frames: dict[FrameKey, np.ndarray] = {}
        self.unreadable: dict[FrameKey, str] = {}  # frames whose image failed to decode, with the error

    def __len__(self) -> int:
        return len(self._frames)

    def get(self, key: FrameKey) -> np.ndarray | None:
        return self._frames.get(key)

    def load(self, readers: Sequence[SplitReader], keys: Iterable[FrameKey], max_bytes: int, threads: int = 2,
             skip_unreadable: bool = False) -> bool:
        """Decode the frames if they fit in ``max_bytes``; whether they were loaded. An unreadable image is a
        DataError naming it, or with ``skip_unreadable`` left out and recorded in ``unreadable``."""
        keys = sorted(set(keys))
        need = 0
        for r, camera, _ in keys:
            size = readers[r].metadata.cameras[camera]
            need += size.width * size.height * 3
        if need > max_bytes:
            return False
        frames = self._decode(readers, keys, threads, skip_unreadable)
        self._frames = {k: v for k, v in frames.items() if v is not None}
        return True

    def scan(self, readers: Sequence[SplitReader], keys: Iterable[FrameKey], threads: int = 2) -> dict[FrameKey, str]:
        """Decode every frame once without keeping it (the data did not fit in memory): the unreadable ones."""
        self._decode(readers, sorted(set(keys)), threads, skip_unreadable=True, keep=False)
        return self.unreadable

    def _decode(self, readers: Sequence[SplitReader], keys: list[FrameKey], threads: int, skip_unreadable: bool,
                keep: bool = True) -> dict[FrameKey, np.ndarray | None]:
        def decode(key: FrameKey) -> np.ndarray | None:
            try:
                rgb = readers[key[0]].frame(key[1], key[2]).rgb()
            except DataError as exc:
                if not skip_unreadable:
                    raise
                self.unreadable[key] = str(exc)
                return None
            return rgb if keep else None

        with ThreadPoolExecutor(max_workers=max(threads, 1)) as pool:  # OpenCV decoding releases the GIL
            return dict(zip(keys, pool.map(decode, keys), strict=True))
