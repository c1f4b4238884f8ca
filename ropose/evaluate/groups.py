"""Recall of groups of ground-truth boxes (pasted or simulated robots, crowded frames, sizes): where
a detector's misses are, not only how many there are."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ropose.detect.data import DetectionDataset, frame_boxes
from ropose.metrics.boxes import FrameBoxes, greedy_match, iou_matrix, matched_ious
from ropose.structures import Category, Visibility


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
               "miss.taken", "miss.scored_low", "miss.loose", "miss.no_box")


def error_kinds(frames: Sequence[FrameBoxes], others: Sequence[FrameBoxes], score_cut: float) -> dict[str, int]:
    """Why the false positives and the misses at IoU 0.5 and ``score_cut`` happened, counted; ``others``
    holds the same frames' boxes of the other class (its ground truth is what a box may sit on instead).

    fp.duplicate: IoU >= 0.5 with a ground truth another box took; fp.part: IoU 0.1-0.5 with one (a part
    of it, or a loose box); fp.other_class: on the other class's ground truth (IoU >= 0.3); fp.background:
    none of those. A miss (as in `recall_by_group`): miss.taken: a box above the cut at IoU >= 0.5 with it went
    to another ground truth (two instances, one box); miss.scored_low: a box under the cut at IoU >= 0.5 (the box
    was there, its score was not); else by its best box at any score: miss.loose: 0.2-0.5; miss.no_box: under
    0.2."""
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
        missed = frame.gt[matched_ious(cut) < 0.5]
        taken = iou_matrix(missed, cut.pred).max(1, initial=0.0) >= 0.5
        low = ~taken & (iou_matrix(missed, frame.pred[frame.scores < score_cut]).max(1, initial=0.0) >= 0.5)
        best = iou_matrix(missed, frame.pred).max(1, initial=0.0)
        counts["miss.taken"] += int(taken.sum())
        counts["miss.scored_low"] += int(low.sum())
        rest = ~taken & ~low
        counts["miss.loose"] += int((rest & (best >= 0.2) & (best < 0.5)).sum())
        counts["miss.no_box"] += int((rest & (best < 0.2)).sum())
    return counts


def robot_groups(dataset: DetectionDataset, min_box_side: float) -> dict[str, list[np.ndarray]]:
    """Masks over each frame's robot ground truth (in `DetectionDataset.targets` order): robots of the
    simulation or pasted by composite (named in the frame's clutter provenance), pasted in front of it or behind,
    alone in the frame or not, cut by the image border or not, by how many joints show (occluded or
    outside the image count as hidden), and quartiles of box area."""
    attrs = []  # per frame: (pasted, crowded, border, area, in front, hidden joints) per robot box
    for (r, camera, index), (w, h) in zip(dataset.keys, dataset.sizes, strict=True):
        label = dataset.readers[r].frame(camera, index).label
        front = {c.get("instance_id"): bool(c.get("front")) for c in label.provenance.get("clutter", [])}  # pasted
        kept = [i for i in label.instances if i.category == Category.ROBOT
                and len(frame_boxes([i], w, h, min_box_side)[0]) == 1]  # the boxes the dataset kept
        rows = []
        for inst in kept:
            b = inst.box.clip(w, h)  # type: ignore[union-attr]  (kept boxes exist)
            rows.append((inst.instance_id in front, len(kept) > 1,
                         b.x0 <= 1 or b.y0 <= 1 or b.x1 >= w - 1 or b.y1 >= h - 1, b.area,
                         front.get(inst.instance_id, False),
                         sum(k.visibility != Visibility.VISIBLE for k in inst.keypoints)))
        attrs.append(np.array(rows, dtype=np.float64).reshape(-1, 6))
    areas = np.concatenate([a[:, 3] for a in attrs]) if attrs else np.zeros(0)
    edges = np.quantile(areas, [0.25, 0.5, 0.75]) if len(areas) else np.zeros(3)
    out: dict[str, list[np.ndarray]] = {
        "simulated": [a[:, 0] == 0 for a in attrs], "pasted": [a[:, 0] == 1 for a in attrs],
        "pasted_in_front": [(a[:, 0] == 1) & (a[:, 4] == 1) for a in attrs],
        "pasted_behind": [(a[:, 0] == 1) & (a[:, 4] == 0) for a in attrs],
        "alone": [a[:, 1] == 0 for a in attrs], "with_other_robots": [a[:, 1] == 1 for a in attrs],
        "inside_image": [a[:, 2] == 0 for a in attrs], "cut_by_border": [a[:, 2] == 1 for a in attrs]}
    for name, lo, hi in (("joints_hidden_0", 0, 0), ("joints_hidden_1_2", 1, 2), ("joints_hidden_3_plus", 3, 99)):
        out[name] = [(a[:, 5] >= lo) & (a[:, 5] <= hi) for a in attrs]
    for q, (lo, hi) in enumerate(zip([-np.inf, *edges], [*edges, np.inf], strict=True)):
        out[f"area_q{q + 1}"] = [(a[:, 3] > lo) & (a[:, 3] <= hi) for a in attrs]
    return out


def groups_markdown(groups: Mapping[str, GroupRecall], errors: Mapping[str, int]) -> str:
    """The report of `recall_by_group` (at IoU 0.5 and 0.2) and `error_kinds`."""
    return ("# Robot recall by kind of ground truth (test, at the model's robot cut)\n\n"
            "| group | instances | recall@0.5 | recall@0.2 |\n|---|---|---|---|\n"
            + "".join(f"| {k} | {g.instances} | {g.recall[0.5]:.4f} | {g.recall[0.2]:.4f} |\n"
                      for k, g in groups.items())
            + "\n## Robot false positives and misses at IoU 0.5, by kind (`ropose.evaluate.groups.error_kinds`)\n\n"
            "| kind | count |\n|---|---|\n" + "".join(f"| {k} | {v} |\n" for k, v in errors.items()))
