"""A frame and the reader protocol every split format implements (this project's and the original's)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from ropose.dataset.schema import DatasetMetadata
from ropose.errors import DataError
from ropose.io import read_gray, read_rgb
from ropose.structures import CameraIntrinsics, FrameLabel


@dataclass(frozen=True)
class Frame:
    """One image with its labels; pixels are loaded on demand."""

    label: FrameLabel
    intrinsics: CameraIntrinsics
    image_path: Path
    mask_path: Path | None

    def rgb(self) -> np.ndarray:
        image = read_rgb(self.image_path)
        if image.shape[:2] != (self.intrinsics.height, self.intrinsics.width):
            raise DataError(
                self.image_path,
                f"image is {image.shape[1]}x{image.shape[0]}, camera says "
                f"{self.intrinsics.width}x{self.intrinsics.height}",
            )
        return image

    def mask(self) -> np.ndarray | None:
        return None if self.mask_path is None else read_gray(self.mask_path)


class SplitReader(Protocol):
    """What every reader offers: metadata, the cameras, and frames by camera and index."""

    root: Path
    metadata: DatasetMetadata

    @property
    def cameras(self) -> list[str]: ...

    def indices(self, camera: str) -> list[int]: ...

    def frame(self, camera: str, index: int) -> Frame: ...

    def __iter__(self) -> Iterator[Frame]: ...

    def __len__(self) -> int: ...
