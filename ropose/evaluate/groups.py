"""Recall of groups of ground-truth boxes (pasted or simulated robots, crowded frames, sizes): where
a detector's misses are, not only how many there are."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ropose.evaluate.boxes import FrameBoxes, matched_ious


@dataclass(frozen=True)
class GroupRecall:
    instances: int
    recall: dict[float, float]  # IoU threshold -> recall (nan for an empty group)


def recall_by_group(frames: Sequence[FrameBoxes], groups: Mapping[str, Sequence[np.ndarray]], score_cut: float,
                    iou_thresholds: Sequence[float] = (0.5,)) -> dict[str, GroupRecall]:
    """Per group, its ground-truth count and recall at each IoU threshold with the predictions scoring at
    least ``score_cut`` (max-IoU one-to-one matching per frame, done once for all thresholds). A group is
    one boolean mask per frame over that frame's ground truth."""
    ious = [matched_ious(f.above(score_cut)) for f in frames]
    out: dict[str, GroupRecall] = {}
    for name, masks in groups.items():
        if len(masks) != len(frames):
            raise ValueError(f"group {name!r} has {len(masks)} masks for {len(frames)} frames")
        sel = np.concatenate([iou[np.asarray(m, dtype=bool)] for iou, m in zip(ious, masks, strict=True)])
        out[name] = GroupRecall(int(sel.size), {float(t): float((sel >= t).mean()) if sel.size else float("nan")
                                                for t in iou_thresholds})
    return out
