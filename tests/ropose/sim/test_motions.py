"""People posed from the motion-capture clips: upright, on the floor, of varied build, and refused by name
where a clip does not exist."""

from __future__ import annotations

import re
from collections.abc import Iterator

import numpy as np
import pytest

from ropose.errors import RoposeError
from ropose.sim.motions import available_clips, clip_pose, load_clip
from ropose.sim.planning import place_humans
from ropose.sim.robots import HUMAN, human_urdf
from ropose.sim.scene import Scene
from tests.helpers import small_sim_config


@pytest.fixture(scope="module")
def walkers() -> Iterator[Scene]:
    scene = Scene(small_sim_config(humans={"count": [2, 2], "motions": {"walk": 1.0}, "random_pose": 0.0,
                                           "distance": [1.5, 3.0]}), render=False)
    yield scene
    scene.close()


def test_the_clips_of_pybullet_data_load_with_unit_rotations() -> None:
    assert {"walk", "run", "punch", "getup_faceup"} <= set(available_clips())
    clip = load_clip("walk")
    assert clip.frames > 10 and set(clip.spherical) >= {"chest", "left_shoulder", "right_hip"}
    for q in (clip.root, *clip.spherical.values()):
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    with pytest.raises(RoposeError, match="motion clip 'moonwalk' not found"):
        load_clip("moonwalk")


def test_jitter_moves_a_clip_pose_a_little_and_keeps_knees_bending_backwards() -> None:
    clip = load_clip("run")
    plain = clip_pose(clip, 3)
    noisy = clip_pose(clip, 3, np.random.default_rng(0), noise=0.15)
    for joint, q in plain.spherical.items():
        angle = 2 * np.arccos(min(1.0, abs(float(np.dot(q, noisy.spherical[joint])))))
        assert angle <= 0.15 + 1e-9
    assert all(v <= 0 for j, v in noisy.revolute.items() if "knee" in j)
    assert all(v >= 0 for j, v in noisy.revolute.items() if "elbow" in j)


def test_walking_people_stand_upright_on_the_floor(walkers: Scene) -> None:
    names = [k for k, _ in HUMAN.link_of]
    neck, ankles = names.index("neck"), [names.index("left_ankle"), names.index("right_ankle")]
    lo = walkers.config.humans.height[0]
    for seed in range(6):
        states = place_humans(walkers, np.random.default_rng(seed))
        assert states
        for body in walkers.active_humans:
            assert abs(walkers.body_min_z(body)) < 1e-3  # standing on the floor
            kp = walkers.human_keypoints(body)
            assert kp[neck, 2] - kp[ankles, 2].min() > 0.6 * lo  # head up: the clip's root was turned to z-up


def test_builds_thicken_torso_and_limbs_but_not_the_skeleton(tmp_path) -> None:  # type: ignore[no-untyped-def]
    plain = human_urdf().read_text(encoding="utf-8", errors="replace")
    broad = human_urdf(girth=1.25, cache_dir=tmp_path).read_text(encoding="utf-8")
    assert human_urdf(girth=1.25, cache_dir=tmp_path).parent == tmp_path

    def radii(text: str) -> list[float]:
        return [float(r) for r in re.findall(r'radius\s*=\s*"([0-9.]+)"', text)]

    ratios = np.array(radii(broad)) / np.array(radii(plain))
    assert np.isclose(ratios.max(), 1.25) and np.isclose(ratios.min(), 1.0)  # the head and hands keep their size
    joints = re.compile(r'<joint.*?</joint>', re.S)
    assert joints.findall(broad) == joints.findall(plain)  # same joint origins: same keypoints, same height


def test_a_scene_keeps_three_builds_at_three_heights() -> None:
    scene = Scene(small_sim_config(humans={"count": [1, 1]}), render=False)
    try:
        assert len(scene.humans[0]) == 9 and len({g for _, g in scene.human_builds}) == 3
    finally:
        scene.close()


def test_an_unknown_clip_in_the_settings_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="unknown motion clips \\['moonwalk'\\]"):
        small_sim_config(humans={"motions": {"walk": 1.0, "moonwalk": 2.0}})


def test_a_walker_crosses_the_sequence_with_one_track_id(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from ropose.dataset import open_split
    from ropose.sim.recorder import generate

    cfg = small_sim_config(splits={}, humans={"count": [0, 0]}, sequences={"count": 1, "frames": 12, "walkers": [1, 1]},
                           camera={"radius": [6.0, 7.0], "lookat_offset": 0.2, "random_roll": False})
    generate(cfg, tmp_path)
    reader = open_split(tmp_path / "seq_0")
    (camera,) = reader.cameras
    pelvis = {}
    for i in reader.indices(camera):
        people = reader.frame(camera, i).label.instances_of("person")
        assert [p.instance_id for p in people] in ([], [2])  # the walker's slot: the same id in every frame
        if people:
            pelvis[i] = np.array(people[0].keypoints[0].world)
    frames = sorted(pelvis)
    assert len(frames) >= 2
    seconds = (frames[-1] - frames[0]) / cfg.sequences.fps
    step = np.linalg.norm(pelvis[frames[-1]][:2] - pelvis[frames[0]][:2]) / seconds
    assert 0.6 < step < 1.6  # walking pace, m/s
