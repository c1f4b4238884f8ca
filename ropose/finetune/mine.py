"""Mining: frames where the detector missed an instance that the tracker predicted and the pose network then
confirmed become training samples, labelled by the system itself (thesis 4.3).

A frame is admitted when at least one of its instances came from the tracker's predicted box (no
detection covered it) and its pose has ``min_joints`` joints scoring ``keypoint_score`` or more. Its label
then holds every instance the application kept in that frame: the detections with their own boxes, and
the mined ones with the box of their joints, grown and clipped to the image as a label's box would be.
A frame with a tracker box whose pose was too weak to admit is rejected as a whole: that instance would
otherwise be taught as background. A tracker box lying inside a detection of its category is a part of
that instance (a ghost of its track), not a miss, and is left out. Every label records where it came
from (`provenance`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from ropose.app.source import SourceFrame
from ropose.app.stream import FrameResult, StreamApp
from ropose.finetune.config import MiningConfig
from ropose.instances import Instances
from ropose.metrics.boxes import iou_matrix
from ropose.pose.crop import joints_boxes
from ropose.structures import Box
from ropose.track.descriptor import visible_joints

DETECTOR_RULE = "detector"
MINED_RULE = "tracker+pose"


@dataclass(frozen=True)
class MinedInstance:
    """One instance of an admitted frame: its box, category, where the box came from (``rule``), the
    detector's score (or the pose's mean joint score for a mined one), the joints found and its keypoints."""

    category: str
    box: Box
    rule: str
    score: float
    joints: int
    keypoints: np.ndarray  # (K, 3) x, y, score; K = 0 where no pose network runs for the category


@dataclass(frozen=True)
class MinedFrame:
    """An admitted frame: which stream and frame it is, its pixels and its self-made instances."""

    stream: str
    name: str
    index: int
    image: np.ndarray
    instances: list[MinedInstance]

    @property
    def mined(self) -> list[MinedInstance]:
        return [i for i in self.instances if i.rule == MINED_RULE]


@dataclass
class MiningCounts:
    """Why frames were or were not admitted, over everything mined so far."""

    frames: int = 0
    admitted: int = 0
    reasons: Counter[str] = field(default_factory=Counter)

    def as_metrics(self) -> dict[str, float]:
        return {"frames": self.frames, "admitted": self.admitted,
                **{f"rejected.{k}": v for k, v in sorted(self.reasons.items())}}


def joints_box(keypoints: np.ndarray, seen: np.ndarray, enlarge: float, size: tuple[int, int]) -> Box:
    """The found joints' box (each joint's pixel included, as `keypoint_box`), grown by ``enlarge`` x its
    diagonal per side and clipped to the ``size`` (w, h) image."""
    x0, y0, x1, y1 = joints_boxes(keypoints[None], seen[None], enlarge, *size)[0].tolist()
    return Box(x0=x0, y0=y0, x1=x1, y1=y1)


def inside(box: Box, others: np.ndarray) -> float:
    """The largest share of ``box``'s area that one of the (N, 4) xyxy ``others`` covers."""
    if not len(others) or box.area <= 0:
        return 0.0
    b = np.array(box.as_xyxy())
    wh = np.clip(np.minimum(b[2:], others[:, 2:]) - np.maximum(b[:2], others[:, :2]), 0, None)
    return float((wh[:, 0] * wh[:, 1]).max() / box.area)


def _mean_score(keypoints: np.ndarray, seen: np.ndarray) -> float:
    return float(keypoints[seen, 2].mean()) if seen.any() else 0.0


