"""Mining: frames where the detector missed an instance that the tracker predicted and the pose network then
confirmed become training samples, labelled by the system itself (thesis 4.3).

A frame is admitted when at least one of its instances came from the tracker's predicted box (no
detection covered it) and its pose has ``min_joints`` joints scoring ``keypoint_score`` or more. Its label
then holds every instance the application kept in that frame: the detections with their own boxes, and
the mined ones with the box of their joints, grown and clipped to the image as a label's box would be.
A frame with a tracker box whose pose was too weak to admit is rejected as a whole (also where the
application already left that box out for a pose under its own ``min_joints``): that instance would
otherwise be taught as background. A tracker box lying inside a detection of its category is a part of
that instance (a ghost of its track), not a miss, and is left out; so is one inside a detection of another
category (a robot's track gone onto a person), and one whose found joints' box lies inside a detection. A
`Referee` asks the person network about every robot: one it poses as confidently as the robot network does
is a person taken for a robot (far, dark people are: docs/stages/finetune.md), so a tracker box on one is
left out and a detection of one rejects the frame. Every label records where it came from (`provenance`).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from ropose.app.referee import taken_for
from ropose.app.source import SourceFrame
from ropose.app.stream import FrameResult, StreamApp
from ropose.finetune.config import MiningConfig
from ropose.instances import Instances
from ropose.metrics.boxes import iou_matrix
from ropose.pose.crop import joints_boxes
from ropose.pose.predict import PoseEstimator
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


@dataclass(frozen=True)
class Referee:
    """Another category's pose network asked about each instance of ``judged``: one it poses with at least
    ``joints`` joints scoring ``keypoint_score`` or more, and a mean joint score (a joint not found counts 0) at
    least the instance's own less ``margin``, is of its category, mistaken for ``judged``."""

    judged: str
    estimator: PoseEstimator
    joints: int
    margin: float
    keypoint_score: float

    @classmethod
    def from_config(cls, estimator: PoseEstimator | None, cfg: MiningConfig, judged: str = "robot"
                    ) -> Referee | None:
        """The referee ``cfg`` asks for; None where it asks for none or no network is there to ask."""
        if estimator is None or cfg.referee_joints is None or estimator.category == judged:
            return None
        return cls(judged, estimator, cfg.referee_joints, cfg.referee_margin, cfg.keypoint_score)

    def mistaken(self, result: FrameResult) -> dict[str, np.ndarray]:
        """Per judged category, which of the frame's instances (rows of ``result.instances``) are mistaken."""
        inst = result.instances.get(self.judged)
        if inst is None or not len(inst) or inst.keypoints is None or result.frame.image is None:
            return {}
        if not result.detected or not any(f.any() for f in result.from_tracker.values()):
            return {}  # no tracker box: nothing to mine, the frame is turned away whatever the verdict
        return {self.judged: taken_for(self.estimator, result.frame.image, inst, self.joints, self.margin,
                                       self.keypoint_score)}


def _detected_boxes(result: FrameResult) -> np.ndarray:
    """The (N, 4) boxes of the frame's detections, every category (no tracker box)."""
    parts = [inst.boxes[~result.from_tracker.get(c, np.zeros(len(inst), bool))] for c, inst in result.instances.items()]
    return np.concatenate(parts) if parts else np.zeros((0, 4))


def _mean_score(keypoints: np.ndarray, seen: np.ndarray) -> float:
    return float(keypoints[seen, 2].mean()) if seen.any() else 0.0


def _weak_miss(result: FrameResult, detected: np.ndarray, cfg: MiningConfig) -> bool:
    """Whether the application left out a tracker box for its weak pose (under ``app.min_joints``) that is no
    part of a ``detected`` box (any category's): an instance may be there, and the frame would teach it as
    background."""
    for boxes in result.weak.values():
        for b in boxes.tolist():
            if inside(Box(x0=b[0], y0=b[1], x1=b[2], y1=b[3]), detected) < cfg.max_inside:
                return True
    return False


def admit(result: FrameResult, cfg: MiningConfig, mistaken: Mapping[str, np.ndarray] | None = None
          ) -> tuple[list[MinedInstance] | None, str]:
    """The frame's instances if mining admits it, else None; and the reason (``admitted`` or why not).
    ``mistaken``: per category, its instances a `Referee` found to be of another category."""
    if result.frame.image is None:
        return None, "unreadable"
    if not result.detected:
        return None, "not_detected"  # tracking-first skipped the detector: a miss cannot be told
    size = (result.frame.image.shape[1], result.frame.image.shape[0])
    detected = _detected_boxes(result)
    if _weak_miss(result, detected, cfg):
        return None, "weak_pose"
    out: list[MinedInstance] = []
    mined = 0
    for category, inst in result.instances.items():
        flags = result.from_tracker.get(category, np.zeros(len(inst), bool))
        wrong = (mistaken or {}).get(category, np.zeros(len(inst), bool))
        kp = inst.keypoints if inst.keypoints is not None else np.zeros((len(inst), 0, 3))
        seen = visible_joints(kp, cfg.keypoint_score) if kp.shape[1] else np.zeros((len(inst), 0), bool)
        for row in range(len(inst)):
            joints = int(seen[row].sum())
            if not flags[row]:
                if wrong[row]:
                    return None, "mistaken"  # its label would teach another category's object as this one
                box = Box(x0=inst.boxes[row, 0], y0=inst.boxes[row, 1], x1=inst.boxes[row, 2], y1=inst.boxes[row, 3])
                out.append(MinedInstance(category, box.clip(*size), DETECTOR_RULE, float(inst.scores[row]), joints,
                                         kp[row]))
                continue
            tracker_box = Box(x0=inst.boxes[row, 0], y0=inst.boxes[row, 1], x1=inst.boxes[row, 2],
                              y1=inst.boxes[row, 3])
            if inside(tracker_box, detected) >= cfg.max_inside or wrong[row]:
                continue  # a part of a detected instance, or another category's (a ghost of its track): no miss
            if joints < cfg.min_joints:
                return None, "weak_pose"
            box = joints_box(kp[row], seen[row], cfg.box_enlarge, size)
            if inside(box, detected) >= cfg.max_inside:
                continue  # the pose it found lies on a detected instance: that one, posed again
            if min(box.width, box.height) < cfg.min_box_side:
                return None, "thin_box"
            out.append(MinedInstance(category, box, MINED_RULE, _mean_score(kp[row], seen[row]), joints, kp[row]))
            mined += 1
    if not mined:
        return None, "no_miss"
    return out, "admitted"


