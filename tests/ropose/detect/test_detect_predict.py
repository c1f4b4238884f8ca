"""Inference returns the shared Detection type in image pixels, for frames of any size."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ropose.detect.config import DetectorConfig
from ropose.detect.data import canvas_to_image, fit_canvas, warp_boxes
from ropose.detect.model import build_detector, input_size, score_threshold
from ropose.detect.predict import View, as_detections, detect_images, fuse_views, inference_views, mirror_boxes
from ropose.structures import Category, Detection


def test_outputs_map_back_to_image_pixels_through_the_canvas_map() -> None:
    image = np.zeros((480, 640, 3), np.uint8)
    canvas, m = fit_canvas(image, (320, 427))  # 640 x 0.667 = 426.7: the image is not at the canvas's corner
    assert canvas.shape[:2] == (320, 427)
    corners = np.array([[0.0, 0.0, 640.0, 480.0], [100.0, 50.0, 300.0, 200.0]])
    on_canvas = torch.from_numpy(warp_boxes(corners, m, (427, 320)))
    assert torch.allclose(canvas_to_image(on_canvas, m), torch.from_numpy(corners).float(), atol=1e-3)
    raw = (torch.tensor([[20.0, 40.0, 60.0, 100.0]]), torch.tensor([2]), torch.tensor([0.7]))
    (d,) = as_detections(raw, None)
    assert d.box.as_xyxy() == (20.0, 40.0, 60.0, 100.0) and d.category == Category.PERSON
    assert d.score == pytest.approx(0.7)


def test_each_class_is_cut_at_its_own_threshold() -> None:
    cfg = DetectorConfig(score_threshold=0.2, class_thresholds={"robot": 0.6})
    assert cfg.min_scores() == {Category.ROBOT: 0.6, Category.PERSON: 0.2}
    raw = (torch.tensor([[0.0, 0, 10, 10]] * 4), torch.tensor([1, 1, 2, 2]), torch.tensor([0.7, 0.5, 0.5, 0.1]))
    kept = as_detections(raw, cfg.min_scores())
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


def test_inference_views_are_the_plain_pass_then_mirrors_and_scales() -> None:
    cfg = DetectorConfig(input_size=(288, 384), flip_test=True, test_scales=[1.1111, 1.2222])
    views = inference_views(cfg)
    assert views[0] == View((288, 384), False) and len(views) == 6
    assert [v.size for v in views[::2]] == [(288, 384), (320, 427), (352, 469)]
    assert [v.flip for v in views] == [False, True] * 3
    assert inference_views(DetectorConfig()) == [View(DetectorConfig().input_size)]


def _raw(boxes: list[list[float]], labels: list[int], scores: list[float]) -> tuple[torch.Tensor, ...]:
    return (torch.tensor(boxes, dtype=torch.float32).reshape(-1, 4), torch.tensor(labels, dtype=torch.int64),
            torch.tensor(scores, dtype=torch.float32))


def test_fusion_merges_what_views_agree_on_and_discounts_the_rest() -> None:
    a = _raw([[0, 0, 10, 10], [50, 50, 60, 60]], [1, 1], [0.8, 0.6])
    b = _raw([[2, 0, 12, 10], [0, 0, 10, 10]], [1, 2], [0.4, 0.9])  # the second: the same place, another class
    boxes, labels, scores = fuse_views([a, b], iou=0.5, limit=20)
    got = list(zip(labels.tolist(), [round(s, 4) for s in scores.tolist()], boxes.tolist(), strict=True))
    assert len(got) == 3
    # the robot at the origin: both views, their score-weighted mean box, the mean score
    assert got[0][:2] == (1, 0.6)
    assert got[0][2] == pytest.approx([0.4 * 2 / 1.2, 0, 10 + 0.4 * 2 / 1.2, 10], abs=1e-4)
    assert (1, 0.3) in [(g[0], g[1]) for g in got]  # the robot only view a saw: half its score
    assert (2, 0.45) in [(g[0], g[1]) for g in got]  # classes never fuse
    assert scores.tolist() == sorted(scores.tolist(), reverse=True)
    assert len(fuse_views([a, b], iou=0.5, limit=2)[0]) == 2
    assert fuse_views([a], iou=0.5, limit=20) is a  # one view: as it came


def test_a_mirrored_view_maps_back_to_the_image() -> None:
    torch.manual_seed(0)
    model = build_detector(DetectorConfig(input_size=(96, 128), fpn_channels=64))
    image = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    with score_threshold(model, 0.0):
        (flipped,) = detect_images(model, [image], (96, 128), torch.device("cpu"), bf16=False,
                                   views=[View((96, 128), True)])
        (mirror,) = detect_images(model, [np.ascontiguousarray(image[:, ::-1])], (96, 128), torch.device("cpu"),
                                  bf16=False)
    assert len(flipped) == len(mirror) > 0
    back = mirror_boxes(torch.tensor([d.box.as_xyxy() for d in mirror]), 160.0)
    assert np.allclose(back.numpy(), [d.box.as_xyxy() for d in flipped], atol=1e-3)


def test_other_sizes_run_and_the_model_keeps_its_own() -> None:
    for family in ("fcos_resnet18", "ssdlite_mobilenet_v3"):
        cfg = DetectorConfig(family=family, input_size=(96, 128), fpn_channels=64, flip_test=True, test_scales=[1.5])
        model = build_detector(cfg)
        before = (model.transform.min_size, model.transform.max_size, model.transform.fixed_size)
        images = [np.random.default_rng(i).integers(0, 255, (120, 160, 3), dtype=np.uint8) for i in range(2)]
        with score_threshold(model, 0.0):
            dets = detect_images(model, images, cfg.input_size, torch.device("cpu"), bf16=False,
                                 views=inference_views(cfg))
        assert len(dets) == 2 and all(d.box.x1 <= 160 + 1e-3 for f in dets for d in f)
        with input_size(model, (144, 192)):
            assert model.transform.max_size == 192
        assert (model.transform.min_size, model.transform.max_size, model.transform.fixed_size) == before


def test_a_cut_given_at_run_time_replaces_the_tuned_one_and_lowers_the_floor(tmp_path) -> None:
    from ropose.detect.predict import Detector
    from tests.helpers import tiny_model_files

    det_file, _ = tiny_model_files(tmp_path)  # every location claims a robot (score ~0.5), a person (~0.15)
    image = np.random.default_rng(0).integers(0, 255, (96, 128, 3), dtype=np.uint8)
    tuned = Detector.load(det_file, "cpu", bf16=False)
    assert {d.category for d in tuned.images([image])[0]} == {Category.ROBOT}
    assert not tuned.with_min_scores({"robot": 0.99}).images([image])[0]
    with torch.no_grad():  # no robots left to fill the detector's top boxes: the persons' turn
        tuned.model.head.classification_head.cls_logits.bias.copy_(torch.tensor([-9.0, -9.0, -3.0]))
    tuned.model.score_thresh = 0.3  # a network that keeps boxes from 0.3 on
    assert not tuned.images([image])[0]
    found = tuned.with_min_scores({"person": 0.01}).images([image])[0]
    assert found and {d.category for d in found} == {Category.PERSON}
    assert not tuned.images([image])[0] and tuned.model.score_thresh == 0.3  # the original as it was
    assert tuned.with_min_scores({}) is tuned