def admit(result: FrameResult, cfg: MiningConfig) -> tuple[list[MinedInstance] | None, str]:
    """The frame's instances if mining admits it, else None; and the reason (``admitted`` or why not)."""
    if result.frame.image is None:
        return None, "unreadable"
    if not result.detected:
        return None, "not_detected"  # tracking-first skipped the detector: a miss cannot be told
    size = (result.frame.image.shape[1], result.frame.image.shape[0])
    out: list[MinedInstance] = []
    mined = 0
    for category, inst in result.instances.items():
        flags = result.from_tracker.get(category, np.zeros(len(inst), bool))
        kp = inst.keypoints if inst.keypoints is not None else np.zeros((len(inst), 0, 3))
        seen = visible_joints(kp, cfg.keypoint_score) if kp.shape[1] else np.zeros((len(inst), 0), bool)
        for row in range(len(inst)):
            joints = int(seen[row].sum())
            if not flags[row]:
                box = Box(x0=inst.boxes[row, 0], y0=inst.boxes[row, 1], x1=inst.boxes[row, 2], y1=inst.boxes[row, 3])
                out.append(MinedInstance(category, box.clip(*size), DETECTOR_RULE, float(inst.scores[row]), joints,
                                         kp[row]))
                continue
            tracker_box = Box(x0=inst.boxes[row, 0], y0=inst.boxes[row, 1], x1=inst.boxes[row, 2],
                              y1=inst.boxes[row, 3])
            if inside(tracker_box, inst.boxes[~flags]) >= cfg.max_inside:
                continue  # a part of a detected instance (a ghost of its track): no miss, and no reason to reject
            if joints < cfg.min_joints:
                return None, "weak_pose"
            box = joints_box(kp[row], seen[row], cfg.box_enlarge, size)
            if min(box.width, box.height) < cfg.min_box_side:
                return None, "thin_box"
            out.append(MinedInstance(category, box, MINED_RULE, _mean_score(kp[row], seen[row]), joints, kp[row]))
            mined += 1
    if not mined:
        return None, "no_miss"
    return out, "admitted"


def mine_stream(app: StreamApp, frames: Iterable[SourceFrame], cfg: MiningConfig, counts: MiningCounts
                ) -> list[MinedFrame]:
    """Run the application over one stream's frames; the admitted ones (every ``cfg.every``-th)."""
    out: list[MinedFrame] = []
    streak = 0
    for frame in frames:
        result = app.process(frame)
        counts.frames += 1
        instances, reason = admit(result, cfg)
        if instances is None:
            counts.reasons[reason] += 1
            continue
        streak += 1
        if (streak - 1) % cfg.every:
            counts.reasons["every"] += 1
            continue
        counts.admitted += 1
        assert frame.image is not None
        out.append(MinedFrame(frame.stream, frame.name, frame.index, frame.image, instances))
    return out


# --- how good the self-made labels are, where ground truth exists (sim) ----------------------------------
@dataclass(frozen=True)
class Audit:
    """Mined boxes against the ground truth: matched at IoU >= 0.5, loose (0.2 to 0.5), ghosts (below
    0.2: nothing there), duplicates (their ground truth already taken), and the ground-truth instances
    of admitted frames that no label holds (taught as background)."""

    mined: int
    correct: int
    loose: int
    ghost: int
    duplicate: int
    unlabelled: int
    wrong_frames: int

    @property
    def precision(self) -> float:
        return self.correct / self.mined if self.mined else math.nan

    def as_metrics(self) -> dict[str, float]:
        precision = {"precision_0.5": self.precision} if self.mined else {}  # none mined: no precision to state
        return {"mined_boxes": self.mined, "correct": self.correct, **precision, "loose": self.loose,
                "ghost": self.ghost, "duplicate": self.duplicate, "unlabelled_ground_truth": self.unlabelled,
                "wrong_frames": self.wrong_frames}


def audit(frames: list[MinedFrame], truth: dict[tuple[str, str], Instances]) -> Audit:
    """``truth``: per (stream, frame name) its ground-truth instances (`Instances.from_labels`)."""
    n = correct = loose = ghost = dup = unlabelled = wrong = 0
    for f in frames:
        gt = truth.get((f.stream, f.name), Instances.empty())
        bad = False
        for category in {i.category for i in f.instances} | set(gt.categories.tolist()):
            g = gt.of(category).boxes
            labelled = np.array([i.box.as_xyxy() for i in f.instances if i.category == category]).reshape(-1, 4)
            rules = [i.rule for i in f.instances if i.category == category]
            iou = iou_matrix(labelled, g) if len(g) else np.zeros((len(labelled), 0))
            taken = np.zeros(len(g), bool)
            for r in np.argsort([rule != DETECTOR_RULE for rule in rules], kind="stable"):  # detections first
                best = int(iou[r].argmax()) if len(g) else -1
                hit = best >= 0 and iou[r, best] >= 0.5
                if rules[r] == MINED_RULE:
                    n += 1
                    if hit and not taken[best]:
                        correct += 1
                    elif hit:
                        dup, bad = dup + 1, True
                    elif best >= 0 and iou[r, best] >= 0.2:
                        loose, bad = loose + 1, True
                    else:
                        ghost, bad = ghost + 1, True
                if hit:
                    taken[best] = True
            covered = (iou >= 0.2).any(axis=0) if len(labelled) else np.zeros(len(g), bool)
            unlabelled += int((~covered).sum())
            bad |= bool((~covered).any())
        wrong += bad
    return Audit(n, correct, loose, ghost, dup, unlabelled, wrong)
