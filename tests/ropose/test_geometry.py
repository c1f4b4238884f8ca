from __future__ import annotations

import numpy as np
import pytest

from ropose.geometry import (
    invert_transform,
    look_at_rotation,
    make_transform,
    quat_xyzw_to_matrix,
    spherical_to_cartesian,
    transform_points,
)
from ropose.skeleton import ARM_7, HUMANOID_15, get_skeleton


def test_look_at_points_the_optical_axis_at_the_target() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        eye, target, up = rng.normal(size=3) * 4, rng.normal(size=3), rng.normal(size=3)
        r = look_at_rotation(eye, target, up)
        assert np.allclose(r @ r.T, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
        cam = transform_points(invert_transform(make_transform(r, eye)), target[None])[0]
        assert np.allclose(cam[:2], 0, atol=1e-9) and cam[2] > 0


def test_look_at_with_world_up_keeps_image_y_down() -> None:
    r = look_at_rotation(np.array([5.0, 0, 1]), np.array([0.0, 0, 1]), np.array([0.0, 0, 1]))
    assert r[:, 1] @ np.array([0, 0, 1.0]) < -0.99  # camera y points down in the world


def test_look_at_rejects_a_parallel_up_vector() -> None:
    with pytest.raises(ValueError):
        look_at_rotation(np.zeros(3), np.array([0, 0, 1.0]), np.array([0, 0, 2.0]))


def test_spherical_and_quaternion() -> None:
    assert np.allclose(spherical_to_cartesian(2.0, 0.0, 1.0), [0, 0, 2])
    assert np.allclose(spherical_to_cartesian(1.0, np.pi / 2, 0.0), [1, 0, 0])
    q = np.array([0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    assert np.allclose(quat_xyzw_to_matrix(q) @ [1, 0, 0], [0, 1, 0])


def test_skeletons() -> None:
    assert ARM_7.keypoints == ("J0", "J1", "J2", "J3", "J4", "J5", "J6")
    assert ARM_7.flip_permutation() == list(range(7))
    perm = HUMANOID_15.flip_permutation()
    assert HUMANOID_15.keypoints[perm[HUMANOID_15.index("left_wrist")]] == "right_wrist"
    assert sorted(perm) == list(range(15))
    with pytest.raises(KeyError, match="unknown skeleton"):
        get_skeleton("octopus")
