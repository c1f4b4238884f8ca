"""Batched detector inference into the project's `Detection` type, in image pixels.

Test-time views (`DetectorConfig.flip_test`, `test_scales`): each image also runs mirrored and at
other input sizes; every view's boxes map back to the image and `fuse_views` merges them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torchvision.ops import batched_nms, box_iou

from ropose.dataset.frame import SplitReader
from ropose.detect.config import CLASSES, DetectDataConfig, DetectorConfig
from ropose.detect.data import DetectionDataset, canvas_to_image, fit_canvas
from ropose.detect.model import input_size, load_detector, score_threshold, to_model_input
from ropose.instances import Instances
from ropose.runtime import EXPORTED_RUNTIMES, autocast, bf16_supported, resolve_device, resolve_runtime
from ropose.shipped import DETECTOR, shipped_model
from ropose.structures import Box, Category, Detection, FrameKey

MinScores = Mapping[Category, float]
# PR curves are drawn from every detection down to this score; with several views each view keeps
# this much, since a fused score sums them
LOWEST_SCORE = 0.01
Raw = tuple[torch.Tensor, torch.Tensor, torch.Tensor]  # one image's boxes (N, 4) xyxy, labels (N,), scores (N,)


@dataclass(frozen=True)
class View:
    """One pass of the detector over an image: at an input size (H, W), mirrored or not."""

    size: tuple[int, int]
    flip: bool = False


def inference_views(cfg: DetectorConfig) -> list[View]:
    """The passes an image gets at ``cfg``'s test-time settings; the first is the plain one."""
    h, w = cfg.input_size
    sizes = [(h, w), *((round(h * s), round(w * s)) for s in cfg.test_scales)]
    flips = (False, True) if cfg.flip_test else (False,)
    return [View(size, flip) for size in sizes for flip in flips]


def as_detections(raw: Raw, min_scores: MinScores | None) -> list[Detection]:
    boxes, labels, scores = raw[0].numpy().astype(np.float64), raw[1].numpy(), raw[2].clamp(0, 1).numpy()
    out = [Detection(box=Box(x0=b[0], y0=b[1], x1=b[2], y1=b[3]), category=CLASSES[int(c) - 1], score=float(s))
           for b, c, s in zip(boxes, labels, scores, strict=True) if 1 <= int(c) <= len(CLASSES)]
    return out if min_scores is None else [d for d in out if d.score >= min_scores.get(d.category, 0.0)]


def mirror_boxes(boxes: torch.Tensor, width: float) -> torch.Tensor:
    """xyxy boxes of a horizontally mirrored image ``width`` wide -> the same boxes in the unmirrored one."""
    return torch.stack([width - boxes[:, 2], boxes[:, 1], width - boxes[:, 0], boxes[:, 3]], dim=1)


@torch.no_grad()
def view_outputs(model: nn.Module, images: Sequence[np.ndarray], view: View, device: torch.device,
                 bf16: bool) -> list[Raw]:
    """One view's raw detections of each image, mapped back to the image's pixels."""
    canvases = [fit_canvas(im, view.size) for im in images]
    tensors = [torch.from_numpy(np.ascontiguousarray(c.transpose(2, 0, 1))) for c, _ in canvases]
    if view.flip:
        tensors = [t.flip(-1) for t in tensors]
    with input_size(model, view.size), autocast(device, bf16):
        outputs = model(to_model_input(tensors, device))
    out = []
    for o, (canvas, m) in zip(outputs, canvases, strict=True):
        boxes = o["boxes"].float().cpu()
        if view.flip:
            boxes = mirror_boxes(boxes, canvas.shape[1])
        out.append((canvas_to_image(boxes, m), o["labels"].cpu(), o["scores"].float().cpu()))
    return out


def fuse_views(views: Sequence[Raw], iou: float, limit: int) -> Raw:
    """One image's detections from several views -> one set. The boxes of a class that overlap the
    best remaining one by more than ``iou`` form a cluster; it keeps each view's best box, and becomes
    their score-weighted mean box with the sum of their scores over the number of views: a view that
    found nothing there counts 0, so what every view agrees on ranks first. Best ``limit`` kept."""
    if len(views) == 1:
        return views[0]
    boxes, labels, scores = (torch.cat([v[k] for v in views]) for k in range(3))
    view_of = torch.cat([torch.full((len(v[0]),), i) for i, v in enumerate(views)])
    if not len(boxes):
        return boxes, labels, scores
    seeds = batched_nms(boxes, scores, labels, iou)  # falling score; no two of a class overlap by more than iou
    overlap = box_iou(boxes[seeds], boxes) > iou
    free = torch.ones(len(boxes), dtype=torch.bool)
    fused: list[torch.Tensor] = []
    fused_labels: list[int] = []
    fused_scores: list[float] = []
    for j, seed in enumerate(seeds.tolist()):
        members = (overlap[j] & (labels == labels[seed]) & free).nonzero().flatten()
        if not len(members):  # a seed's IoU with itself is 1: only a rounding tie with an earlier seed lands here
            continue
        free[members] = False
        best = torch.stack([m[scores[m].argmax()] for v in view_of[members].unique()
                            for m in [members[view_of[members] == v]]])
        w = scores[best].clamp_min(1e-6)
        fused.append((boxes[best] * w[:, None]).sum(0) / w.sum())
        fused_labels.append(int(labels[seed]))
        fused_scores.append(float(w.sum()) / len(views))
    order = torch.tensor(fused_scores).argsort(descending=True)[:limit]
    return torch.stack(fused)[order], torch.tensor(fused_labels)[order], torch.tensor(fused_scores)[order]


