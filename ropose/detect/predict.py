"""Batched detector inference into the project's `Detection` type, in image pixels."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader

from ropose.dataset.cache import FrameKey
from ropose.dataset.reader import SplitReader
from ropose.detect.data import DetectDataConfig, DetectionDataset, collate, input_scale
from ropose.detect.model import CLASSES, DetectorConfig
from ropose.detect.train import load_detector, to_model_input
from ropose.runtime import autocast, resolve_device
from ropose.structures import Box, Category, Detection

MinScores = Mapping[Category, float]


def to_detections(output: dict[str, torch.Tensor], scale: float, min_scores: MinScores | None = None
                  ) -> list[Detection]:
    """One image's torchvision output (input pixels) -> detections in image pixels, each class cut at
    its ``min_scores`` (`DetectorConfig.min_scores`; None keeps what the model returned)."""
    boxes = (output["boxes"].float().cpu().numpy() / scale).astype(np.float64)
    labels = output["labels"].cpu().numpy()
    scores = output["scores"].float().clamp(0, 1).cpu().numpy()
    out = [Detection(box=Box(x0=b[0], y0=b[1], x1=b[2], y1=b[3]), category=CLASSES[int(c) - 1], score=float(s))
           for b, c, s in zip(boxes, labels, scores, strict=True) if 1 <= int(c) <= len(CLASSES)]
    return out if min_scores is None else [d for d in out if d.score >= min_scores.get(d.category, 0.0)]


@torch.no_grad()
def detect_dataset(model: nn.Module, dataset: DetectionDataset, device: torch.device, bf16: bool = True,
                   batch_size: int = 8, workers: int = 0, min_scores: MinScores | None = None
                   ) -> list[list[Detection]]:
    """Detections of every frame of an (unaugmented) dataset, in its order."""
    model.eval()
    out: list[list[Detection]] = []
    loader = DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=workers, collate_fn=collate)
    for images, targets in loader:
        with autocast(device, bf16):
            outputs = model(to_model_input(images, device))
        out += [to_detections(o, float(t["scale"]), min_scores) for o, t in zip(outputs, targets, strict=True)]
    return out


@torch.no_grad()
def detect_images(model: nn.Module, images: Sequence[np.ndarray], input_size: tuple[int, int],
                  device: torch.device, bf16: bool = True, batch_size: int = 8, min_scores: MinScores | None = None
                  ) -> list[list[Detection]]:
    """Detections of RGB uint8 images of any size (a video's frames, a user's photos)."""
    model.eval()
    out: list[list[Detection]] = []
    for start in range(0, len(images), batch_size):
        chunk = images[start : start + batch_size]
        scales = [input_scale(im.shape[1], im.shape[0], input_size) for im in chunk]
        resized = [cv2.resize(im, (round(im.shape[1] * s), round(im.shape[0] * s)), interpolation=cv2.INTER_AREA)
                   for im, s in zip(chunk, scales, strict=True)]
        tensors = [torch.from_numpy(np.ascontiguousarray(r.transpose(2, 0, 1))) for r in resized]
        with autocast(device, bf16):
            outputs = model(to_model_input(tensors, device))
        out += [to_detections(o, s, min_scores) for o, s in zip(outputs, scales, strict=True)]
    return out


def detect_frames(model: nn.Module, readers: Sequence[SplitReader], input_size: tuple[int, int],
                  device: torch.device, bf16: bool = True, batch_size: int = 8, min_scores: MinScores | None = None
                  ) -> dict[FrameKey, list[Detection]]:
    """Detections of every frame of the readers, keyed like the datasets key frames."""
    dataset = DetectionDataset(readers, DetectDataConfig(), input_size, train=False, seed=0)
    detections = detect_dataset(model, dataset, device, bf16, batch_size, min_scores=min_scores)
    return dict(zip(dataset.keys, detections, strict=True))


@dataclass
class Detector:
    """A trained detector with the settings it runs at: its input size, and each class cut at its
    own score threshold (`DetectorConfig.min_scores`). What the evaluation and the streaming app use."""

    model: nn.Module
    cfg: DetectorConfig
    device: torch.device
    bf16: bool = True
    batch_size: int = 8

    @classmethod
    def load(cls, path: Path, device: str = "auto", bf16: bool = True, batch_size: int = 8) -> Detector:
        model, cfg = load_detector(path)
        dev = resolve_device(device)
        return cls(model.to(dev).eval(), cfg, dev, bf16, batch_size)

    def images(self, images: Sequence[np.ndarray]) -> list[list[Detection]]:
        return detect_images(self.model, images, self.cfg.input_size, self.device, self.bf16, self.batch_size,
                             self.cfg.min_scores())

    def frames(self, readers: Sequence[SplitReader]) -> dict[FrameKey, list[Detection]]:
        return detect_frames(self.model, readers, self.cfg.input_size, self.device, self.bf16, self.batch_size,
                             self.cfg.min_scores())
