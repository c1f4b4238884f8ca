"""Inference returns the shared Detection type in image pixels, for frames of any size."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropose.detect.model import DetectorConfig, build_detector, score_threshold
from ropose.detect.predict import detect_images, to_detections
from ropose.structures import Category, Detection


def test_outputs_scale_back_to_image_pixels() -> None:
    out = {"boxes": torch.tensor([[10.0, 20.0, 30.0, 50.0]]), "labels": torch.tensor([2]),
           "scores": torch.tensor([0.7])}
    (d,) = to_detections(out, scale=0.5)
    assert d.box.as_xyxy() == (20.0, 40.0, 60.0, 100.0) and d.category == Category.PERSON
    assert d.score == pytest.approx(0.7)


def test_each_class_is_cut_at_its_own_threshold() -> None:
    cfg = DetectorConfig(score_threshold=0.2, class_thresholds={"robot": 0.6})
    assert cfg.min_scores() == {Category.ROBOT: 0.6, Category.PERSON: 0.2}
    out = {"boxes": torch.tensor([[0.0, 0, 10, 10]] * 4), "labels": torch.tensor([1, 1, 2, 2]),
           "scores": torch.tensor([0.7, 0.5, 0.5, 0.1])}
    kept = to_detections(out, 1.0, cfg.min_scores())
    assert [(d.category, round(d.score, 2)) for d in kept] == [(Category.ROBOT, 0.7), (Category.PERSON, 0.5)]


def test_class_thresholds_name_known_classes() -> None:
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="class_thresholds: forklift"):
        DetectorConfig(class_thresholds={"forklift": 0.5})


def test_detect_images_of_any_size_in_batches() -> None:
    torch.manual_seed(0)
    model = build_detector(DetectorConfig(input_size=(96, 128), fpn_channels=64))
    images = [np.random.default_rng(i).integers(0, 255, (h, w, 3), dtype=np.uint8)
              for i, (h, w) in enumerate([(120, 160), (480, 640), (300, 200)])]
    with score_threshold(model, 0.0):
        dets = detect_images(model, images, (96, 128), torch.device("cpu"), batch_size=2)
    assert len(dets) == 3
    for frame, image in zip(dets, images, strict=True):
        assert all(isinstance(d, Detection) for d in frame)
        for d in frame:  # boxes lie in the image's own pixels
            assert d.box.x1 <= image.shape[1] + 1e-3 and d.box.y1 <= image.shape[0] + 1e-3
    assert model.score_thresh == DetectorConfig().score_threshold  # restored
