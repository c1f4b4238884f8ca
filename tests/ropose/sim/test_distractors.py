"""Objects on the floor around the robot: they hide parts of it, their pixels are no instance's, composite keeps
them in front, and with or without them a frame's arm, people and cameras are the same."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ropose.composite.backgrounds import ProceduralBackgrounds
from ropose.composite.runner import CompositeConfig, composite_frame
from ropose.dataset import open_split
from ropose.dataset.schema import OCCLUDER_ID
from ropose.sim.planning import plan_random_split
from ropose.sim.recorder import generate
from ropose.sim.scene import Scene
from ropose.structures import Category, Visibility
from tests.helpers import small_sim_config

WITH = {"distractors": {"count": [2, 4], "distance": [0.8, 2.0], "size": [0.4, 1.0], "pool": 6},
        "splits": {"train": 12}, "sequences": {"count": 0}}


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(**WITH), out)
    return out / "train"


def test_the_frames_geometry_is_the_same_with_and_without_them() -> None:
    with_them = plan_random_split(Scene(small_sim_config(**WITH)), "train", 6)
    without = plan_random_split(Scene(small_sim_config(splits={"train": 12}, sequences={"count": 0})), "train", 6)
    for a, b in zip(with_them, without, strict=True):
        assert a.joints == b.joints and a.humans == b.humans and a.look == b.look
        assert all(np.array_equal(x, y) for x, y in zip(a.cameras, b.cameras, strict=True))
    assert sum(len(p.distractors) for p in with_them) >= 6 and not any(p.distractors for p in without)


def test_they_touch_neither_the_arm_nor_a_person() -> None:
    scene = Scene(small_sim_config(**WITH))
    for plan in plan_random_split(scene, "train", 6):
        scene.set_robot(np.array(plan.joints))
        people = scene.set_humans(list(plan.humans))
        scene.set_distractors(plan.distractors)
        for body in scene.active_distractors:
            assert not any(scene.bodies_touch(body, b, 0.0) for b in [scene.robot, *people])


def test_their_pixels_are_no_instance_and_hide_joints(split: Path) -> None:
    reader = open_split(split)
    occluder_pixels, hidden = 0, 0
    for frame in reader:
        mask = frame.mask()
        assert mask is not None
        occluder_pixels += int((mask == OCCLUDER_ID).sum())
        assert all(i.instance_id != OCCLUDER_ID for i in frame.label.instances)
        robot = frame.label.instances_of(Category.ROBOT)[0]
        hidden += int((robot.visibility() == Visibility.OCCLUDED).sum())
    assert occluder_pixels > 1000 and hidden > 0


def test_composite_keeps_them_in_front_of_the_background(split: Path) -> None:
    reader = open_split(split)
    frame = max(reader, key=lambda f: int((f.mask() == OCCLUDER_ID).sum()))  # type: ignore[operator]
    image, mask, _ = composite_frame(reader, frame, ProceduralBackgrounds(), CompositeConfig())
    where = frame.mask() == OCCLUDER_ID
    assert (mask[where] == OCCLUDER_ID).all()
    # their rendered colours survive (up to the composite's photometric jitter), not the background's
    rendered = frame.rgb()[where].astype(float)
    assert np.abs(image[where].astype(float).mean(axis=0) - rendered.mean(axis=0)).max() < 40
