"""Where the streaming application's frames come from: a video, a camera, images or a dataset split.

`open_source(spec)` reads what the user typed the way `yolo predict source=...` does: a camera index
("0"), a video file, an image, a folder of images, a glob ("shots/*.jpg"), or a dataset split of this
project's format or the original RoPose one (whose labels then travel with the frames, so what the
application writes can be scored). Every source yields `SourceFrame`s in order; a frame that cannot
be decoded comes as one with ``error`` set instead of ending the stream, and a camera that stops
delivering ends it with a `SourceError`.
"""

from __future__ import annotations

import glob
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ropose.dataset.reader import is_original_format, looks_like_split, open_split
from ropose.errors import DataError, RoposeError
from ropose.io import read_rgb
from ropose.structures import FrameLabel

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp"})
MAX_BAD_READS = 25  # consecutive unreadable frames after which a video counts as broken


class SourceError(RoposeError):
    """The source cannot be opened, or stopped delivering frames (a camera unplugged)."""


@dataclass(frozen=True)
class SourceFrame:
    """One frame of a stream: its position, a name for the outputs, the RGB pixels (None where they could
    not be read, ``error`` says why), the stream it belongs to (a dataset's camera: tracks never cross
    streams), its time in seconds where known, and its labels where the source has them."""

    index: int
    name: str
    image: np.ndarray | None
    stream: str = "0"
    timestamp: float | None = None
    error: str | None = None
    label: FrameLabel | None = None


@dataclass(frozen=True)
class Source:
    """An opened source: what it is, its frame count where known, its frame rate where known."""

    description: str
    frames: Iterator[SourceFrame]
    count: int | None
    fps: float | None

    def __iter__(self) -> Iterator[SourceFrame]:
        return self.frames


_NUMBER = re.compile(r"(\d+(?:\.\d+)?)")


def natural_order(paths: list[Path]) -> list[Path]:
    """Paths with the numbers in their names compared as numbers (img_2 before img_10, 9.5.png before 10.0.png, a
    decimal one number: 12.25 before 12.5), so that frame i of an image folder is its i-th image in time (--fps)."""
    def key(path: Path) -> tuple[list[str | float], str]:
        parts = _NUMBER.split(str(path))
        return [float(c) if i % 2 else c for i, c in enumerate(parts)], str(path)

    return sorted(paths, key=key)


def _image_frames(paths: list[Path]) -> Iterator[SourceFrame]:
    for i, path in enumerate(paths):
        try:
            yield SourceFrame(i, path.name, read_rgb(path))
        except DataError as exc:
            yield SourceFrame(i, path.name, None, error=str(exc))


def _dataset_frames(root: Path) -> tuple[Iterator[SourceFrame], int, float | None]:
    reader = open_split(root)
    sequences = reader.metadata.settings.get("sequences")
    fps = sequences.get("fps") if isinstance(sequences, dict) else None  # a simulated split's frame rate

    def frames() -> Iterator[SourceFrame]:
        i = 0
        for camera in reader.cameras:
            for index in reader.indices(camera):
                name = f"{camera}/{index:06d}"
                try:
                    frame = reader.frame(camera, index)
                    yield SourceFrame(i, name, frame.rgb(), camera, frame.label.timestamp, label=frame.label)
                except DataError as exc:
                    yield SourceFrame(i, name, None, camera, error=str(exc))
                i += 1

    return frames(), len(reader), fps


def _capture_frames(capture: cv2.VideoCapture, what: str, live: bool) -> Iterator[SourceFrame]:
    """Frames of an opened capture. A video's unreadable frame is reported and skipped; a camera that
    delivers nothing more is an error (a file's end is just the end)."""
    total = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) if not live else 0
    i, bad = 0, 0
    try:
        while True:
            ok, bgr = capture.read()
            if ok and bgr is not None:
                bad = 0
                ms = capture.get(cv2.CAP_PROP_POS_MSEC)
                # 0 ms is a file's first frame; a camera reports 0 (or less) when it has no clock
                known = ms > 0 or (ms == 0 and i == 0 and not live)
                yield SourceFrame(i, f"frame {i:06d}", cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB),
                                  timestamp=ms / 1000.0 if known else None)
            elif live:
                raise SourceError(f"{what}: stopped delivering frames after {i}")
            elif i >= total - 1 or bad >= MAX_BAD_READS:
                return
            else:
                bad += 1
                yield SourceFrame(i, f"frame {i:06d}", None, error=f"{what}: frame {i} could not be decoded")
            i += 1
    finally:
        capture.release()


def _open_capture(spec: str | int, what: str) -> cv2.VideoCapture:
    capture = cv2.VideoCapture(spec)
    if not capture.isOpened():
        raise SourceError(f"{what}: cannot be opened as a video" + (" (camera)" if isinstance(spec, int) else ""))
    return capture


def open_source(spec: str | Path) -> Source:
    """The source that ``spec`` names (see the module's docstring); a clear `SourceError` if none does."""
    text = str(spec)
    if text.isdigit():
        capture = _open_capture(int(text), f"camera {text}")
        fps = capture.get(cv2.CAP_PROP_FPS) or None
        return Source(f"camera {text}", _capture_frames(capture, f"camera {text}", live=True), None, fps)
    path = Path(text)
    if any(ch in text for ch in "*?["):
        paths = natural_order([Path(p) for p in glob.glob(text) if Path(p).suffix.lower() in IMAGE_SUFFIXES])
        if not paths:
            raise SourceError(f"{text}: no images match")
        return Source(f"{len(paths)} images matching {text}", _image_frames(paths), len(paths), None)
    if not path.exists():
        raise SourceError(f"{path}: does not exist")
    if path.is_dir():
        if is_original_format(path) or looks_like_split(path):
            frames, count, fps = _dataset_frames(path)
            return Source(f"dataset split {path}", frames, count, fps)
        paths = natural_order([p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES])
        if not paths:
            raise SourceError(f"{path}: a folder with no images in it (and not a dataset split)")
        return Source(f"{len(paths)} images in {path}", _image_frames(paths), len(paths), None)
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return Source(f"image {path}", _image_frames([path]), 1, None)
    capture = _open_capture(str(path), str(path))
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) or None
    fps = capture.get(cv2.CAP_PROP_FPS) or None
    return Source(f"video {path}", _capture_frames(capture, str(path), live=False), count, fps)
