"""Looks the training can draw: the robot in its meshes' own materials (the same links, silhouette and keypoints
as the one-colour robot, each material coloured on its own) and shadows, each drawn only when asked for."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ropose.geometry import look_at_rotation, make_transform
from ropose.sim.materials import material_urdf
from ropose.sim.planning import sample_look
from ropose.sim.robots import ROBOTS
from ropose.sim.scene import Scene
from ropose.structures import CameraIntrinsics
from tests.helpers import small_sim_config

K = CameraIntrinsics(width=320, height=240, fx=262.5, fy=262.5, cx=159.5, cy=119.5)
Q = np.array([0.3, -1.2, 1.2, -0.5, 1.2, 0.0])


def _camera() -> np.ndarray:
    eye = np.array([2.0, 1.5, 1.2])
    return make_transform(look_at_rotation(eye, np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 1.0])), eye)


def test_the_materials_robot_has_the_same_silhouette_and_keypoints() -> None:
    plain = Scene(small_sim_config(humans={"count": [0, 0]}), max_humans=0)
    dressed = Scene(small_sim_config(humans={"count": [0, 0]}, appearance={"mesh_materials": 1.0}), max_humans=0)
    for scene in (plain, dressed):
        scene.set_robot(Q)
    assert np.allclose(plain.robot_keypoints(), dressed.robot_keypoints())
    a, b = plain.render(_camera(), K).body, dressed.render(_camera(), K).body
    assert (a >= 0).sum() > 500 and ((a >= 0) == (b >= 0)).mean() > 0.999
    # the UR10's meshes: light-blue joint caps and greys, several materials per link
    colours = {rgba for _, _, rgba in dressed.robot_visuals}
    assert len(dressed.robot_visuals) > 2 * len(plain.robot_visuals) and len(colours) >= 4
    assert any(b > r + 0.15 for r, _, b, _ in colours)  # the blue caps


def test_each_material_is_coloured_on_its_own() -> None:
    scene = Scene(small_sim_config(humans={"count": [0, 0]}, appearance={"mesh_materials": 1.0, "random_light": False}),
                  max_humans=0)
    scene.set_robot(Q)
    look = sample_look(scene, np.random.default_rng(0))
    assert look.robot_materials is not None and len(look.robot_materials) == len(scene.robot_visuals)
    scene.apply_look(look)
    dressed = scene.render(_camera(), K).rgb
    scene.apply_look(scene.default_look())
    plain = scene.render(_camera(), K).rgb
    mask = scene.render(_camera(), K).body == scene.robot
    # one colour per link leaves few hues on the arm; the materials several, and the blue of the caps
    def blue_share(rgb: np.ndarray) -> float:
        px = rgb[mask].astype(int)
        return float(np.mean(px[:, 2] > px[:, 0] + 20))
    assert blue_share(dressed) > 0.05 and blue_share(plain) < 0.01


def test_without_the_option_no_frame_is_drawn_in_materials() -> None:
    scene = Scene(small_sim_config(humans={"count": [0, 0]}), max_humans=0)
    looks = [sample_look(scene, np.random.default_rng(i)) for i in range(20)]
    assert all(look.robot_materials is None for look in looks)
    assert material_urdf(ROBOTS["ur10"]) == material_urdf(ROBOTS["ur10"])  # cached by content


def test_shadows_darken_pixels_and_leave_the_silhouette() -> None:
    scene = Scene(small_sim_config(humans={"count": [0, 0]}), max_humans=0)
    scene.set_robot(Q)
    plain = scene.render(_camera(), K)
    scene.apply_look(replace(scene.default_look(), shadows=True))
    shaded = scene.render(_camera(), K)
    arm = plain.body >= 0
    assert np.array_equal(plain.body, shaded.body)
    darker = plain.rgb[arm].astype(int).sum(axis=1) - shaded.rgb[arm].astype(int).sum(axis=1)
    assert (darker > 30).mean() > 0.01  # some of the arm lies in its own shadow
    off = small_sim_config(humans={"count": [0, 0]})
    assert not any(sample_look(Scene(off, max_humans=0), np.random.default_rng(i)).shadows for i in range(10))