@torch.no_grad()
def detect_images(model: nn.Module, images: Sequence[np.ndarray], size: tuple[int, int],
                  device: torch.device, bf16: bool = True, batch_size: int = 8, min_scores: MinScores | None = None,
                  views: Sequence[View] | None = None) -> list[list[Detection]]:
    """Detections of RGB uint8 images of any size (a video's frames, a user's photos), at the input
    ``size`` or, given ``views`` (`inference_views`), at each view fused."""
    model.eval()
    views = list(views) if views else [View(size)]
    limit, iou = model.detections_per_img, float(getattr(model, "nms_thresh", 0.5))
    out: list[list[Detection]] = []
    with score_threshold(model, min(model.score_thresh, LOWEST_SCORE)) if len(views) > 1 else nullcontext():
        for start in range(0, len(images), batch_size):
            chunk = images[start : start + batch_size]
            per_view = [view_outputs(model, chunk, view, device, bf16) for view in views]
            out += [as_detections(fuse_views([v[i] for v in per_view], iou, limit), min_scores)
                    for i in range(len(chunk))]
    return out


def detect_dataset(model: nn.Module, dataset: DetectionDataset, device: torch.device, bf16: bool = True,
                   batch_size: int = 8, min_scores: MinScores | None = None, views: Sequence[View] | None = None
                   ) -> list[list[Detection]]:
    """Detections of every frame of a dataset, in its order, unaugmented (its frames as they are stored)."""
    out: list[list[Detection]] = []
    for start in range(0, len(dataset), batch_size):
        images = [dataset.image(i) for i in range(start, min(start + batch_size, len(dataset)))]
        out += detect_images(model, images, dataset.input_size, device, bf16, len(images), min_scores, views)
    return out


def detect_frames(model: nn.Module, readers: Sequence[SplitReader], size: tuple[int, int],
                  device: torch.device, bf16: bool = True, batch_size: int = 8, min_scores: MinScores | None = None,
                  views: Sequence[View] | None = None) -> dict[FrameKey, list[Detection]]:
    """Detections of every frame of the readers, keyed like the datasets key frames."""
    dataset = DetectionDataset(readers, DetectDataConfig(), size, train=False, seed=0)
    detections = detect_dataset(model, dataset, device, bf16, batch_size, min_scores, views)
    return dict(zip(dataset.keys, detections, strict=True))


@dataclass
class Detector:
    """A trained detector with the settings it runs at: its input size and test-time views, and each
    class cut at its own score threshold (`DetectorConfig.min_scores`, tuned for those views). What the
    evaluation and the streaming app use."""

    model: nn.Module
    cfg: DetectorConfig
    device: torch.device
    bf16: bool = True
    batch_size: int = 8
    floor: float | None = None  # the score the network itself keeps boxes from, where not its own

    @classmethod
    def load(cls, path: Path | str | None = None, device: str = "auto", bf16: bool = True, batch_size: int = 8,
             single_view: bool = False, runtime: str = "torch") -> Detector:
        """``path`` None: the detector that ships with the package (`ropose.shipped`). ``single_view``: without the
        test-time views (one pass, at its own tuned cuts). ``runtime`` "onnx" / "openvino": the network exported
        (to the user's cache) on first use and run on ONNX Runtime (CPU, fp32) or OpenVINO (CPU; bf16 where
        ``bf16`` and the CPU has it); "auto": `resolve_runtime`."""
        path = shipped_model(DETECTOR) if path is None else Path(path)
        model, cfg = load_detector(path)
        cfg = cfg.single_view() if single_view else cfg
        runtime = resolve_runtime(runtime, device)
        if runtime in EXPORTED_RUNTIMES:
            from ropose.exported import onnx_detector

            low = bf16 and bf16_supported(torch.device("cpu"))
            return cls(onnx_detector(model.eval(), cfg.input_size, path, runtime, low), cfg,
                       torch.device("cpu"), False, batch_size)
        dev = resolve_device(device)
        return cls(model.to(dev).to(memory_format=torch.channels_last).eval(), cfg, dev, bf16, batch_size)

    def with_min_scores(self, cuts: Mapping[str, float]) -> Detector:
        """This detector with the named classes cut at ``cuts`` instead of their tuned scores (the others keep
        theirs); a cut under the network's own floor runs it at a lower floor, so the cut takes effect."""
        if not cuts:
            return self
        kept = {c.value: s for c, s in self.cfg.min_scores().items()}
        floor = min(self.floor if self.floor is not None else self.model.score_thresh, *cuts.values())
        cfg = self.cfg.model_copy(update={"class_thresholds": {**kept, **cuts},
                                          "score_threshold": min(self.cfg.score_threshold, floor)})
        return replace(self, cfg=cfg, floor=floor)

    def predict(self, images: Sequence[np.ndarray]) -> list[Instances]:
        """Per RGB uint8 image of any size, what it found (boxes, scores, categories), batched."""
        return [Instances.from_detections(d) for d in self.images(images)]

    def images(self, images: Sequence[np.ndarray]) -> list[list[Detection]]:
        with self._floor():
            return detect_images(self.model, images, self.cfg.input_size, self.device, self.bf16, self.batch_size,
                                 self.cfg.min_scores(), inference_views(self.cfg))

    def frames(self, readers: Sequence[SplitReader]) -> dict[FrameKey, list[Detection]]:
        with self._floor():
            return detect_frames(self.model, readers, self.cfg.input_size, self.device, self.bf16,
                                 self.batch_size, self.cfg.min_scores(), inference_views(self.cfg))

    def _floor(self) -> AbstractContextManager[None]:
        return nullcontext() if self.floor is None else score_threshold(self.model, self.floor)
