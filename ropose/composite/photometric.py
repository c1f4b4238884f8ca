"""Photometric effects of real cameras on a composite: exposure, colour, optics blur, sensor noise, JPEG.

Each effect has its own range and is applied with probability p. All scalar parameters are drawn
first in a fixed order (whether or not their effect fires), so switching one effect on or off does
not reshuffle the others for the same seed. The four colour effects are affine in RGB, so they
are folded into one 3x4 matrix and applied in a single cv2.transform pass.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from pydantic import Field, field_validator

from ropose.structures import Interval, IntInterval, Strict

# Rec. 709 luma rounded as in the W3C filter-effects saturate matrix.
_LUMA = np.array([0.213, 0.715, 0.072])
_MIN_BLUR_SIGMA = 0.05  # below this a Gaussian kernel is the identity at 8 bits


class PhotometricConfig(Strict):
    brightness: Interval | None = Field(default=(-0.15, 0.15), description="additive, fraction of 255")
    contrast: Interval | None = Field(default=(0.75, 1.3), description="multiplicative about the image mean")
    saturation: Interval | None = Field(default=(0.7, 1.3), description="1 = unchanged, 0 = grey")
    hue_shift_deg: Interval | None = Field(default=(-10.0, 10.0), description="rotation about the grey axis")
    blur_sigma: Interval | None = Field(default=(0.0, 1.2), description="Gaussian blur, px")
    noise_std: Interval | None = Field(default=(0.0, 6.0), description="Gaussian sensor noise, 0..255 units")
    jpeg_quality: IntInterval | None = Field(default=(40, 95), description="JPEG re-encoding quality")
    p: float = Field(default=0.8, ge=0, le=1, description="chance that each enabled effect is applied")

    @field_validator("contrast", "saturation", "blur_sigma", "noise_std")
    @classmethod
    def _non_negative(cls, v: tuple[float, float] | None) -> tuple[float, float] | None:
        if v is not None and v[0] < 0:
            raise ValueError(f"range must not be negative, got [{v[0]}, {v[1]}]")
        return v

    @field_validator("jpeg_quality")
    @classmethod
    def _quality(cls, v: tuple[int, int] | None) -> tuple[int, int] | None:
        if v is not None and not (v[0] >= 1 and v[1] <= 100):
            raise ValueError(f"JPEG quality must lie in 1..100, got [{v[0]}, {v[1]}]")
        return v


_EFFECTS = ("brightness", "contrast", "saturation", "hue_shift_deg", "blur_sigma", "noise_std", "jpeg_quality")


def _sample(rng: np.random.Generator, cfg: PhotometricConfig) -> dict[str, float]:
    """The parameters of the effects that fire this time."""
    record: dict[str, float] = {}
    for name in _EFFECTS:
        interval = getattr(cfg, name)
        if interval is None:
            continue
        fires = rng.random() < cfg.p
        if name == "jpeg_quality":
            value: float = int(rng.integers(interval[0], interval[1] + 1))
        else:
            value = float(rng.uniform(interval[0], interval[1]))
        if fires:
            record[name] = value
    return record


def _hue_saturation_matrix(saturation: float, hue_deg: float) -> np.ndarray:
    """3x3 RGB matrix: saturation about the luma grey, then a rotation about the grey axis.

    Rotating about (1,1,1) shifts the HSV hue by the angle (exactly for primaries, within ~10 %
    between them); the W3C luma-preserving hue-rotate matrix is off by a third for reds.
    """
    sat = saturation * np.eye(3) + (1 - saturation) * np.outer(np.ones(3), _LUMA)
    k = np.full(3, 1 / math.sqrt(3))
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = math.radians(hue_deg)
    hue = np.eye(3) + math.sin(a) * cross + (1 - math.cos(a)) * cross @ cross  # Rodrigues
    return hue @ sat


def _colour_matrix(rgb: np.ndarray, record: dict[str, float]) -> np.ndarray | None:
    """The 3x4 affine map of brightness, contrast, saturation and hue (in that order), or None."""
    if not any(k in record for k in ("brightness", "contrast", "saturation", "hue_shift_deg")):
        return None
    m = np.eye(4)
    b = 255.0 * record.get("brightness", 0.0)
    m[:3, 3] += b
    if "contrast" in record:
        mean = float(np.mean(cv2.mean(rgb)[:3])) + b  # the grey level the contrast pivots about
        c = record["contrast"]
        step = np.eye(4)
        step[:3, :3] *= c
        step[:3, 3] = (1 - c) * mean
        m = step @ m
    step = np.eye(4)
    step[:3, :3] = _hue_saturation_matrix(record.get("saturation", 1.0), record.get("hue_shift_deg", 0.0))
    return (step @ m)[:3]


def apply_photometric(
    rgb: np.ndarray, rng: np.random.Generator, cfg: PhotometricConfig
) -> tuple[np.ndarray, dict[str, float]]:
    """A new uint8 image with the sampled effects, and the parameters of those applied."""
    if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"image must be RGB uint8 (H,W,3), got {rgb.dtype} {rgb.shape}")
    record = _sample(rng, cfg)
    out = rgb
    matrix = _colour_matrix(rgb, record)
    if matrix is not None:
        out = cv2.transform(out, matrix)  # saturates to 0..255
    if record.get("blur_sigma", 0.0) >= _MIN_BLUR_SIGMA:
        out = cv2.GaussianBlur(out, (0, 0), record["blur_sigma"])
    if record.get("noise_std", 0.0) > 0:
        out = cv2.add(out, _noise(rng, out.shape, record["noise_std"]), dtype=cv2.CV_8U)  # rounds, saturates
    if "jpeg_quality" in record:
        out = _jpeg(out, int(record["jpeg_quality"]))
    return (out.copy() if out is rgb else out), record


def _noise(rng: np.random.Generator, shape: tuple[int, ...], std: float) -> np.ndarray:
    """Zero-mean float32 noise of the given std, Gaussian to within the Irwin-Hall approximation.

    The sum of four uniform random bytes has a near-normal shape (bounded at 3.5 sigma) and costs
    a third of numpy's normal sampler, which alone would take most of the 15 ms budget at 640x480.
    """
    n = int(np.prod(shape))
    u = np.frombuffer(rng.bytes(4 * n), np.uint8).reshape(4, *shape)
    total = u.sum(axis=0, dtype=np.int16).astype(np.float32)
    # Each byte: mean 127.5, variance (256**2 - 1) / 12.
    return (total - np.float32(510.0)) * np.float32(std / math.sqrt(4 * (256**2 - 1) / 12))


def _jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    """Re-encode through JPEG (in BGR order, so chroma subsampling hits the right channels)."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("cv2.imencode failed to encode a JPEG")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
