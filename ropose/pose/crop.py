"""From an instance's box to the network input: one exact affine map, kept so predictions map back.

The thesis crops the enlarged box and resizes it to the input, distorting the aspect ratio; here
the box is padded to the input's aspect ratio instead (one scale for x and y), and every
augmentation (scale, rotation, translation, mirror) is folded into the same 2x3 matrix.

Conventions. Integer coordinates are pixel centres, in the image as in the input (OpenCV's
convention, and that of the keypoint labels). A `Box` counts pixel edges as `Box.from_mask`
does: x0 is the first column, x1 the last column + 1, so a box covers the centre coordinates
[x0 - 0.5, x1 - 0.5]. Internally the maps are built in edge coordinates (pixel i spans
[i, i + 1)), where scaling about the origin is exact, and converted to centre coordinates once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from pydantic import Field

from ropose.geometry import F64
from ropose.skeleton import Skeleton
from ropose.structures import Box, InstanceLabel, Strict, Visibility

MIN_BOX_SIDE = 1.0  # px: a degenerate box (joints on one line) still gets a finite scale


class AugmentConfig(Strict):
    """Geometric training augmentation, the thesis' ranges as defaults."""

    enabled: bool = True
    scale: float = Field(default=0.1, ge=0, lt=1, description="zoom drawn from 1 +- scale")
    rotation_deg: float = Field(default=180.0, ge=0, le=180, description="rotation drawn from +- this")
    translation: float = Field(default=0.1, ge=0, description="shift drawn from +- this fraction of the box size")
    flip: float = Field(default=0.5, ge=0, le=1, description="chance of a horizontal mirror")


@dataclass(frozen=True, eq=False)
class CropTransform:
    """Image pixel -> network input pixel, both in pixel-centre coordinates.

    ``matrix`` is the 2x3 affine map, ``input_size`` the network input (H, W) and ``crop_size``
    the (w, h) in image pixels of the region the input shows (box plus padding, after zoom).
    """

    matrix: F64
    input_size: tuple[int, int]
    crop_size: tuple[float, float]

    def __post_init__(self) -> None:
        m = np.array(self.matrix, dtype=np.float64)
        if m.shape != (2, 3):
            raise ValueError(f"affine matrix must be 2x3, got {m.shape}")
        m.setflags(write=False)  # frozen means the matrix too
        object.__setattr__(self, "matrix", m)

    @property
    def inverse_matrix(self) -> F64:
        """The 2x3 map input pixel -> image pixel."""
        a_inv = np.linalg.inv(self.matrix[:, :2])
        return np.hstack([a_inv, -a_inv @ self.matrix[:, 2:]])

    def to_input(self, uv: F64) -> F64:
        return _apply(self.matrix, uv)

    def to_image(self, uv: F64) -> F64:
        return _apply(self.inverse_matrix, uv)

    def warp(self, rgb: np.ndarray) -> np.ndarray:
        """The (H, W, 3) input image; what lies outside the source image is black padding."""
        h, w = self.input_size
        return cv2.warpAffine(rgb, self.matrix, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=(0, 0, 0))

    def heatmap_matrix(self, stride: int = 4) -> F64:
        """The 2x3 map image pixel -> heatmap pixel of a network with this output stride."""
        return (_to_heatmap_3x3(stride) @ _as_3x3(self.matrix))[:2]


def _apply(matrix: F64, uv: F64) -> F64:
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    return uv @ matrix[:, :2].T + matrix[:, 2]


def _as_3x3(m: F64) -> F64:
    return np.vstack([m, [0.0, 0.0, 1.0]])


def _translate(tx: float, ty: float) -> F64:
    return np.array([[1.0, 0.0, tx], [0.0, 1.0, ty], [0.0, 0.0, 1.0]])


def _to_heatmap_3x3(stride: int) -> F64:
    # centre coordinates: x_hm = (x_in + 0.5) / stride - 0.5
    return _translate(-0.5, -0.5) @ np.diag([1.0 / stride, 1.0 / stride, 1.0]) @ _translate(0.5, 0.5)


def input_to_heatmap(uv: F64, stride: int) -> F64:
    """Input pixel -> heatmap pixel (pixel-centre convention in both)."""
    return (np.asarray(uv, dtype=np.float64) + 0.5) / stride - 0.5


def heatmap_to_input(uv: F64, stride: int) -> F64:
    return (np.asarray(uv, dtype=np.float64) + 0.5) * stride - 0.5


def enlarge_box(box: Box, factor: float, width: int, height: int) -> Box:
    """Each side moved out by ``factor`` x the box diagonal (the thesis: 0.2), clipped to the image."""
    margin = factor * math.hypot(box.width, box.height)
    grown = Box(x0=box.x0 - margin, y0=box.y0 - margin, x1=box.x1 + margin, y1=box.y1 + margin)
    return grown.clip(width, height)


def joints_boxes(keypoints: np.ndarray, seen: np.ndarray, enlarge: float, width: int, height: int) -> np.ndarray:
    """(N, 4) xyxy: each instance's box around its ``seen`` joints of (N, K, 2+) ``keypoints`` (the pixel holding
    each joint included, as `keypoint_box`), clipped to the image and grown as `enlarge_box` grows a box; all
    zero where no joint is seen. What a found pose says its box is (the mined box, the tracker's refit box)."""
    xy = keypoints[..., :2] + 0.5
    lo = np.where(seen[..., None], xy, np.inf).min(axis=1, initial=np.inf)
    hi = np.where(seen[..., None], xy, -np.inf).max(axis=1, initial=-np.inf)
    limit = np.array([width, height], np.float64)
    lo, hi = np.clip(lo, 0.0, limit), np.clip(hi, 0.0, limit)
    margin = enlarge * np.hypot(*(hi - lo).T)[:, None]
    boxes = np.concatenate([np.clip(lo - margin, 0.0, limit), np.clip(hi + margin, 0.0, limit)], axis=1)
    return np.where(seen.any(axis=1)[:, None], boxes, 0.0)


