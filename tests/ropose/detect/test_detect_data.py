"""Detector samples: boxes follow the image through zoom, shift and mirror; bad boxes are counted, not fatal."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from ropose.dataset import open_split
from ropose.detect.config import DetectAugmentConfig, DetectDataConfig
from ropose.detect.data import DetectionDataset, _affine, frame_boxes, warp_boxes
from ropose.sim.recorder import generate
from ropose.structures import Box, Category, InstanceLabel
from tests.helpers import small_sim_config


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(splits={"train": 6}, sequences={"count": 0}, humans={"count": [1, 1]}), out)
    return out / "train"


def _instance(box: Box | None, category: Category = Category.ROBOT) -> InstanceLabel:
    return InstanceLabel(instance_id=1, category=category, model="ur10", skeleton="arm7", box=box, keypoints=[])


def test_bad_boxes_are_dropped_and_counted() -> None:
    skipped: Counter[str] = Counter()
    boxes, labels = frame_boxes([
        _instance(Box(x0=10, y0=10, x1=50, y1=60)),
        _instance(None),
        _instance(Box(x0=5, y0=5, x1=5, y1=30)),  # zero area
        _instance(Box(x0=200, y0=200, x1=260, y1=240)),  # outside a 160x120 image
        _instance(Box(x0=150, y0=10, x1=170, y1=40), Category.PERSON),  # partly outside: clipped
    ], 160, 120, 2.0, skipped)
    assert boxes.tolist() == [[10, 10, 50, 60], [150, 10, 160, 40]]
    assert labels.tolist() == [1, 2]
    assert skipped == {"no_box": 1, "zero_area": 1, "outside": 1}


def test_boxes_follow_the_pixels_through_augmentation(split: Path) -> None:
    ds = DetectionDataset([open_split(split)], DetectDataConfig(), (96, 128), train=True, seed=3)
    ds.cache.load(ds.readers, ds.keys, 1 << 30)
    for i in range(len(ds)):
        mask = ds.readers[0].frame(*ds.keys[i][1:]).mask()
        assert mask is not None
        width, height = ds.sizes[i]
        rng = np.random.default_rng([ds.seed, ds.epoch, i])
        m, size, _ = _affine(width, height, ds.input_size, rng, ds.cfg.augment)
        image, target = ds[i]
        assert image.shape[1:] == (size[1], size[0])
        # a box's corners through the map land where the box's mask pixels went
        full = ds.targets[i][0]
        moved = warp_boxes(full, m, size)
        kept = ((moved[:, 2] - moved[:, 0]) >= 1) & ((moved[:, 3] - moved[:, 1]) >= 1)
        np.testing.assert_allclose(target["boxes"].numpy(), moved[kept])


def test_mirror_maps_a_box_onto_its_mirror_image() -> None:
    aug = DetectAugmentConfig(scale=0.0, translation=0.0, flip=1.0)
    m, size, flipped = _affine(160, 120, (96, 128), np.random.default_rng(0), aug)
    assert flipped and size == (128, 96)
    box = warp_boxes(np.array([[0.0, 0.0, 40.0, 30.0]], dtype=np.float32), m, size)[0]
    np.testing.assert_allclose(box, [128 - 32, 0, 128, 24], atol=1e-5)


def test_empty_frames_stay_as_negatives(split: Path) -> None:
    ds = DetectionDataset([open_split(split)], DetectDataConfig(min_box_side=1e6), (96, 128), train=False, seed=0)
    image, target = ds[0]
    assert target["boxes"].shape == (0, 4) and image.dtype.is_floating_point is False
    assert sum(ds.skipped.values()) > 0
