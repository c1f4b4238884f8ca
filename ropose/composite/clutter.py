"""Other robots pasted behind or in front of the target: cut from other frames, labelled as instances.

A robot pasted in front hides what it covers: the covered keypoints of every instance below it
turn OCCLUDED, their mask pixels go to the pasted robot, and their boxes shrink to what stays
visible. A robot pasted behind shows only where the frame had background.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import cv2
import numpy as np
from pydantic import Field

from ropose.dataset.schema import OCCLUDER_ID, next_instance_id
from ropose.structures import (
    Box,
    Category,
    CountInterval,
    FrameLabel,
    InstanceLabel,
    Interval,
    KeypointLabel,
    Strict,
    Visibility,
)


class ClutterConfig(Strict):
    probability: float = Field(default=0.3, ge=0, le=1, description="chance a frame gets pasted robots")
    split_probability: dict[str, Annotated[float, Field(ge=0, le=1)]] = Field(
        default_factory=dict,
        description="per-split override of probability, e.g. {train: 0.7}: more pasted robots to learn "
                    "from, while val and test keep `probability` and stay comparable across runs")
    count: CountInterval = (1, 2)
    scale: Interval = Field(default=(0.5, 1.2), description="size relative to the robot as cut")
    front_probability: float = Field(default=0.4, ge=0, le=1, description="in front of the target vs behind")

    def probability_for(self, split: str) -> float:
        return self.split_probability.get(split, self.probability)


@dataclass(frozen=True)
class Cutout:
    """A robot cut from a frame: pixels, alpha and its label, in the crop's coordinates."""

    rgb: np.ndarray
    alpha: np.ndarray  # float32 (h, w)
    instance: InstanceLabel
    source: str


def cut_instance(rgb: np.ndarray, mask: np.ndarray, instance: InstanceLabel, source: str) -> Cutout | None:
    """The instance's visible pixels, cropped to its box; None if it shows no pixel."""
    if instance.box is None:
        return None
    b = instance.box
    x0, y0, x1, y1 = int(b.x0), int(b.y0), int(b.x1), int(b.y1)
    alpha = (mask[y0:y1, x0:x1] == instance.instance_id).astype(np.float32)
    moved = [k.model_copy(update={"u": k.u - x0, "v": k.v - y0})
             for k in instance.keypoints]
    return Cutout(rgb[y0:y1, x0:x1].copy(), alpha, instance.model_copy(update={"keypoints": moved}), source)


@dataclass(frozen=True)
class Placement:
    scale: float
    x: float  # where the cutout's top-left corner lands
    y: float
    front: bool


def sample_placement(rng: np.random.Generator, cut: Cutout, width: int, height: int, cfg: ClutterConfig) -> Placement:
    scale = float(rng.uniform(*cfg.scale))
    h, w = cut.alpha.shape
    # the cutout's centre lands anywhere in the image
    cx, cy = rng.uniform(0, width), rng.uniform(0, height)
    front = bool(rng.random() < cfg.front_probability)
    return Placement(scale, float(cx - w * scale / 2), float(cy - h * scale / 2), front)


def _warp(cut: Cutout, p: Placement, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    m = np.array([[p.scale, 0.0, p.x], [0.0, p.scale, p.y]])
    rgb = cv2.warpAffine(cut.rgb, m, (width, height), flags=cv2.INTER_LINEAR, borderValue=0)
    alpha = cv2.warpAffine(cut.alpha, m, (width, height), flags=cv2.INTER_LINEAR, borderValue=0.0)
    return rgb, alpha


def _covered(alpha: np.ndarray, u: float, v: float) -> bool:
    h, w = alpha.shape
    c, r = round(u), round(v)
    return 0 <= c < w and 0 <= r < h and alpha[r, c] > 0.5


def paste(
    image: np.ndarray, mask: np.ndarray, label: FrameLabel, cut: Cutout, p: Placement,
    instance_id: int | None = None,
) -> tuple[np.ndarray, np.ndarray, FrameLabel]:
    """Paste ``cut`` into the frame; returns the new image, mask and label (with the new instance). Its id is
    ``instance_id`` (a sequence's clutter keeps one id over its frames: ids are track ids there), or one above
    every id in the mask and the label (an instance without pixels still holds its id)."""
    h, w = mask.shape
    rgb, alpha = _warp(cut, p, w, h)
    if not p.front:
        alpha = alpha * (mask == 0)  # behind: only where the frame showed background
    a = alpha[:, :, None]
    image = (image.astype(np.float32) * (1 - a) + rgb.astype(np.float32) * a).round().astype(np.uint8)
    taken = {i.instance_id for i in label.instances}
    new_id = max(next_instance_id(mask), max(taken, default=0) + 1)
    if instance_id is not None:
        if instance_id in taken or instance_id == OCCLUDER_ID or bool((mask == instance_id).any()):
            raise ValueError(f"paste: instance id {instance_id} is taken in frame {label.frame}")
        new_id = instance_id
    cover = alpha > 0.5
    before = mask.copy()
    mask = np.where(cover, np.uint8(new_id), mask).astype(np.uint8)

    instances = []
    for inst in label.instances:
        if p.front:
            inst = _occlude(inst, alpha, mask)
        instances.append(inst)
    pasted = _moved_instance(cut.instance, p, new_id, w, h, None if p.front else before)
    pasted = pasted.model_copy(update={"box": Box.from_mask(mask == new_id)})
    if pasted.box is not None:
        instances.append(pasted)
    else:
        mask[mask == new_id] = 0
    clutter = [*label.provenance.get("clutter", []),
               {"source": cut.source, "scale": p.scale, "x": p.x, "y": p.y, "front": p.front,
                "instance_id": new_id if pasted.box is not None else None}]
    return image, mask, label.model_copy(update={"instances": instances,
                                                  "provenance": {**label.provenance, "clutter": clutter}})


def _occlude(inst: InstanceLabel, alpha: np.ndarray, mask: np.ndarray) -> InstanceLabel:
    keypoints = [
        k.model_copy(update={"visibility": Visibility.OCCLUDED})
        if k.visibility == Visibility.VISIBLE and _covered(alpha, k.u, k.v) else k
        for k in inst.keypoints
    ]
    return inst.model_copy(update={"keypoints": keypoints, "box": Box.from_mask(mask == inst.instance_id)})


def _moved_instance(inst: InstanceLabel, p: Placement, new_id: int, w: int, h: int,
                    foreground: np.ndarray | None) -> InstanceLabel:
    keypoints: list[KeypointLabel] = []
    for k in inst.keypoints:
        u, v = k.u * p.scale + p.x, k.v * p.scale + p.y
        vis = k.visibility
        if not (0 <= u < w and 0 <= v < h):
            vis = Visibility.OUTSIDE
        elif vis == Visibility.OUTSIDE and k.camera is not None and k.camera[2] > 0:
            vis = Visibility.OCCLUDED  # off the donor's image, in front of its camera: here in the image, unseen
        elif vis == Visibility.VISIBLE and foreground is not None and foreground[int(v), int(u)] > 0:
            vis = Visibility.OCCLUDED  # behind the frame's own instances
        # a pasted robot is not in this camera's 3D frame: only its 2D label is true
        keypoints.append(k.model_copy(update={"u": u, "v": v, "visibility": vis, "world": None, "camera": None}))
    return inst.model_copy(update={"instance_id": new_id, "keypoints": keypoints, "category": Category.ROBOT})
