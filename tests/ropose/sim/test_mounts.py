"""A pedestal under the robot: the floor moves down with it (people stand on it there), it hides the base from
below and is no instance, and the arm, cameras and looks are the frame's own with or without it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ropose.dataset import open_split
from ropose.dataset.schema import OCCLUDER_ID
from ropose.geometry import invert_transform, look_at_rotation, make_transform, project_points, transform_points
from ropose.sim.labels import keypoint_visibility
from ropose.sim.planning import plan_random_split
from ropose.sim.recorder import generate
from ropose.sim.scene import MountState, Scene
from ropose.structures import CameraIntrinsics, Visibility
from tests.helpers import small_sim_config

BASE = {"splits": {"train": 16}, "sequences": {"count": 0}, "humans": {"count": [1, 2]},
        "camera": {"polar": [1.2, 1.65], "radius": [2.0, 3.0]}}  # low cameras: some look at the base from below
WITH = {**BASE, "mounts": {"probability": 1.0, "height": [0.6, 0.9]}}


@pytest.fixture(scope="module")
def splits(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(**WITH), out / "with")
    generate(small_sim_config(**BASE), out / "without")
    return out / "with" / "train", out / "without" / "train"


def test_the_floor_moves_down_and_nothing_else_changes() -> None:
    scene = Scene(small_sim_config(**WITH))
    with_them = plan_random_split(scene, "train", 6)
    without = plan_random_split(Scene(small_sim_config(**BASE)), "train", 6)
    for a, b in zip(with_them, without, strict=True):
        assert a.joints == b.joints and a.look == b.look and a.mount is not None and b.mount is None
        assert all(np.array_equal(x, y) for x, y in zip(a.cameras, b.cameras, strict=True))
        height = scene.mounts[a.mount.index][1]
        for ha, hb in zip(a.humans, b.humans, strict=True):
            assert ha.position[:2] == hb.position[:2]
            assert abs(ha.position[2] - hb.position[2] + height) < 0.01  # on the lower floor


def test_it_hides_the_base_from_below(splits: tuple[Path, Path]) -> None:
    scene = Scene(small_sim_config(**WITH))
    scene.set_robot(np.zeros(6))
    eye = np.array([2.0, 0.0, -0.4])  # a camera under the base's height, looking up at the arm
    world_from_camera = make_transform(look_at_rotation(eye, np.array([0.0, 0.0, 0.3]), np.array([0.0, 0.0, 1.0])),
                                       eye)
    k = CameraIntrinsics(width=320, height=240, fx=262.5, fy=262.5, cx=159.5, cy=119.5)
    seen = {}
    for name, state in (("with", MountState(0, 0.0, (0.5, 0.5, 0.5, 1.0))), ("without", None)):
        scene.set_mount(state)
        render = scene.render(world_from_camera, k)
        cam = transform_points(invert_transform(world_from_camera), scene.robot_keypoints())
        uv = project_points(cam, k.matrix())
        cfg = scene.config
        seen[name] = keypoint_visibility(uv, cam[:, 2], render, scene.robot, cfg.camera.near,
                                         cfg.occlusion_tolerance_m, cfg.occlusion_window_px)[0]
    assert seen == {"with": Visibility.OCCLUDED, "without": Visibility.VISIBLE}
    # in the written frames its pixels are the scene's, no instance's
    frames = list(open_split(splits[0]))
    assert all(i.instance_id != OCCLUDER_ID for f in frames for i in f.label.instances)
    assert sum(int((f.mask() == OCCLUDER_ID).any()) for f in frames) >= len(frames) // 2  # type: ignore[union-attr]
