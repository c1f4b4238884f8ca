"""The keypoint network's loss: weighted heatmap MSE (thesis eq. 3.13)."""

from __future__ import annotations

import torch


def heatmap_loss(pred: torch.Tensor, target: torch.Tensor, joint_weight: torch.Tensor,
                 foreground_weight: float = 0.0, facing_weight: torch.Tensor | None = None) -> torch.Tensor:
    """MSE over all maps (eq. 3.13); a joint's map counts only where its label does (the background
    map always). ``foreground_weight`` > 0 weighs each joint-map pixel by 1 + fw * target: the peaks
    cover ~3 % of a map, and from scratch plain MSE first learns to predict zeros everywhere.
    ``facing_weight`` (B,): the last map is the facing map, counted where the instance is not side on."""
    b, maps = pred.shape[:2]
    k = joint_weight.shape[1]
    err = (pred.float() - target) ** 2
    if foreground_weight > 0:
        err = torch.cat([err[:, :k] * (1 + foreground_weight * target[:, :k]), err[:, k:]], dim=1)
    w = torch.ones((b, maps), dtype=torch.float32, device=pred.device)
    w[:, :k] = joint_weight
    if facing_weight is not None:
        w[:, -1] = facing_weight
    return (err.mean(dim=(2, 3)) * w).mean()
