"""Recall of groups of ground-truth boxes (pasted or simulated robots, crowded frames, sizes): where
a detector's misses are, not only how many there are."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ropose.evaluate.boxes import FrameBoxes, greedy_match, iou_matrix, matched_ious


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


ERROR_KINDS = ("fp.duplicate", "fp.part", "fp.other_class", "fp.background",
               "miss.scored_low", "miss.loose", "miss.no_box")


def error_kinds(frames: Sequence[FrameBoxes], others: Sequence[FrameBoxes], score_cut: float) -> dict[str, int]:
    """Why the false positives and the misses at IoU 0.5 and ``score_cut`` happened, counted; ``others``
    holds the same frames' boxes of the other class (its ground truth is what a box may sit on instead).

    fp.duplicate: IoU >= 0.5 with a ground truth another box took; fp.part: IoU 0.1-0.5 with one (a part
    of it, or a loose box); fp.other_class: on the other class's ground truth (IoU >= 0.3); fp.background:
    none of those. A miss (as in `recall_by_group`) by its best box at any score: miss.scored_low: IoU >= 0.5
    (the box was there, its score was not); miss.loose: 0.2-0.5; miss.no_box: under 0.2."""
    counts = dict.fromkeys(ERROR_KINDS, 0)
    for frame, other in zip(frames, others, strict=True):
        cut = frame.above(score_cut)
        fp = cut.pred[~greedy_match(cut, 0.5)]
        own = iou_matrix(fp, frame.gt).max(1, initial=0.0)
        on_other = iou_matrix(fp, other.gt).max(1, initial=0.0) >= 0.3
        counts["fp.duplicate"] += int((own >= 0.5).sum())
        counts["fp.part"] += int(((own >= 0.1) & (own < 0.5)).sum())
        counts["fp.other_class"] += int(((own < 0.1) & on_other).sum())
        counts["fp.background"] += int(((own < 0.1) & ~on_other).sum())
        best = iou_matrix(frame.gt[matched_ious(cut) < 0.5], frame.pred).max(1, initial=0.0)
        counts["miss.scored_low"] += int((best >= 0.5).sum())
        counts["miss.loose"] += int(((best >= 0.2) & (best < 0.5)).sum())
        counts["miss.no_box"] += int((best < 0.2).sum())
    return counts
