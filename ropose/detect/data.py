"""Detector samples: whole frames with their robot and person boxes, resized to the network input and
augmented (zoom, shift, mirror) consistently with the boxes.

Boxes come from the labels (the tight box of each instance's visible pixels). Instances without
a box, boxes of zero area and boxes outside the image are dropped and counted in `skipped`, never
an error in the middle of an epoch; frames without any instance stay in as negatives.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence

import cv2
import numpy as np
import torch

from ropose.dataset.cache import FrameCache
from ropose.dataset.frame import SplitReader
from ropose.detect.config import CLASSES, DetectAugmentConfig, DetectDataConfig
from ropose.errors import RoposeError
from ropose.structures import Box, Category, FrameKey, InstanceLabel


def label_of(category: Category) -> int:
    """torchvision's class index: 0 is the background."""
    return CLASSES.index(category) + 1


def frame_boxes(instances: Sequence[InstanceLabel], width: int, height: int, min_side: float,
                skipped: Counter[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4) xyxy boxes clipped to the image and (N,) labels of the instances worth detecting."""
    boxes, labels = [], []
    for inst in instances:
        if inst.category not in CLASSES:
            continue
        reason = _box_problem(inst.box, width, height, min_side)
        if reason:
            if skipped is not None:
                skipped[reason] += 1
            continue
        assert inst.box is not None
        boxes.append(inst.box.clip(width, height).as_xyxy())
        labels.append(label_of(inst.category))
    return np.array(boxes, dtype=np.float32).reshape(-1, 4), np.array(labels, dtype=np.int64)


def _box_problem(box: Box | None, width: int, height: int, min_side: float) -> str | None:
    if box is None:
        return "no_box"
    if not all(math.isfinite(v) for v in box.as_xyxy()):
        return "not_finite"
    clipped = box.clip(width, height)
    if clipped.area <= 0:
        return "outside" if box.area > 0 else "zero_area"
    if min(clipped.width, clipped.height) < min_side:
        return "too_thin"
    return None


def input_scale(width: int, height: int, input_size: tuple[int, int]) -> float:
    """The one scale that fits a width x height image into the (H, W) input, aspect kept."""
    return min(input_size[0] / height, input_size[1] / width)


def _affine(width: int, height: int, input_size: tuple[int, int], rng: np.random.Generator | None,
            aug: DetectAugmentConfig) -> tuple[np.ndarray, tuple[int, int], bool]:
    """2x3 image -> canvas map (edge coordinates), the canvas (w, h) and whether it mirrors."""
    s = input_scale(width, height, input_size)
    out_w, out_h = round(width * s), round(height * s)
    zoom, shift, flip = 1.0, np.zeros(2), False
    if rng is not None and aug.enabled:
        zoom = 1.0 + rng.uniform(-aug.scale, aug.scale)
        shift = rng.uniform(-aug.translation, aug.translation, size=2) * (width, height)
        flip = bool(rng.random() < aug.flip)
    cx, cy = width / 2 + shift[0], height / 2 + shift[1]
    k = s * zoom
    sx = -k if flip else k
    m = np.array([[sx, 0.0, out_w / 2 - sx * cx], [0.0, k, out_h / 2 - k * cy]])
    return m, (out_w, out_h), flip


def _warp(image: np.ndarray, m: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    # warpAffine maps centre coordinates; the matrix is in edge coordinates: shift by half a pixel
    centre = m.copy()
    centre[:, 2] += 0.5 * (m[:, 0] + m[:, 1]) - 0.5
    return cv2.warpAffine(image, centre, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=(0, 0, 0))


def fit_canvas(image: np.ndarray, input_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """An RGB image scaled to fit the (H, W) input, aspect kept, exactly as the detector's unaugmented
    frames are (training, validation and inference share it); and the (2, 3) image-to-canvas map."""
    m, size, _ = _affine(image.shape[1], image.shape[0], input_size, None, DetectAugmentConfig())
    return _warp(image, m, size), m


def canvas_to_image(boxes: torch.Tensor, m: np.ndarray) -> torch.Tensor:
    """(N, 4) xyxy canvas boxes -> image pixels through the inverse of the axis-aligned map ``m`` (its shift
    too: where rounding the canvas size bites, the image is not at the canvas's corner)."""
    scale = torch.tensor([m[0, 0], m[1, 1], m[0, 0], m[1, 1]], dtype=boxes.dtype)
    shift = torch.tensor([m[0, 2], m[1, 2], m[0, 2], m[1, 2]], dtype=boxes.dtype)
    return (boxes - shift) / scale


def warp_boxes(boxes: np.ndarray, m: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """xyxy boxes through an axis-aligned (possibly mirrored) affine map, clipped to the canvas."""
    x = boxes[:, [0, 2]] * m[0, 0] + m[0, 2]
    y = boxes[:, [1, 3]] * m[1, 1] + m[1, 2]
    out = np.stack([x.min(1), y.min(1), x.max(1), y.max(1)], axis=1)
    out[:, [0, 2]] = out[:, [0, 2]].clip(0, size[0])
    out[:, [1, 3]] = out[:, [1, 3]].clip(0, size[1])
    return out.astype(np.float32)


class DetectionDataset(torch.utils.data.Dataset):
    """Every frame of the readers; ``train`` switches augmentation on. Item i of epoch e draws from
    ``default_rng([seed, e, i])`` whatever worker loads it."""

    def __init__(self, readers: Sequence[SplitReader], cfg: DetectDataConfig, input_size: tuple[int, int],
                 train: bool, seed: int) -> None:
        self.readers, self.cfg, self.input_size = list(readers), cfg, input_size
        self.train, self.seed, self.epoch = train, seed, 0
        self.skipped: Counter[str] = Counter()
        self.keys: list[FrameKey] = []
        self.targets: list[tuple[np.ndarray, np.ndarray]] = []
        self.sizes: list[tuple[int, int]] = []
        for r, reader in enumerate(self.readers):
            for camera in reader.cameras:
                size = reader.metadata.cameras[camera]
                for index in reader.indices(camera):
                    label = reader.frame(camera, index).label
                    self.keys.append((r, camera, index))
                    self.targets.append(frame_boxes(label.instances, size.width, size.height, cfg.min_box_side,
                                                    self.skipped))
                    self.sizes.append((size.width, size.height))
        if not self.keys:
            folders = ", ".join(str(r.root) for r in self.readers) or "(no folders)"
            raise RoposeError(f"no frames to train the detector on in: {folders}")
        self.cache = FrameCache()

    def preload(self, max_bytes: int, threads: int = 2) -> bool:
        """As `PoseDataset.preload`: the frames in memory if they fit; unreadable ones left out and counted
        with ``skip_unreadable``, else the first stops the run here, before epoch 0."""
        loaded = self.cache.load(self.readers, self.keys, max_bytes, threads, skip_unreadable=self.cfg.skip_unreadable)
        if self.cfg.skip_unreadable:
            bad = self.cache.unreadable if loaded else self.cache.scan(self.readers, self.keys, threads)
            keep = [i for i, key in enumerate(self.keys) if key not in bad]
            if not keep:
                raise RoposeError(f"every frame of {', '.join(str(r.root) for r in self.readers)} is unreadable")
            self.keys = [self.keys[i] for i in keep]
            self.targets = [self.targets[i] for i in keep]
            self.sizes = [self.sizes[i] for i in keep]
        return loaded

    @property
    def unreadable(self) -> dict[FrameKey, str]:
        return self.cache.unreadable

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.keys)

    def instance_counts(self) -> dict[str, int]:
        labels = np.concatenate([t[1] for t in self.targets]) if self.targets else np.zeros(0, np.int64)
        return {c.value: int((labels == label_of(c)).sum()) for c in CLASSES}

    def image(self, i: int) -> np.ndarray:
        r, camera, index = self.keys[i]
        cached = self.cache.get(self.keys[i])
        return cached if cached is not None else self.readers[r].frame(camera, index).rgb()

    def __getitem__(self, i: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        width, height = self.sizes[i]
        rng = np.random.default_rng([self.seed, self.epoch, i]) if self.train else None
        m, size, _ = _affine(width, height, self.input_size, rng, self.cfg.augment)
        canvas = _warp(self.image(i), m, size)
        boxes, labels = self.targets[i]
        boxes = warp_boxes(boxes, m, size)
        keep = ((boxes[:, 2] - boxes[:, 0]) >= 1) & ((boxes[:, 3] - boxes[:, 1]) >= 1)  # zoomed off the canvas
        image = torch.from_numpy(np.ascontiguousarray(canvas.transpose(2, 0, 1)))  # uint8; scaled in the loop
        return image, {"boxes": torch.from_numpy(boxes[keep]), "labels": torch.from_numpy(labels[keep]),
                       "scale": torch.tensor(m[1, 1], dtype=torch.float64)}


def collate(batch: list[tuple[torch.Tensor, dict[str, torch.Tensor]]]) -> tuple[list[torch.Tensor], list[dict]]:
    return [b[0] for b in batch], [b[1] for b in batch]