def keypoint_box(instance: InstanceLabel, width: int, height: int) -> Box | None:
    """Tight box around the joints inside the image; the label's box if fewer than two are; else None."""
    uv = instance.uv()
    inside = (instance.visibility() != Visibility.OUTSIDE) & np.isfinite(uv).all(axis=1)
    if inside.sum() >= 2:
        # centre coordinates -> the box's edge coordinates, the pixel holding each joint included
        return Box.from_points(uv[inside] + 0.5).clip(width, height)
    return instance.box


def _padded_size(box: Box, input_size: tuple[int, int]) -> tuple[float, float]:
    """(w, h) of the box grown symmetrically to the input's aspect ratio W/H."""
    h_in, w_in = input_size
    bw, bh = max(box.width, MIN_BOX_SIDE), max(box.height, MIN_BOX_SIDE)
    aspect = w_in / h_in
    return (bh * aspect, bh) if bw / bh < aspect else (bw, bw / aspect)


def _similarity(centre: tuple[float, float], scale: float, angle_deg: float, flip: bool,
                input_size: tuple[int, int]) -> F64:
    """3x3 centre-coordinate map sending the image point ``centre`` (edge coordinates) to the input's
    middle, scaled, rotated about it and then mirrored."""
    h_in, w_in = input_size
    a = math.radians(angle_deg)
    c, s = math.cos(a) * scale, math.sin(a) * scale
    linear = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    if flip:
        linear = np.diag([-1.0, 1.0, 1.0]) @ linear  # x' = W - x in edges, W - 1 - x in centres
    edge = _translate(w_in / 2, h_in / 2) @ linear @ _translate(-centre[0], -centre[1])
    return _translate(-0.5, -0.5) @ edge @ _translate(0.5, 0.5)


def _size(input_size: tuple[int, int]) -> tuple[int, int]:
    if len(input_size) != 2 or min(input_size) <= 0:
        raise ValueError(f"input size must be (H, W) with positive sides, got {input_size}")
    return int(input_size[0]), int(input_size[1])


def crop_transform(box: Box, input_size: tuple[int, int]) -> CropTransform:
    """The box, padded to the input's aspect ratio, scaled onto the (H, W) input."""
    input_size = _size(input_size)
    cw, ch = _padded_size(box, input_size)
    centre = ((box.x0 + box.x1) / 2, (box.y0 + box.y1) / 2)
    m = _similarity(centre, input_size[1] / cw, 0.0, False, input_size)
    return CropTransform(m[:2], input_size, (cw, ch))


def augmented_transform(
    box: Box, input_size: tuple[int, int], rng: np.random.Generator, aug: AugmentConfig,
    points: F64 | None = None, enlarge: float = 0.0,
) -> tuple[CropTransform, bool]:
    """`crop_transform` with random zoom, rotation, shift and mirror folded in; also whether it mirrors.

    With ``points`` (the instance's joints in the image), the crop is fitted to the rotated joints:
    their tight box in the rotated frame, each side out by ``enlarge`` x its diagonal, as
    `enlarge_box` does for an upright crop. Without them a rotated crop is the upright box turned,
    which cuts off the corners of an instance that fills it.

    All five numbers are drawn in a fixed order even where a range is zero, so changing one range
    does not reshuffle the others for the same seed.
    """
    if not aug.enabled:
        return crop_transform(box, input_size), False
    input_size = _size(input_size)
    zoom = 1.0 + rng.uniform(-aug.scale, aug.scale)
    angle = rng.uniform(-aug.rotation_deg, aug.rotation_deg)
    shift = rng.uniform(-aug.translation, aug.translation, size=2)
    flipped = bool(rng.random() < aug.flip)
    if points is not None and len(points) >= 2:
        box = _rotated_box(np.asarray(points, dtype=np.float64) + 0.5, angle, enlarge)
    cw, ch = _padded_size(box, input_size)
    centre = ((box.x0 + box.x1) / 2 + shift[0] * box.width, (box.y0 + box.y1) / 2 + shift[1] * box.height)
    m = _similarity(centre, zoom * input_size[1] / cw, angle, flipped, input_size)
    return CropTransform(m[:2], input_size, (cw / zoom, ch / zoom)), flipped


def _rotated_box(edge_points: F64, angle_deg: float, enlarge: float) -> Box:
    """The box, in image edge coordinates, whose rotation by ``angle_deg`` about its centre is the
    enlarged tight box of the rotated points: a rotated crop then frames the points as an upright
    crop frames them upright. Only its centre and size matter to `_similarity`."""
    a = math.radians(angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    turned = edge_points @ rot.T
    lo, hi = turned.min(axis=0), turned.max(axis=0)
    size = hi - lo
    margin = enlarge * math.hypot(*size)
    cx, cy = rot.T @ ((lo + hi) / 2)  # the centre, turned back into the image
    w, h = size + 2 * margin
    return Box(x0=cx - w / 2, y0=cy - h / 2, x1=cx + w / 2, y1=cy + h / 2)


def flip_keypoints(uv: F64, vis: np.ndarray, skeleton: Skeleton) -> tuple[F64, np.ndarray]:
    """Reorder keypoints after a mirror: a mirrored left wrist is where the right one belongs.

    The coordinates must already be mirrored (the transform does that); this only swaps channels,
    which is the identity for a serial arm.
    """
    perm = np.asarray(skeleton.flip_permutation())
    return np.asarray(uv)[perm], np.asarray(vis)[perm]
