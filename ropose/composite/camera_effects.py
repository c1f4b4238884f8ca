"""What cheap cameras do to a frame beyond colour and noise (`photometric`): over-exposure, a bright window behind
the scene (backlight: the camera exposes for the window, the scene goes dark and the window's glare bleeds over
it), and motion blur of what moves in a sequence. Each is off by default and drawn from its own random stream,
so switching one on leaves every other draw of the frame as it was."""

from __future__ import annotations

import math

import cv2
import numpy as np
from pydantic import Field

from ropose.structures import Interval, PositiveInterval, Strict


class OverExposure(Strict):
    p: float = Field(default=0.0, ge=0, le=1, description="chance per frame")
    gain: PositiveInterval = Field(default=(1.4, 2.2), description="every pixel times this, clipped at white")


class Backlight(Strict):
    p: float = Field(default=0.0, ge=0, le=1, description="chance per frame")
    window: Interval = Field(default=(0.25, 0.6), description="the window's width and height, share of the frame's")
    darken: Interval = Field(default=(0.35, 0.7), description="the scene's brightness times this")
    glare_px: PositiveInterval = Field(default=(8.0, 30.0), description="how far the window's light bleeds, px")


class MotionBlur(Strict):
    p: float = Field(default=0.0, ge=0, le=1, description="chance per sequence frame (random frames do not move)")
    exposure: Interval = Field(default=(0.3, 1.0), description="the shutter's share of the frame interval")


class CameraEffectsConfig(Strict):
    overexposure: OverExposure = OverExposure()
    backlight: Backlight = Backlight()
    motion_blur: MotionBlur = MotionBlur()


def apply_overexposure(image: np.ndarray, rng: np.random.Generator, cfg: OverExposure) -> tuple[np.ndarray, dict]:
    if cfg.p == 0 or rng.random() >= cfg.p:
        return image, {}
    gain = float(rng.uniform(*cfg.gain))
    return cv2.convertScaleAbs(image, alpha=gain), {"overexposure": gain}


def apply_backlight(image: np.ndarray, rng: np.random.Generator, cfg: Backlight,
                    foreground: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """A white window somewhere in the frame's background, the rest darkened, the window's glare blurred over
    its edges. ``foreground`` (the instance mask, > 0 on robots and people): the window lies behind them, so
    only its glare, not the window itself, reaches them (a window painted over a robot would leave its
    keypoints labelled visible on white)."""
    if cfg.p == 0 or rng.random() >= cfg.p:
        return image, {}
    h, w = image.shape[:2]
    ww, wh = (rng.uniform(*cfg.window, 2) * [w, h]).astype(int)
    x0, y0 = int(rng.integers(0, max(1, w - ww))), int(rng.integers(0, max(1, h - wh)))
    darken, glare = float(rng.uniform(*cfg.darken)), float(rng.uniform(*cfg.glare_px))
    window = np.zeros((h, w), np.float32)
    window[y0:y0 + wh, x0:x0 + ww] = 1.0
    spill = cv2.GaussianBlur(window, (0, 0), glare)
    light = np.maximum(window, spill)
    if foreground is not None:  # in front of the window: its glare, at most half-way to white
        light = np.where(foreground > 0, np.minimum(spill, 0.5), light)
    light = light[..., None]
    out = image.astype(np.float32) * darken * (1 - light) + 255.0 * light
    record = {"backlight": {"window": [x0, y0, x0 + int(ww), y0 + int(wh)], "darken": darken, "glare_px": glare}}
    return np.clip(out, 0, 255).astype(np.uint8), record


def line_kernel(dx: float, dy: float) -> np.ndarray | None:
    """A normalised line of length |(dx, dy)| px through the kernel's centre, or None under a pixel."""
    length = math.hypot(dx, dy)
    if length < 1.0:
        return None
    size = 2 * math.ceil(length / 2) + 1
    kernel = np.zeros((size, size), np.float32)
    c = size // 2
    for t in np.linspace(-0.5, 0.5, 4 * size):
        kernel[round(c + t * dy), round(c + t * dx)] = 1.0
    return kernel / kernel.sum()


def blur_moving(fg: np.ndarray, alpha: np.ndarray, mask: np.ndarray, velocities: dict[int, tuple[float, float]],
                rng: np.random.Generator, cfg: MotionBlur) -> tuple[np.ndarray, np.ndarray, dict]:
    """Each moving instance (mask id -> its image velocity, px per frame) smeared along its velocity times the
    shutter's share; what does not move stays sharp. The blur is centred on the frame's time, so the labels stay
    where they are."""
    if cfg.p == 0 or not velocities or rng.random() >= cfg.p:
        return fg, alpha, {}
    share = float(rng.uniform(*cfg.exposure))
    layers = {i: line_kernel(v[0] * share, v[1] * share) for i, v in velocities.items()}
    layers = {i: k for i, k in layers.items() if k is not None}
    if not layers:
        return fg, alpha, {}
    premultiplied = fg.astype(np.float32) * alpha[..., None]
    still = np.isin(mask, list(layers), invert=True).astype(np.float32) * alpha
    total_colour, total_alpha = fg.astype(np.float32) * still[..., None], still.copy()  # still holds alpha once
    for i, kernel in layers.items():
        a = alpha * (mask == i)
        total_alpha += cv2.filter2D(a, -1, kernel, borderType=cv2.BORDER_CONSTANT)
        total_colour += cv2.filter2D(premultiplied * (mask == i)[..., None], -1, kernel,
                                     borderType=cv2.BORDER_CONSTANT)
    a = np.clip(total_alpha, 0, 1)
    colour = np.where(total_alpha[..., None] > 1e-3, total_colour / np.maximum(total_alpha[..., None], 1e-3), 0)
    record = {"motion_blur": {"shutter": share, "px": {str(i): [v[0] * share, v[1] * share]
                                                       for i, v in velocities.items() if i in layers}}}
    return np.clip(colour, 0, 255).astype(np.uint8), a.astype(np.float32), record
