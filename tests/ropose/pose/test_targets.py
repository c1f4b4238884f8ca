from __future__ import annotations

import math

import torch

from ropose.pose.targets import background_map, gaussian_heatmaps, pose_targets
from ropose.skeleton import ARM_7

SIZE = (64, 48)


def test_peak_is_one_at_integer_point() -> None:
    maps = gaussian_heatmaps(torch.tensor([[10.0, 20.0]]), torch.tensor([True]), SIZE, sigma=2.0)
    assert maps.shape == (1, 64, 48) and maps.dtype == torch.float32
    assert maps[0, 20, 10] == 1.0
    assert maps.flatten().argmax().item() == 20 * 48 + 10


def test_value_one_pixel_away() -> None:
    sigma = 2.0
    maps = gaussian_heatmaps(torch.tensor([[10.0, 20.0]]), torch.tensor([True]), SIZE, sigma)
    expected = math.exp(-1 / (2 * sigma**2))
    for y, x in [(20, 11), (20, 9), (21, 10), (19, 10)]:
        assert math.isclose(maps[0, y, x].item(), expected, rel_tol=1e-6)


def test_invalid_and_far_outside_give_zero_maps() -> None:
    points = torch.tensor([[10.0, 20.0], [float("nan"), float("nan")], [-7.0, 20.0], [10.0, 63 + 7.0], [-5.0, 20.0]])
    valid = torch.tensor([False, False, True, True, True])
    maps = gaussian_heatmaps(points, valid, SIZE, sigma=2.0)
    assert torch.isfinite(maps).all()
    assert maps[:4].abs().max() == 0
    assert maps[4].max() > 0  # 2.5 sigma outside: its tail still reaches in


def test_background_map_zero_on_segment_one_far_away() -> None:
    points = torch.tensor([[10.0, 10.0], [30.0, 40.0]])
    bg = background_map(points, torch.tensor([True, True]), ((0, 1),), SIZE, thickness=2.0)
    assert bg.shape == SIZE
    assert bg[25, 20] < 1e-6  # the midpoint
    assert bg[60, 2] > 1 - 1e-6
    assert bg.min() >= 0 and bg.max() <= 1


def test_background_map_skips_edges_with_an_invalid_end() -> None:
    points = torch.tensor([[10.0, 10.0], [30.0, 40.0], [float("nan"), 0.0]])
    bg = background_map(points, torch.tensor([True, False, False]), ((0, 1), (1, 2)), SIZE, thickness=2.0)
    assert torch.equal(bg, torch.ones(SIZE))


def test_pose_targets_stack() -> None:
    k = ARM_7.num_keypoints
    points = torch.stack([torch.linspace(5, 40, k), torch.linspace(5, 60, k)], dim=-1)
    valid = torch.ones(k, dtype=torch.bool)
    with_bg = pose_targets(points, valid, ARM_7.edges, SIZE, sigma=2.0, background=True)
    without = pose_targets(points, valid, ARM_7.edges, SIZE, sigma=2.0, background=False)
    assert with_bg.shape == (k + 1, *SIZE) and without.shape == (k, *SIZE)
    assert torch.equal(with_bg[:k], without)
    assert with_bg[k, 5, 5] < 1e-6


def test_a_link_whose_far_joint_is_off_the_map_is_robot_up_to_the_border() -> None:
    points = torch.tensor([[10.0, 10.0], [0.0, 0.0]])  # joint 1 off the map: no joint target
    valid = torch.tensor([True, False])
    chain = (torch.tensor([[10.0, 10.0], [10.0, -40.0]]), torch.tensor([True, True]))
    maps = pose_targets(points, valid, ((0, 1),), SIZE, sigma=2.0, background=True, chain=chain)
    assert maps[1].abs().max() == 0  # the off-map joint has no heatmap
    assert maps[2, 0, 10] < 1e-6 and maps[2, 5, 10] < 1e-6  # its stub from joint 0 to the border is not background
    old = pose_targets(points, valid, ((0, 1),), SIZE, sigma=2.0, background=True)
    assert old[2, 0, 10] > 1 - 1e-6  # without the chain the stub was taught as background


def test_the_facing_target_says_front_back_and_nothing_side_on() -> None:
    import numpy as np

    from ropose.pose.targets import facing_cosine, facing_target

    def target(camera: np.ndarray | None) -> tuple[float, float]:
        return facing_target(facing_cosine(camera, (0, 1, 2, 3)), 0.3)

    # camera frame: x right, y down, z forward; a person 3 m ahead, upright (up is -y)
    def body(right: list[float]) -> np.ndarray:
        centre, down, r = np.array([0.0, 0.0, 3.0]), np.array([0.0, 0.3, 0.0]), np.array(right)
        return np.stack([centre + down, centre - down, centre + 0.2 * r, centre - 0.2 * r])

    assert target(body([-1.0, 0.0, 0.0])) == (1.0, 1.0)  # their right on image-left: facing us
    assert target(body([1.0, 0.0, 0.0])) == (0.0, 1.0)  # their back
    assert target(body([0.0, 0.0, 1.0]))[1] == 0.0  # side on: not taught
    assert target(None) == (0.0, 0.0)  # no 3D labels
