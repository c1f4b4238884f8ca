"""Backgrounds that replace the green screen: the user's photos, or procedural images needing no download.

Every source draws all its choices from the passed-in generator and returns, with the image, a
JSON-serialisable record of what it chose, so each frame's background can be logged and redrawn.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
from pydantic import Field, field_validator, model_validator

from ropose.composite.photos import TRAINING_PACKAGE, training_photos
from ropose.errors import ConfigError, RoposeError
from ropose.io import read_rgb
from ropose.structures import Interval, Strict

IMAGE_SUFFIXES = frozenset({".jpg", ".jpeg", ".png"})
KEY_GREEN = (0, 177, 64)  # the sim's chroma green (sim.appearance.background_rgb)
KEY_GUARD = 32  # procedural pixels closer than this (per channel) to the key green are pushed away
Record = dict[str, object]


class BackgroundConfig(Strict):
    folder: str | None = Field(default=None, description="folder of jpg/jpeg/png images, searched recursively")
    procedural: bool = True
    folder_weight: float = Field(default=0.5, ge=0, le=1, description="chance of the folder when both are on")
    package_photos: float = Field(default=0.0, ge=0, le=1, description="chance of one of scikit-image's photos "
                                  "(ropose.composite.photos.TRAINING_PHOTOS): real scenes beside the procedural "
                                  "images; the folder, if set, keeps folder_weight and procedural takes the rest")
    scale: Interval = Field(default=(1.0, 1.6), description="random zoom of the covering size before the crop")

    @field_validator("scale")
    @classmethod
    def _positive_scale(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] <= 0:
            raise ValueError(f"scale must be positive, got {v[0]}")
        return v

    @model_validator(mode="after")
    def _shares_fit(self) -> BackgroundConfig:
        folder = self.folder_weight if self.folder is not None else 0.0
        if self.package_photos > 0 and self.procedural and folder + self.package_photos > 1 + 1e-9:
            raise ValueError(f"folder_weight {self.folder_weight} + package_photos {self.package_photos} > 1: "
                             "nothing would be left for the procedural backgrounds")
        return self


class BackgroundSource(Protocol):
    def sample(self, rng: np.random.Generator, width: int, height: int) -> tuple[np.ndarray, Record]:
        """An RGB uint8 (height, width, 3) image and a JSON-serialisable record of what was chosen."""
        ...


# ---- the user's images -----------------------------------------------------------------------


class FolderBackgrounds:
    """Random images of a folder (recursive), randomly zoomed and cropped to the frame size."""

    def __init__(self, folder: Path, scale: tuple[float, float] = (1.0, 1.6), files: Sequence[str] | None = None,
                 source: str = "folder") -> None:
        self.folder = Path(folder)
        self.scale = scale
        self.source = source  # the record's name for it: the user's folder, or a package's photos
        if not self.folder.is_dir():
            raise RoposeError(f"background folder {self.folder} does not exist (composite.backgrounds.folder)")
        if files is not None:  # chosen files of a folder that holds other things too (a package's data)
            self.files = sorted(files)
            return
        # Sorted relative paths: the same seed draws the same file on every machine. Dot files are
        # skipped: macOS leaves '._name.jpg' companions that are not images.
        self.files = sorted(
            p.relative_to(self.folder).as_posix()
            for p in self.folder.rglob("*")
            if p.suffix.lower() in IMAGE_SUFFIXES and not p.name.startswith(".") and p.is_file()
        )
        if not self.files:
            what = "is empty" if not any(self.folder.iterdir()) else "holds no .jpg, .jpeg or .png images"
            raise RoposeError(f"background folder {self.folder} {what} (composite.backgrounds.folder)")

    def sample(self, rng: np.random.Generator, width: int, height: int) -> tuple[np.ndarray, Record]:
        name = self.files[int(rng.integers(len(self.files)))]
        image = read_rgb(self.folder / name)  # DataError naming the file if it is corrupt
        zoom = float(rng.uniform(*self.scale))
        out, crop = _zoom_crop(image, rng, width, height, zoom)
        h, w = image.shape[:2]
        return out, {"source": self.source, "file": name, "image_size": [w, h], "scale": zoom, "crop": crop}


def _zoom_crop(
    image: np.ndarray, rng: np.random.Generator, width: int, height: int, zoom: float
) -> tuple[np.ndarray, list[int]]:
    """Scale so the image just covers (width, height) (up or down, aspect kept), zoom by `zoom`, crop.

    The crop box is chosen in source pixels and only that part is resized: big photos stay cheap.
    """
    h, w = image.shape[:2]
    factor = max(width / w, height / h) * max(zoom, 1e-6)
    cw, ch = min(w, max(1, round(width / factor))), min(h, max(1, round(height / factor)))
    x0, y0 = int(rng.integers(w - cw + 1)), int(rng.integers(h - ch + 1))
    roi = image[y0 : y0 + ch, x0 : x0 + cw]
    interp = cv2.INTER_AREA if cw > width else cv2.INTER_LINEAR
    out = cv2.resize(roi, (width, height), interpolation=interp)
    return np.ascontiguousarray(out), [x0, y0, x0 + cw, y0 + ch]


# ---- procedural images -----------------------------------------------------------------------

ImageGenerator = Callable[[np.random.Generator, int, int], np.ndarray]


def _colours(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) float32 RGB: anything from saturated to grey, never near the key green."""
    vivid = rng.uniform(0, 255, (n, 3))
    grey = rng.uniform(15, 240, (n, 1))
    c = grey + rng.uniform(0, 1, (n, 1)) ** 1.5 * (vivid - grey)  # muted colours are the common case
    near = np.abs(c - KEY_GREEN).max(axis=1) < 2 * KEY_GUARD
    c[near, 0] += 3 * KEY_GUARD
    return np.clip(c, 0, 255).astype(np.float32)


