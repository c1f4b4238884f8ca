"""Eyes and a nose on the humanoid (`sim.appearance.face`): a front that shows whatever the hair and skin
colours are, with no change to the body's geometry or to any other draw."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from pydantic import ValidationError

from ropose.sim.motions import BodyPose
from ropose.sim.planning import human_state, place_humans, sample_look, stand_on_floor
from ropose.sim.robots import human_urdf
from ropose.sim.scene import Look, Scene
from tests.helpers import small_sim_config
from tests.ropose.sim.test_hair import head_pixels

SKIN, EYES, REST = (0.9, 0.1, 0.1, 1.0), (0.1, 0.9, 0.1, 1.0), (0.5, 0.5, 0.5, 1.0)


def _scene(face: bool, hair: float = 0.0) -> Scene:
    return Scene(small_sim_config(humans={"count": [1, 1]},
                                  appearance={"face": face, "hair": hair, "human_clothes": 1.0}), max_humans=1)


def test_without_the_option_the_humanoid_has_no_face() -> None:
    assert "eye" not in human_urdf().read_text(encoding="utf-8", errors="replace")
    assert "eyes" not in _scene(False).human_parts
    assert _scene(True).human_parts.count("eyes") == 2


def test_the_face_changes_no_keypoint_and_no_other_draw() -> None:
    plain, faced = _scene(False, hair=1.0), _scene(True, hair=1.0)
    points = []
    for scene in (plain, faced):
        bodies = scene.set_humans(list(place_humans(scene, np.random.default_rng(3))))
        points.append(np.stack([scene.human_keypoints(b) for b in bodies]))
    assert np.array_equal(points[0], points[1])  # no collision shape: stood on the floor alike
    a = sample_look(plain, np.random.default_rng(5), np.random.default_rng(6))
    b = sample_look(faced, np.random.default_rng(5), np.random.default_rng(6))
    assert a.robot_rgba == b.robot_rgba and a.light == b.light
    worn = [_by_link(plain, a), _by_link(faced, b)]
    assert {link: worn[1][link] for link in worn[0]} == worn[0]  # every other link as it was
    assert worn[1]["left_eye"] == worn[1]["right_eye"] == (0.08, 0.06, 0.05, 1.0)
    assert worn[1]["nose"] == worn[1]["neck"]  # skin


def _by_link(scene: Scene, look: Look) -> dict[str, tuple[float, ...]]:
    links = sorted(scene._links(scene.humans[0][0]).items(), key=lambda kv: kv[1])
    return {name: rgba for (name, _), rgba in zip(links, look.human_rgba[0], strict=True)}


def _pixels(scene: Scene, body: int, direction: np.ndarray) -> tuple[int, int]:
    """(skin, eye) pixels of the head seen from ``direction``."""
    px = head_pixels(scene, body, direction)
    skin = (px[:, 0] > px[:, 2] + 60) & (px[:, 0] > px[:, 1] + 60)
    eyes = (px[:, 1] > px[:, 0] + 60) & (px[:, 1] > px[:, 2] + 60)
    return int(skin.sum()), int(eyes.sum())


def test_the_eyes_show_from_the_front_only() -> None:
    scene = _scene(True)
    state = human_state(scene, BodyPose((0.0, 0.0, 0.0, 1.0), {}, {}), (3.0, 3.0), 0.0, 0)  # facing +x
    body = scene.set_humans([state])[0]
    scene.pose_human(body, stand_on_floor(scene, body, state))
    colours = tuple(SKIN if p in ("skin", "hair") else EYES if p == "eyes" else REST for p in scene.human_parts)
    scene.apply_look(replace(scene.default_look(), human_rgba=(colours,)))
    _, front = _pixels(scene, body, np.array([1.0, 0.0, 0.0]))
    _, side = _pixels(scene, body, np.array([0.0, 1.0, 0.0]))
    _, back = _pixels(scene, body, np.array([-1.0, 0.0, 0.0]))
    assert front > 40 and back == 0 and 0 < side < front  # two discs from the front, one from the side


def test_an_eye_colour_out_of_range_is_refused_by_name() -> None:
    with pytest.raises(ValidationError, match=r"eye_rgb"):
        small_sim_config(appearance={"face": True, "eye_rgb": [0.1, 1.2, 0.1]})
