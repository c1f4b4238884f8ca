"""Chroma keying: an alpha matte from the green screen, despill, and alpha compositing.

The key works in OpenCV HSV so that one range covers the exact sim green as well as the uneven,
noisy green of a real green-screen photo. The hard key is cleaned of specks and then softened
with a distance ramp, so a threshold at 0.5 gives back exactly the hard key.
"""

from __future__ import annotations

import cv2
import numpy as np
from pydantic import Field, field_validator, model_validator

from ropose.errors import RoposeError
from ropose.structures import Strict

HSV_MAX = (179, 255, 255)  # OpenCV's 8-bit HSV: H in 0..179, S and V in 0..255
DESPILL_BAND_PX = 2  # despill also this far into alpha == 1, where spill still tints real photos


class ChromaKeyConfig(Strict):
    hsv_low: tuple[int, int, int] = Field(default=(35, 60, 40), description="lowest keyed HSV (OpenCV units)")
    hsv_high: tuple[int, int, int] = Field(default=(85, 255, 255), description="highest keyed HSV (OpenCV units)")
    soft_edge_px: float = Field(default=1.0, ge=0, description="alpha ramp on each side of the key edge; 0 = hard")
    despill: bool = True
    speck_px: int = Field(default=4, ge=0, description="key-noise blobs (or holes) smaller than this are dropped")

    @field_validator("hsv_low", "hsv_high")
    @classmethod
    def _hsv_range(cls, v: tuple[int, int, int]) -> tuple[int, int, int]:
        for value, top, name in zip(v, HSV_MAX, "HSV", strict=True):
            if not 0 <= value <= top:
                raise ValueError(f"{name} = {value} is outside OpenCV's 0..{top}")
        return v

    @model_validator(mode="after")
    def _low_below_high(self) -> ChromaKeyConfig:
        for lo, hi, name in zip(self.hsv_low, self.hsv_high, "HSV", strict=True):
            if lo > hi:
                raise ValueError(f"hsv_low {name} = {lo} is above hsv_high {name} = {hi}")
        return self


def _check_rgb(rgb: np.ndarray, what: str = "image") -> None:
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"{what} must be RGB uint8 (H,W,3), got {rgb.dtype} {rgb.shape}")


def hard_key(rgb: np.ndarray, cfg: ChromaKeyConfig) -> np.ndarray:
    """Boolean (H,W) foreground: not in the green range, with specks and pinholes removed."""
    _check_rgb(rgb)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    fg = cv2.inRange(hsv, cfg.hsv_low, cfg.hsv_high) == 0
    if cfg.speck_px > 1:
        # Connected components, not a morphological opening: thin parts of the arm survive.
        fg = _drop_small(fg, cfg.speck_px)
        fg = ~_drop_small(~fg, cfg.speck_px)
    return fg


def _drop_small(mask: np.ndarray, min_px: int) -> np.ndarray:
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.view(np.uint8), connectivity=8)
    keep = stats[:, cv2.CC_STAT_AREA] >= min_px
    keep[0] = False  # label 0 is the complement of the mask
    return keep[labels] if n > 1 else mask


def key_alpha(rgb: np.ndarray, cfg: ChromaKeyConfig) -> np.ndarray:
    """Float32 (H,W) alpha in [0,1], 1 = foreground; alpha >= 0.5 is exactly the hard key."""
    fg = hard_key(rgb, cfg)
    if cfg.soft_edge_px == 0:
        return fg.astype(np.float32)
    fg8 = fg.view(np.uint8)
    inside = cv2.distanceTransform(fg8, cv2.DIST_L2, 5)  # fg pixels: distance to the nearest bg pixel
    outside = cv2.distanceTransform(1 - fg8, cv2.DIST_L2, 5)
    # Signed distance to the edge between pixel centres: +-0.5 for the pixels either side of it.
    signed = np.where(fg, inside - 0.5, 0.5 - outside)
    return np.clip(0.5 + signed / (2.0 * cfg.soft_edge_px), 0.0, 1.0).astype(np.float32)


def despill(rgb: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Green limited to max(R, B) where alpha < 1 and a few pixels inside, so no green fringe survives."""
    _check_rgb(rgb)
    band = (alpha < 1.0).astype(np.uint8)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * DESPILL_BAND_PX + 1,) * 2)
    band = cv2.dilate(band, kernel).astype(bool)
    out = rgb.copy()
    limit = np.maximum(rgb[..., 0], rgb[..., 2])
    out[..., 1] = np.where(band, np.minimum(rgb[..., 1], limit), rgb[..., 1])
    return out


def composite_over(fg_rgb: np.ndarray, alpha: np.ndarray, bg_rgb: np.ndarray) -> np.ndarray:
    """fg * alpha + bg * (1 - alpha), rounded to uint8."""
    _check_rgb(fg_rgb, "foreground")
    _check_rgb(bg_rgb, "background")
    if fg_rgb.shape != bg_rgb.shape or alpha.shape != fg_rgb.shape[:2]:
        raise ValueError(f"shapes differ: foreground {fg_rgb.shape}, alpha {alpha.shape}, background {bg_rgb.shape}")
    a = np.ascontiguousarray(np.clip(alpha, 0.0, 1.0), dtype=np.float32)
    return cv2.blendLinear(fg_rgb, bg_rgb, a, 1.0 - a)  # one rounded pass, ~7x faster than numpy floats


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two boolean masks; 1.0 if both are empty."""
    if a.shape != b.shape:
        raise ValueError(f"mask shapes differ: {a.shape} vs {b.shape}")
    a, b = a.astype(bool), b.astype(bool)
    union = int(np.count_nonzero(a | b))
    return 1.0 if union == 0 else int(np.count_nonzero(a & b)) / union


def check_key_keeps_foreground(
    alpha: np.ndarray,
    expected_foreground: np.ndarray,
    source: str,
    min_fraction: float = 0.05,
    cfg: ChromaKeyConfig | None = None,
) -> float:
    """Fraction of the expected foreground that the key keeps; RoposeError when (almost) none is.

    A key range that swallows the robot (a greenish robot colour, or a sim background colour the
    range does not match the way it was tuned for) would silently produce empty composites.
    """
    expected = expected_foreground.astype(bool)
    n_expected = int(np.count_nonzero(expected))
    if n_expected == 0:
        return 1.0
    kept = int(np.count_nonzero((alpha >= 0.5) & expected)) / n_expected
    if kept < min_fraction:
        ranges = f" ({cfg.hsv_low}..{cfg.hsv_high})" if cfg is not None else ""
        raise RoposeError(
            f"the chroma key keeps only {kept:.1%} of the {n_expected} foreground pixels of the mask: "
            f"the green range composite.chroma hsv_low/hsv_high{ranges} keys away the foreground in {source} "
            "(is the robot colour inside the range, or does sim.appearance.background_rgb differ from the key?)"
        )
    return kept