def _palette_lut(rng: np.random.Generator, n_colours: int) -> np.ndarray:
    """(256, 3) uint8 colour ramp through n random colours, indexed by a uint8 value image."""
    stops = _colours(rng, n_colours)
    t = np.linspace(0, n_colours - 1, 256)
    lut = np.stack([np.interp(t, np.arange(n_colours), stops[:, c]) for c in range(3)], axis=1)
    return lut.astype(np.uint8)


def _to_u8(t: np.ndarray) -> np.ndarray:
    """Stretch a float field to 0..255."""
    return cv2.normalize(t, None, 0, 255, cv2.NORM_MINMAX, cv2.CV_8U)


def _grid(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    return np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))


def _rotated_grid(rng: np.random.Generator, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    x, y = _grid(width, height)
    a = rng.uniform(0, np.pi)
    c, s = np.float32(np.cos(a)), np.float32(np.sin(a))
    return x * c + y * s, y * c - x * s


def _value_noise(rng: np.random.Generator, width: int, height: int, octaves: int, cells: float) -> np.ndarray:
    """Multi-octave value noise: random grids upsampled (bicubic) and summed with halving weights."""
    total = np.zeros((height, width), np.float32)
    amplitude = 1.0
    for _ in range(octaves):
        gw = max(2, round(cells))
        gh = max(2, round(cells * height / width))
        grid = rng.random((gh, gw), dtype=np.float32)
        total += amplitude * cv2.resize(grid, (width, height), interpolation=cv2.INTER_CUBIC)
        amplitude *= 0.5
        cells *= 2.0
    return total


def gradient(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A smooth linear or radial gradient through 2-3 colours."""
    x, y = _grid(width, height)
    if rng.random() < 0.5:
        a = rng.uniform(0, 2 * np.pi)
        t = x * np.float32(np.cos(a)) + y * np.float32(np.sin(a))
    else:
        cx, cy = rng.uniform(0, width), rng.uniform(0, height)
        t = cv2.magnitude(x - np.float32(cx), y - np.float32(cy))
    lut = _palette_lut(rng, int(rng.integers(2, 4)))
    return np.take(lut, _to_u8(t), axis=0)


def value_noise(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """Perlin-like multi-octave noise through a random colour ramp (clouds, stone, stains)."""
    t = _value_noise(rng, width, height, int(rng.integers(3, 6)), rng.uniform(2, 8))
    return np.take(_palette_lut(rng, int(rng.integers(2, 5))), _to_u8(t), axis=0)


_SHAPES = ("rectangle", "circle", "ellipse", "line", "polygon")


def _draw_ids(rng: np.random.Generator, width: int, height: int, n: int, size: tuple[float, float]) -> np.ndarray:
    """A uint8 label image of n random overlapping shapes (ids 1..n, 0 = background), drawn in order."""
    ids = np.zeros((height, width), np.uint8)
    diag = float(np.hypot(width, height))
    for i in range(1, n + 1):
        kind = _SHAPES[int(rng.integers(len(_SHAPES)))]
        cx, cy = int(rng.integers(width)), int(rng.integers(height))
        r = max(2, int(diag * rng.uniform(*size)))
        if kind == "rectangle":
            w2, h2 = int(r * rng.uniform(0.3, 1)), int(r * rng.uniform(0.3, 1))
            cv2.rectangle(ids, (cx - w2, cy - h2), (cx + w2, cy + h2), i, -1)
        elif kind == "circle":
            cv2.circle(ids, (cx, cy), r // 2, i, -1)
        elif kind == "ellipse":
            axes = (r // 2, max(1, int(r * rng.uniform(0.1, 0.5))))
            cv2.ellipse(ids, (cx, cy), axes, rng.uniform(0, 180), 0, 360, i, -1)
        elif kind == "line":
            end = (cx + int(rng.integers(-r, r + 1)) * 2, cy + int(rng.integers(-r, r + 1)) * 2)
            cv2.line(ids, (cx, cy), end, i, int(rng.integers(1, 12)))
        else:
            pts = np.array([cx, cy]) + rng.uniform(-r, r, (int(rng.integers(3, 8)), 2))
            cv2.fillPoly(ids, [pts.astype(np.int32)], i)
    return ids


def shapes(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """Flat-coloured rectangles, circles, ellipses, lines and polygons on a plain ground."""
    n = int(rng.integers(8, 30))
    ids = _draw_ids(rng, width, height, n, (0.03, 0.25))
    return np.take(_colours(rng, n + 1).astype(np.uint8), ids, axis=0)


def checker(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A rotated two-colour checkerboard."""
    u, v = _rotated_grid(rng, width, height)
    cell = np.float32(rng.uniform(8, 90))
    parity = (np.floor(u / cell) + np.floor(v / cell)).astype(np.int32) & 1
    return np.take(_colours(rng, 2).astype(np.uint8), parity, axis=0)


def stripes(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """Rotated stripes cycling through 2-4 colours."""
    u, _ = _rotated_grid(rng, width, height)
    k = int(rng.integers(2, 5))
    band = np.floor(u / np.float32(rng.uniform(4, 60))).astype(np.int32) % k
    return np.take(_colours(rng, k).astype(np.uint8), band, axis=0)


def tiles(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """Bricks or tiles in shades of one colour with mortar lines (floors, walls)."""
    tw, th = rng.uniform(20, 120), rng.uniform(10, 80)
    mortar = rng.uniform(1, 4)
    offset = tw * rng.uniform(0, 1)  # odd rows shifted: running bond, or stacked when near 0
    # Rows depend on y only and columns on x and the row's parity: 1D maps, broadcast at the end.
    y, x = np.arange(height), np.arange(width)
    row = (y // th).astype(np.intp)
    odd = (row & 1).astype(bool)[:, None]
    col = np.where(odd, ((x + offset) // tw).astype(np.intp)[None], (x // tw).astype(np.intp)[None])
    joint_x = np.where(odd, (np.mod(x + offset, tw) < mortar)[None], (np.mod(x, tw) < mortar)[None])
    joint = joint_x | (np.mod(y, th) < mortar)[:, None]
    n_cols = int(width / tw) + 3
    base, mortar_colour = _colours(rng, 2)
    shades = np.clip(base * rng.uniform(0.75, 1.25, ((int(height / th) + 2) * n_cols, 1)), 0, 255).astype(np.uint8)
    out = np.take(shades, row[:, None] * n_cols + col, axis=0)
    out[joint] = mortar_colour.astype(np.uint8)
    return out


def _shifted(ids: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """ids moved by (dx, dy) pixels, zeros where nothing moved in."""
    h, w = ids.shape
    out = np.zeros_like(ids)
    out[max(dy, 0) : h + min(dy, 0), max(dx, 0) : w + min(dx, 0)] = ids[
        max(-dy, 0) : h + min(-dy, 0), max(-dx, 0) : w + min(-dx, 0)
    ]
    return out


def clutter(rng: np.random.Generator, width: int, height: int) -> np.ndarray:
    """A busy workshop: many overlapping shapes, each shaded, casting soft shadows, under uneven light."""
    n = int(rng.integers(40, 120))
    ids = _draw_ids(rng, width, height, n, (0.02, 0.15))
    x, y = _grid(width, height)
    x /= np.float32(width)
    y /= np.float32(height)
    # Per shape a linear shading ramp, equal to 1 near the middle of the frame.
    gx, gy = (rng.uniform(-0.6, 0.6, n + 1).astype(np.float32) for _ in range(2))
    shade = np.take(1 - 0.5 * (gx + gy), ids) + np.take(gx, ids) * x + np.take(gy, ids) * y
    # Drop shadows: pixels of a shape that a later-drawn (higher) shape covers when moved towards the light.
    dx, dy = (int(v) for v in rng.integers(-10, 11, 2))
    covered = (_shifted(ids, dx, dy) > ids).view(np.uint8)
    shadow = cv2.GaussianBlur(covered * np.uint8(255), (0, 0), 3.0)  # uint8 blur: several times faster
    light = _value_noise(rng, width, height, 1, rng.uniform(1.5, 3))  # low-frequency, about 0..1
    gain = shade * (1 - shadow * np.float32(0.5 / 255)) * (0.6 + 0.6 * light)
    colours = _colours(rng, n + 1).astype(np.uint8)
    return cv2.multiply(np.take(colours, ids, axis=0), cv2.merge([gain, gain, gain]), dtype=cv2.CV_8U)


GENERATORS: dict[str, ImageGenerator] = {
    "gradient": gradient,
    "value_noise": value_noise,
    "shapes": shapes,
    "checker": checker,
    "stripes": stripes,
    "tiles": tiles,
    "clutter": clutter,
}


def avoid_key_green(rgb: np.ndarray) -> np.ndarray:
    """Push pixels near the chroma green away from it (in place), so a background never reads as screen."""
    low = tuple(max(c - KEY_GUARD + 1, 0) for c in KEY_GREEN)
    high = tuple(min(c + KEY_GUARD - 1, 255) for c in KEY_GREEN)
    near = cv2.inRange(rgb, low, high) > 0  # every channel closer than KEY_GUARD
    if near.any():
        rgb[near, 0] = np.minimum(rgb[near, 0].astype(np.int32) + 3 * KEY_GUARD, 255).astype(np.uint8)
    return rgb


class ProceduralBackgrounds:
    """Built-in images from GENERATORS (or a subset), each redrawn exactly from the recorded seed."""

    def __init__(self, kinds: Sequence[str] | None = None) -> None:
        self.kinds = list(kinds) if kinds is not None else sorted(GENERATORS)
        unknown = [k for k in self.kinds if k not in GENERATORS]
        if unknown or not self.kinds:
            raise ConfigError(f"composite.backgrounds: unknown procedural kinds {unknown}; known: {sorted(GENERATORS)}")

    def sample(self, rng: np.random.Generator, width: int, height: int) -> tuple[np.ndarray, Record]:
        kind = self.kinds[int(rng.integers(len(self.kinds)))]
        seed = int(rng.integers(2**63))
        image = GENERATORS[kind](np.random.default_rng(seed), width, height)
        return avoid_key_green(np.ascontiguousarray(image)), {"source": "procedural", "kind": kind, "seed": seed}


# ---- mixing ----------------------------------------------------------------------------------


class MixedBackgrounds:
    """One of several sources per draw, with the given weights (the record says which)."""

    def __init__(self, sources: Sequence[BackgroundSource], weights: Sequence[float]) -> None:
        w = np.asarray(weights, dtype=np.float64)
        if len(sources) == 0 or w.shape != (len(sources),) or (w < 0).any() or w.sum() <= 0:
            raise ValueError(f"need one non-negative weight per source and a positive sum, got {list(weights)}")
        self.sources = list(sources)
        self.p = w / w.sum()

    def sample(self, rng: np.random.Generator, width: int, height: int) -> tuple[np.ndarray, Record]:
        i = int(rng.choice(len(self.sources), p=self.p))
        return self.sources[i].sample(rng, width, height)


def make_backgrounds(cfg: BackgroundConfig, root: Path | None = None) -> BackgroundSource:
    """The configured source: the folder (relative to root unless absolute), scikit-image's photos, procedural
    images, or a mix."""
    sources: list[BackgroundSource] = []
    weights: list[float] = []
    if cfg.folder is not None:
        folder = Path(cfg.folder)
        if not folder.is_absolute() and root is not None:
            folder = root / folder
        sources.append(FolderBackgrounds(folder, cfg.scale))
        weights.append(cfg.folder_weight)
    if cfg.package_photos > 0:
        photo_dir, names = training_photos()
        sources.append(FolderBackgrounds(photo_dir, cfg.scale, files=names, source=TRAINING_PACKAGE))
        weights.append(cfg.package_photos)
    if cfg.procedural:
        sources.append(ProceduralBackgrounds())
        weights.append(max(0.0, 1.0 - sum(weights)))  # the rest; never below 0 by rounding
    if not sources:
        raise ConfigError("composite.backgrounds: neither a folder nor procedural backgrounds are enabled")
    return sources[0] if len(sources) == 1 else MixedBackgrounds(sources, weights)
