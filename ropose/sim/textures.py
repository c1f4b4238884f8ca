"""Procedural textures for the robot's links, and colours that the chroma key never removes."""

from __future__ import annotations

import colorsys
import hashlib
import os
import tempfile
import uuid
from pathlib import Path

import cv2
import numpy as np

from ropose.sim.config import SimConfig

_SIZE = 128


def random_rgb(rng: np.random.Generator, excluded_hue_deg: tuple[float, float]) -> tuple[float, float, float]:
    """A colour whose hue avoids the chroma key's greens (a green link would be keyed away)."""
    lo, hi = excluded_hue_deg
    h = rng.uniform(0.0, 360.0 - (hi - lo))
    h = h if h < lo else h + (hi - lo)
    r, g, b = colorsys.hsv_to_rgb(h / 360.0, rng.uniform(0.0, 0.7), rng.uniform(0.25, 1.0))
    return (r, g, b)


def _texture(rng: np.random.Generator, excluded: tuple[float, float]) -> np.ndarray:
    # two tones of one hue: blending two different hues in RGB can pass through the key's green
    a = np.array(random_rgb(rng, excluded)) * 255
    b = a * rng.uniform(0.3, 0.7)
    yy, xx = np.mgrid[0:_SIZE, 0:_SIZE]
    kind = int(rng.integers(3))
    period = int(rng.integers(6, 32))
    if kind == 0:  # stripes
        t = ((xx + yy * rng.uniform(-1, 1)) // period) % 2
    elif kind == 1:  # checker
        t = ((xx // period) + (yy // period)) % 2
    else:  # smooth noise
        t = cv2.resize(rng.random((8, 8)), (_SIZE, _SIZE), interpolation=cv2.INTER_CUBIC).clip(0, 1)
    img = a[None, None, :] * (1 - t[..., None]) + b[None, None, :] * t[..., None]
    return img.clip(0, 255).astype(np.uint8)


def write_textures(config: SimConfig) -> list[Path]:
    """The texture pool of ``config`` as PNG files (same seed, same textures)."""
    n = config.appearance.textures
    if n == 0:
        return []
    rng = np.random.default_rng([config.seed, 7919])
    key = hashlib.sha256(f"{config.seed}-{n}-{config.appearance.excluded_hue_deg}".encode()).hexdigest()[:12]
    folder = Path(tempfile.gettempdir()) / "ropose-textures" / key
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        path = folder / f"{i:03d}.png"
        image = _texture(rng, config.appearance.excluded_hue_deg)
        if not path.is_file():
            tmp = path.with_suffix(f".{os.getpid()}.{uuid.uuid4().hex}.tmp.png")
            cv2.imwrite(str(tmp), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
            tmp.replace(path)
        paths.append(path)
    return paths
