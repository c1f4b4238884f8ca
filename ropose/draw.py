"""Drawing labels and predictions on images (contact sheets, debugging); Rerun does the interactive view."""

from __future__ import annotations

import cv2
import numpy as np

from ropose.skeleton import get_skeleton
from ropose.structures import FrameLabel, Visibility

_BOX_COLOURS = {"robot": (255, 80, 40), "person": (40, 160, 255)}


def draw_label(rgb: np.ndarray, label: FrameLabel, thickness: int = 1) -> np.ndarray:
    """Boxes, skeleton edges and keypoints of every instance; occluded keypoints hollow, outside ones omitted."""
    out = rgb.copy()
    for inst in label.instances:
        skeleton = get_skeleton(inst.skeleton)
        colour = _BOX_COLOURS.get(inst.category.value, (255, 255, 255))
        if inst.box is not None:
            b = inst.box
            cv2.rectangle(out, (int(b.x0), int(b.y0)), (int(b.x1) - 1, int(b.y1) - 1), colour, thickness)
        uv, vis = inst.uv(), inst.visibility()
        for a, c in skeleton.edges:
            if vis[a] != Visibility.OUTSIDE and vis[c] != Visibility.OUTSIDE:
                cv2.line(out, _pt(uv[a]), _pt(uv[c]), colour, thickness, cv2.LINE_AA)
        for i, (p, v) in enumerate(zip(uv, vis, strict=True)):
            if v == Visibility.OUTSIDE:
                continue
            kc = skeleton.colors[i] if skeleton.colors else colour
            cv2.circle(out, _pt(p), 2 + thickness, kc, -1 if v == Visibility.VISIBLE else thickness, cv2.LINE_AA)
    return out


def _pt(p: np.ndarray) -> tuple[int, int]:
    return round(float(p[0])), round(float(p[1]))


def contact_sheet(images: list[np.ndarray], cols: int, tile_width: int) -> np.ndarray:
    """Images resized to one tile width and laid out in a grid (blank tiles fill the last row)."""
    if not images:
        raise ValueError("contact sheet of no images")
    h, w = images[0].shape[:2]
    tile_h = max(1, round(h * tile_width / w))
    tiles = [cv2.resize(im, (tile_width, tile_h), interpolation=cv2.INTER_AREA) for im in images]
    rows = -(-len(tiles) // cols)
    tiles += [np.zeros_like(tiles[0])] * (rows * cols - len(tiles))
    return np.vstack([np.hstack(tiles[r * cols : (r + 1) * cols]) for r in range(rows)])
