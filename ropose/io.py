"""Atomic file writes and validated reads.

Every write goes to a temporary file in the same folder and is renamed into place, so an
interrupted run never leaves a half-written file under the final name.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any, TypeVar

import cv2
import numpy as np
from pydantic import BaseModel, ValidationError

from ropose.errors import DataError

M = TypeVar("M", bound=BaseModel)
_UMASK = os.umask(0)
os.umask(_UMASK)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp's 0600 would make these files unlike every other one
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def json_safe(obj: Any) -> Any:
    """``obj`` with every NaN or infinite float as None: JSON has no such numbers (Python would write ``NaN``,
    which other readers refuse), and an undefined figure, such as the recall of an empty group, is null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def atomic_write_json(path: Path, obj: Any) -> None:
    """Strict JSON (non-finite numbers written as null), atomically."""
    atomic_write_text(path, json.dumps(json_safe(obj), indent=1, allow_nan=False) + "\n")


def atomic_write_model(path: Path, model: BaseModel) -> None:
    atomic_write_text(path, model.model_dump_json(indent=1) + "\n")


# Measured on 640x480 renders: the SUB filter with RLE encodes ~2.5x faster than OpenCV's default
# filters at about the same size (green screens and masks are long runs of one value).
_PNG_FAST = [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB]


def encode_png(image: np.ndarray, compression: int = 1) -> bytes:
    """PNG bytes (lossless) of an RGB (H,W,3) or single-channel (H,W) uint8 image."""
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, compression, *_PNG_FAST])
    if not ok:
        raise RuntimeError("cv2.imencode failed to encode a PNG")
    return buf.tobytes()


def write_png(path: Path, image: np.ndarray, compression: int = 1) -> None:
    atomic_write_bytes(path, encode_png(image, compression))


def read_rgb(path: Path) -> np.ndarray:
    """An image file as RGB uint8 (H,W,3); a clear error if it is missing or not an image."""
    if not path.is_file():
        raise DataError(path, "image file is missing")
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise DataError(path, "not a readable image")
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_gray(path: Path) -> np.ndarray:
    """A single-channel image (masks) as uint8 (H,W)."""
    if not path.is_file():
        raise DataError(path, "image file is missing")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2:
        raise DataError(path, "not a readable single-channel image")
    return image


def read_json(path: Path) -> Any:
    if not path.is_file():
        raise DataError(path, "file is missing")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataError(path, f"not valid JSON ({exc})") from exc


def read_model(path: Path, model: type[M]) -> M:
    """Parse a JSON file into a pydantic model; the error names the file and the first bad field."""
    data = read_json(path)
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = ".".join(str(p) for p in err["loc"]) or None
        raise DataError(path, err["msg"], field=field) from exc
