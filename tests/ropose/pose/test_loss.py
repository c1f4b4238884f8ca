"""The heatmap loss: a joint's map counts where its label does; the facing map where it is taught."""

from __future__ import annotations

import torch

from ropose.pose.loss import heatmap_loss


def test_the_facing_map_counts_only_where_it_is_taught() -> None:
    target = torch.zeros(2, 4, 8, 8)  # two joints, the background, the facing map
    pred = target.clone()
    pred[:, -1] = 1.0  # the facing map wrong everywhere
    joints = torch.ones(2, 2)
    assert float(heatmap_loss(pred, target, joints)) > 0  # without weights every extra map counts
    assert float(heatmap_loss(pred, target, joints, facing_weight=torch.zeros(2))) == 0.0
    half = float(heatmap_loss(pred, target, joints, facing_weight=torch.tensor([1.0, 0.0])))
    assert half == float(heatmap_loss(pred, target, joints)) / 2
