"""Chroma keying against a synthetic green screen whose true mask is known.

The screen is uneven on purpose (a gradient in brightness and hue, plus noise), as a real green
screen photo is, and the foreground includes grey, dark and saturated non-green colours.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from ropose.composite.chroma import (
    ChromaKeyConfig,
    check_key_keeps_foreground,
    composite_over,
    despill,
    key_alpha,
    mask_iou,
)
from ropose.errors import RoposeError

W, H = 320, 240
COLOURS = [(128, 128, 128), (22, 22, 28), (200, 30, 30), (40, 60, 200), (220, 200, 40), (199, 204, 214)]


def green_screen(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """An RGB image and its boolean foreground mask."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(0, 1, W), np.linspace(0, 1, H))
    bg = np.stack([10 + 25 * x, 130 + 80 * y, 50 + 30 * x * y], axis=-1)  # uneven: darker, bluer, lighter
    image = bg.copy()
    mask = np.zeros((H, W), np.uint8)
    shapes = np.zeros((H, W, 3), np.uint8)
    for i, colour in enumerate(COLOURS):
        cx, cy = 40 + 50 * i, 60 + 30 * (i % 3)
        cv2.circle(mask, (cx, cy), 18 + 2 * i, 1, -1)
        cv2.circle(shapes, (cx, cy), 18 + 2 * i, colour, -1)
    cv2.rectangle(mask, (30, 180), (290, 200), 1, -1)  # a long bar
    cv2.rectangle(shapes, (30, 180), (290, 200), (90, 90, 95), -1)
    cv2.line(mask, (20, 220), (300, 150), 1, 3)  # a thin line: speck removal must keep it
    cv2.line(shapes, (20, 220), (300, 150), (180, 40, 160), 3)
    fg = mask.astype(bool)
    image[fg] = shapes[fg]
    image += rng.normal(0, 5.0, image.shape)
    return np.clip(image, 0, 255).astype(np.uint8), fg


def edge_band(mask: np.ndarray, px: int) -> np.ndarray:
    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    m = mask.astype(np.uint8)
    return (cv2.dilate(m, k) - cv2.erode(m, k)).astype(bool)


def test_key_matches_known_mask() -> None:
    rgb, mask = green_screen()
    alpha = key_alpha(rgb, ChromaKeyConfig())
    assert alpha.dtype == np.float32 and alpha.shape == mask.shape
    assert alpha.min() >= 0.0 and alpha.max() <= 1.0
    assert mask_iou(alpha >= 0.5, mask) >= 0.98


def test_key_on_exact_sim_green_is_exact() -> None:
    rgb = np.full((H, W, 3), (0, 177, 64), np.uint8)
    cv2.rectangle(rgb, (50, 50), (150, 120), (199, 204, 214), -1)
    alpha = key_alpha(rgb, ChromaKeyConfig(soft_edge_px=0))
    assert set(np.unique(alpha)) == {0.0, 1.0}
    assert mask_iou(alpha == 1, (rgb != (0, 177, 64)).any(axis=2)) == 1.0


def test_soft_edge_ramps_only_near_the_edge() -> None:
    rgb, mask = green_screen()
    alpha = key_alpha(rgb, ChromaKeyConfig(soft_edge_px=2))
    soft = (alpha > 0) & (alpha < 1)
    assert soft.any()
    assert not (soft & ~edge_band(mask, 4)).any()


def test_composite_keeps_the_foreground_intact() -> None:
    rgb, mask = green_screen()
    alpha = key_alpha(rgb, ChromaKeyConfig())
    bg = np.full_like(rgb, (250, 20, 240))
    out = composite_over(despill(rgb, alpha), alpha, bg)
    inner = cv2.erode(mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert np.array_equal(out[inner], rgb[inner])
    outer = ~cv2.dilate(mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert np.array_equal(out[outer], bg[outer])


def test_despill_removes_the_green_fringe() -> None:
    rgb, mask = green_screen()
    rgb = cv2.GaussianBlur(rgb, (0, 0), 1.5)  # edge pixels mix foreground and screen, as a lens does
    alpha = key_alpha(rgb, ChromaKeyConfig(soft_edge_px=1.5))
    bg = np.full_like(rgb, 128)
    band = edge_band(mask, 3)

    def excess_green(image: np.ndarray) -> np.ndarray:
        img = image.astype(np.int32)
        return img[..., 1] - np.maximum(img[..., 0], img[..., 2])

    fringed = composite_over(rgb, alpha, bg)
    assert excess_green(fringed)[band].max() > 20  # the test can see a fringe at all
    clean = composite_over(despill(rgb, alpha), alpha, bg)
    assert excess_green(clean)[band].max() <= 2


def test_key_that_removes_the_foreground_is_an_error() -> None:
    rgb, mask = green_screen()
    everything = ChromaKeyConfig(hsv_low=(0, 0, 0), hsv_high=(179, 255, 255))
    alpha = key_alpha(rgb, everything)
    with pytest.raises(RoposeError, match=r"hsv_low/hsv_high.*keys away the foreground in frame 7"):
        check_key_keeps_foreground(alpha, mask, "frame 7", cfg=everything)
    assert check_key_keeps_foreground(key_alpha(rgb, ChromaKeyConfig()), mask, "frame 7") > 0.95


def test_mask_iou() -> None:
    a = np.zeros((4, 4), bool)
    assert mask_iou(a, a) == 1.0
    b = a.copy()
    b[:2] = True
    assert mask_iou(a, b) == 0.0
    c = a.copy()
    c[:1] = True
    assert mask_iou(b, c) == 0.5


@pytest.mark.parametrize(
    "update",
    [
        {"hsv_low": (90, 60, 40)},  # H above hsv_high's 85
        {"hsv_high": (180, 255, 255)},  # OpenCV H stops at 179
        {"hsv_low": (35, -1, 40)},
        {"soft_edge_px": -1.0},
        {"unknown": 1},
    ],
)
def test_config_validation(update: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        ChromaKeyConfig.model_validate(update)
