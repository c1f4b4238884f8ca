"""Recall of groups of ground-truth boxes (pasted or simulated robots, crowded frames, sizes): where
a detector's misses are, not only how many there are."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ropose.evaluate.boxes import FrameBoxes, matched_ious


def recall_by_group(frames: Sequence[FrameBoxes], groups: Mapping[str, Sequence[np.ndarray]], score_cut: float,
                    threshold: float = 0.5) -> dict[str, dict[str, float]]:
    """Per group, its ground-truth count and recall at IoU ``threshold`` with the predictions scoring at
    least ``score_cut`` (max-IoU one-to-one matching per frame). A group is one boolean mask per frame
    over that frame's ground truth."""
    ious = [matched_ious(f.above(score_cut)) for f in frames]
    out: dict[str, dict[str, float]] = {}
    for name, masks in groups.items():
        if len(masks) != len(frames):
            raise ValueError(f"group {name!r} has {len(masks)} masks for {len(frames)} frames")
        sel = np.concatenate([iou[np.asarray(m, dtype=bool)] for iou, m in zip(ious, masks, strict=True)])
        recall = float((sel >= threshold).mean()) if sel.size else float("nan")
        out[name] = {"instances": int(sel.size), "recall": recall}
    return out
