"""Hair on the humanoid (`sim.appearance.hair`): a face in front and hair behind, so a person's front is told
from their back (and so their left from their right), with no change to the body's geometry or other draws."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pydantic import ValidationError

from ropose.geometry import look_at_rotation, make_transform
from ropose.sim.motions import BodyPose
from ropose.sim.planning import human_state, place_humans, sample_look, stand_on_floor, stream
from ropose.sim.robots import human_urdf
from ropose.sim.scene import Scene
from ropose.structures import CameraIntrinsics
from tests.helpers import small_sim_config

K = CameraIntrinsics(width=160, height=160, fx=400.0, fy=400.0, cx=79.5, cy=79.5)
SKIN, HAIR, REST = (0.9, 0.1, 0.1, 1.0), (0.1, 0.1, 0.9, 1.0), (0.5, 0.5, 0.5, 1.0)


def _scene(hair: float) -> Scene:
    return Scene(small_sim_config(humans={"count": [1, 1]}, appearance={"hair": hair, "human_clothes": 1.0}),
                 max_humans=1)


def test_without_the_option_the_humanoid_has_no_hair_shape() -> None:
    assert "hair" not in human_urdf().read_text(encoding="utf-8", errors="replace")
    assert "hair" not in _scene(0.0).human_parts and "hair" in _scene(1.0).human_parts


def test_hair_changes_no_keypoint_and_no_other_draw() -> None:
    plain, haired = _scene(0.0), _scene(1.0)
    points = []
    for scene in (plain, haired):
        rng = np.random.default_rng(3)
        bodies = scene.set_humans(list(place_humans(scene, rng)))
        points.append(np.stack([scene.human_keypoints(b) for b in bodies]))
    assert np.array_equal(points[0], points[1])  # stood on the floor alike: the hair has no collision shape
    a = sample_look(plain, np.random.default_rng(5), np.random.default_rng(6))
    b = sample_look(haired, np.random.default_rng(5), np.random.default_rng(6))
    assert a.robot_rgba == b.robot_rgba and a.light == b.light
    worn = [p for p in haired.human_parts if p != "hair"]
    assert worn == plain.human_parts
    assert [c for c, p in zip(b.human_rgba[0], haired.human_parts, strict=True) if p != "hair"] == list(a.human_rgba[0])
    hair = b.human_rgba[0][haired.human_parts.index("hair")]
    skin = b.human_rgba[0][haired.human_parts.index("skin")]
    assert hair != skin


def test_a_bald_human_wears_skin_on_the_hair_shape() -> None:
    scene = Scene(small_sim_config(appearance={"hair": 1e-9, "human_clothes": 1.0}), max_humans=1)
    look = sample_look(scene, np.random.default_rng(0), np.random.default_rng(0))
    colours = dict(zip(scene.human_parts, look.human_rgba[0], strict=True))
    assert colours["hair"] == colours["skin"]
    plain = sample_look(scene, np.random.default_rng(0), stream(1, "x", 0))
    assert plain.human_rgba == look.human_rgba  # hair stays off however its stream is seeded


def head_pixels(scene: Scene, body: int, direction: np.ndarray) -> np.ndarray:
    """(N, 3) int RGB of a render of the head seen from ``direction`` (unit, horizontal) at 2.5 m."""
    head = scene.human_keypoints(body)[2] + np.array([0.0, 0.0, 0.12])  # the neck, then up into the head
    eye = head + 2.5 * direction
    rgb = scene.render(make_transform(look_at_rotation(eye, head, np.array([0.0, 0.0, 1.0])), eye), K).rgb
    return rgb.reshape(-1, 3).astype(int)


def _head_colours(scene: Scene, body: int, direction: np.ndarray) -> tuple[int, int]:
    """(skin, hair) pixels of the head seen from ``direction``."""
    px = head_pixels(scene, body, direction)
    skin = (px[:, 0] > px[:, 2] + 60) & (px[:, 0] > px[:, 1] + 60)
    hair = (px[:, 2] > px[:, 0] + 60) & (px[:, 2] > px[:, 1] + 60)
    return int(skin.sum()), int(hair.sum())


def test_the_face_shows_in_front_and_the_hair_behind() -> None:
    scene = _scene(1.0)
    upright = BodyPose((0.0, 0.0, 0.0, 1.0), {}, {})
    state = human_state(scene, upright, (3.0, 3.0), 0.0, 0)  # yaw 0: facing +x, where the feet point
    body = scene.set_humans([state])[0]
    scene.pose_human(body, stand_on_floor(scene, body, state))
    colours = tuple(SKIN if p == "skin" else HAIR if p == "hair" else REST for p in scene.human_parts)
    scene.apply_look(replace(scene.default_look(), human_rgba=(colours,)))
    front_skin, front_hair = _head_colours(scene, body, np.array([1.0, 0.0, 0.0]))
    back_skin, back_hair = _head_colours(scene, body, np.array([-1.0, 0.0, 0.0]))
    assert front_skin > 200 and front_skin > 4 * back_skin  # the face
    assert back_hair > 2 * front_hair and back_hair > 400


def test_a_hair_colour_out_of_range_is_refused_by_name() -> None:
    with pytest.raises(ValidationError, match=r"hair_rgb\[1\]"):
        small_sim_config(appearance={"hair": 0.5, "hair_rgb": [[0.1, 0.1, 0.1], [1.5, 0.2, 0.2]]})
