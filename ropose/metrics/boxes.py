"""Box metrics of the detector: COCO AP (pycocotools) and the thesis's view with proper matching.

The original matched predictions to ground truth by list index and counted true negatives as true
positives. Here every ground-truth box is matched to at most one prediction and vice versa:
for AP, predictions in falling score order each take the best-overlapping unmatched ground
truth (COCO and VOC do this); for mIoU, a maximum-IoU one-to-one assignment (Hungarian), where a
ground truth left without a prediction counts IoU 0.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from ropose.structures import Category, Detection


@dataclass(frozen=True)
class FrameBoxes:
    """One frame's ground truth and predictions of one category: xyxy boxes in image pixels."""

    gt: np.ndarray  # (N, 4)
    pred: np.ndarray  # (M, 4)
    scores: np.ndarray  # (M,)

    @classmethod
    def of(cls, gt: np.ndarray, detections: Sequence[Detection], category: Category) -> FrameBoxes:
        mine = [d for d in detections if d.category == category]
        return cls(np.asarray(gt, dtype=np.float64).reshape(-1, 4),
                   np.array([d.box.as_xyxy() for d in mine], dtype=np.float64).reshape(-1, 4),
                   np.array([d.score for d in mine], dtype=np.float64))

    def above(self, score: float) -> FrameBoxes:
        keep = self.scores >= score
        return FrameBoxes(self.gt, self.pred[keep], self.scores[keep])


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 4) x (M, 4) xyxy -> (N, M) intersection over union."""
    a, b = np.asarray(a, dtype=np.float64).reshape(-1, 4), np.asarray(b, dtype=np.float64).reshape(-1, 4)
    wh = np.minimum(a[:, None, 2:], b[None, :, 2:])
    wh -= np.maximum(a[:, None, :2], b[None, :, :2])
    np.maximum(wh, 0.0, out=wh)
    inter = wh[..., 0] * wh[..., 1]
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :]
    union -= inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def greedy_match(frame: FrameBoxes, threshold: float) -> np.ndarray:
    """(M,) bool: each prediction, in falling score order, is a true positive if an unmatched ground
    truth overlaps it by IoU >= threshold (it takes the best such one)."""
    tp = np.zeros(len(frame.pred), dtype=bool)
    if len(frame.gt) == 0 or len(frame.pred) == 0:
        return tp
    iou = iou_matrix(frame.gt, frame.pred)
    taken = np.zeros(len(frame.gt), dtype=bool)
    for j in np.argsort(-frame.scores, kind="stable"):
        cand = np.where(taken, -1.0, iou[:, j])
        i = int(np.argmax(cand))
        if cand[i] >= threshold:
            taken[i] = tp[j] = True
    return tp


def pr_curve(frames: Sequence[FrameBoxes], threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Precision, recall and score over all predictions in falling score order, and AP: the area
    under the PR curve with precision made monotone (all-point interpolation)."""
    n_gt = sum(len(f.gt) for f in frames)
    tp = np.concatenate([greedy_match(f, threshold) for f in frames]) if frames else np.zeros(0, bool)
    scores = np.concatenate([f.scores for f in frames]) if frames else np.zeros(0)
    order = np.argsort(-scores, kind="stable")
    tp, scores = tp[order], scores[order]
    ctp, cfp = np.cumsum(tp), np.cumsum(~tp)
    recall = ctp / max(n_gt, 1)
    precision = ctp / np.maximum(ctp + cfp, 1)
    if n_gt == 0 or len(tp) == 0:
        return precision, recall, scores, 0.0
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    r = np.concatenate([[0.0], recall])
    return precision, recall, scores, float(np.sum((r[1:] - r[:-1]) * envelope))


def best_f1_threshold(frames: Sequence[FrameBoxes], threshold: float = 0.5) -> tuple[float, float]:
    """The score cut that maximises F1 at IoU ``threshold``, and that F1 (0.0, 0.0 without predictions).
    Exact from the PR curve: greedy matching runs in score order, so a cut's true positives are the
    curve's prefix. A cut falls only after the last of equal scores (``score >= cut`` keeps ties)."""
    return best_f1_on_curve(*pr_curve(frames, threshold)[:3])


def best_f1_on_curve(precision: np.ndarray, recall: np.ndarray, scores: np.ndarray) -> tuple[float, float]:
    """`best_f1_threshold` on a PR curve already computed (`pr_curve`'s first three results)."""
    if len(scores) == 0:
        return 0.0, 0.0
    with np.errstate(invalid="ignore"):
        f1 = np.where(precision + recall > 0, 2 * precision * recall / (precision + recall), 0.0)
    at_cut = np.r_[scores[1:] != scores[:-1], True]
    i = int(np.argmax(np.where(at_cut, f1, -1.0)))
    return float(scores[i]), float(f1[i])