def mine_stream(app: StreamApp, frames: Iterable[SourceFrame], cfg: MiningConfig, counts: MiningCounts,
                referee: Referee | None = None) -> list[MinedFrame]:
    """Run the application over one stream's frames; the admitted ones (every ``cfg.every``-th)."""
    out: list[MinedFrame] = []
    streak = 0
    for frame in frames:
        result = app.process(frame)
        counts.frames += 1
        instances, reason = admit(result, cfg, referee.mistaken(result) if referee is not None else None)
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
@dataclass
class LabelCounts:
    """One rule's labels against the ground truth: matched at IoU >= 0.5 (``correct``), loose (0.2 to 0.5),
    ghosts (below 0.2: nothing there) and duplicates (their ground truth already taken by another label)."""

    labels: int = 0
    correct: int = 0
    loose: int = 0
    ghost: int = 0
    duplicate: int = 0

    @property
    def precision(self) -> float:
        return self.correct / self.labels if self.labels else math.nan

    def add(self, verdict: str) -> None:
        self.labels += 1
        setattr(self, verdict, getattr(self, verdict) + 1)


@dataclass(frozen=True)
class Audit:
    """Every label of the admitted frames against the ground truth, per rule (the mined boxes and the detections
    taught beside them), the ground-truth instances no label holds (taught as background), and the frames with
    any wrong label or unlabelled instance."""

    mined: LabelCounts
    detected: LabelCounts
    unlabelled: int
    wrong_frames: int

    @property
    def labels_precision(self) -> float:
        """Of everything the finetune is taught as an instance, the share that is one."""
        n = self.mined.labels + self.detected.labels
        return (self.mined.correct + self.detected.correct) / n if n else math.nan

    def as_metrics(self) -> dict[str, float]:
        m, d = self.mined, self.detected
        out: dict[str, float] = {"mined_boxes": m.labels, "correct": m.correct}
        if m.labels:  # none mined: no precision to state
            out["precision_0.5"] = m.precision
        out |= {"loose": m.loose, "ghost": m.ghost, "duplicate": m.duplicate, "detector_labels": d.labels,
                "detector_correct": d.correct, "detector_loose": d.loose, "detector_ghost": d.ghost,
                "detector_duplicate": d.duplicate}
        if m.labels + d.labels:
            out["labels_precision_0.5"] = self.labels_precision
        return out | {"unlabelled_ground_truth": self.unlabelled, "wrong_frames": self.wrong_frames}


def _verdict(iou: np.ndarray, taken: np.ndarray) -> tuple[str, int]:
    """A label's verdict from its IoU with each ground-truth box, and the box it takes (-1: none): the best free
    one at 0.5 or more; else a duplicate where only taken ones reach 0.5; else loose or a ghost."""
    free = np.where(taken, -1.0, iou)
    if len(iou) and free.max() >= 0.5:
        return "correct", int(free.argmax())
    if len(iou) and iou.max() >= 0.5:
        return "duplicate", -1
    return ("loose" if len(iou) and iou.max() >= 0.2 else "ghost"), -1


def audit(frames: list[MinedFrame], truth: dict[tuple[str, str], Instances]) -> Audit:
    """``truth``: per (stream, frame name) its ground-truth instances (`Instances.from_labels`). Detections take
    their ground truth first (they are the application's own boxes), then the mined boxes."""
    counts = {DETECTOR_RULE: LabelCounts(), MINED_RULE: LabelCounts()}
    unlabelled = wrong = 0
    for f in frames:
        gt = truth.get((f.stream, f.name), Instances.empty())
        bad = False
        for category in {i.category for i in f.instances} | set(gt.categories.tolist()):
            g = gt.of(category).boxes
            mine = [i for i in f.instances if i.category == category]
            labelled = np.array([i.box.as_xyxy() for i in mine]).reshape(-1, 4)
            iou = iou_matrix(labelled, g) if len(g) else np.zeros((len(labelled), 0))
            taken = np.zeros(len(g), bool)
            for r in np.argsort([i.rule != DETECTOR_RULE for i in mine], kind="stable"):
                verdict, box = _verdict(iou[r], taken)
                counts[mine[r].rule].add(verdict)
                bad |= verdict != "correct"
                if box >= 0:
                    taken[box] = True
            covered = (iou >= 0.2).any(axis=0) if len(labelled) else np.zeros(len(g), bool)
            unlabelled += int((~covered).sum())
            bad |= bool((~covered).any())
        wrong += bad
    return Audit(counts[MINED_RULE], counts[DETECTOR_RULE], unlabelled, wrong)