def prf(frames: Sequence[FrameBoxes], threshold: float) -> tuple[float, float, float]:
    """Precision, recall, F1 of the predictions as given (already cut at the score threshold)."""
    tp = sum(int(greedy_match(f, threshold).sum()) for f in frames)
    n_pred = sum(len(f.pred) for f in frames)
    n_gt = sum(len(f.gt) for f in frames)
    p = tp / n_pred if n_pred else 0.0
    r = tp / n_gt if n_gt else 0.0
    return p, r, (2 * p * r / (p + r) if p + r else 0.0)


def matched_ious(frame: FrameBoxes) -> np.ndarray:
    """(N,) IoU of each ground truth with its prediction under the max-IoU one-to-one assignment; 0 if none."""
    out = np.zeros(len(frame.gt))
    if len(frame.gt) and len(frame.pred):
        iou = iou_matrix(frame.gt, frame.pred)
        rows, cols = linear_sum_assignment(-iou)
        out[rows] = iou[rows, cols]
    return out


def mean_iou(frames: Sequence[FrameBoxes]) -> float:
    ious = np.concatenate([matched_ious(f) for f in frames]) if frames else np.zeros(0)
    return float(ious.mean()) if len(ious) else 0.0


def coco_ap(frames: Sequence[FrameBoxes]) -> dict[str, float]:
    """AP@[.5:.95], AP50, AP75 of one category with pycocotools (-1 where there is no ground truth)."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    images, annotations, results = [], [], []
    for i, f in enumerate(frames):
        images.append({"id": i})
        for b in f.gt:
            annotations.append({"id": len(annotations) + 1, "image_id": i, "category_id": 1, "iscrowd": 0,
                                "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]],
                                "area": float((b[2] - b[0]) * (b[3] - b[1]))})
        results += [{"image_id": i, "category_id": 1, "bbox": [b[0], b[1], b[2] - b[0], b[3] - b[1]], "score": s}
                    for b, s in zip(f.pred.tolist(), f.scores.tolist(), strict=True)]
    if not annotations:
        return {"AP": -1.0, "AP50": -1.0, "AP75": -1.0}
    if not results:
        return {"AP": 0.0, "AP50": 0.0, "AP75": 0.0}
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        gt = COCO()
        gt.dataset = {"images": images, "annotations": annotations, "categories": [{"id": 1, "name": "x"}]}
        gt.createIndex()
        ev = COCOeval(gt, gt.loadRes(results), "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return {"AP": float(ev.stats[0]), "AP50": float(ev.stats[1]), "AP75": float(ev.stats[2])}


IOU_THRESHOLDS = tuple(round(t, 2) for t in np.arange(0.05, 0.96, 0.05))


def box_report(frames: Sequence[FrameBoxes], score_threshold: float) -> dict[str, float]:
    """Every number of one category: COCO AP, AP as the area under the PR curve at IoU 0.5, the best
    F1@0.5 over all score cuts, and at ``score_threshold`` precision/recall/F1 at IoU 0.2/0.5/0.8 and mIoU."""
    out = {f"coco_{k}": v for k, v in coco_ap(frames).items()}
    precision, recall, scores, out["ap_50"] = pr_curve(frames, 0.5)
    out["best_f1_0.5"] = best_f1_on_curve(precision, recall, scores)[1]  # at the best cut: comparable across epochs
    cut = [f.above(score_threshold) for f in frames]
    for t in (0.2, 0.5, 0.8):
        p, r, f1 = prf(cut, t)
        out |= {f"precision_{t}": p, f"recall_{t}": r, f"f1_{t}": f1}
    out["miou"] = mean_iou(cut)
    out["ground_truth"] = float(sum(len(f.gt) for f in frames))
    out["predictions"] = float(sum(len(f.pred) for f in cut))
    return out


def f1_over_iou(frames: Sequence[FrameBoxes], score_threshold: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                                np.ndarray]:
    """Precision, recall and F1 at every IoU threshold of `IOU_THRESHOLDS` (the thesis's figures)."""
    cut = [f.above(score_threshold) for f in frames]
    rows = np.array([prf(cut, t) for t in IOU_THRESHOLDS])
    return np.array(IOU_THRESHOLDS), rows[:, 0], rows[:, 1], rows[:, 2]
