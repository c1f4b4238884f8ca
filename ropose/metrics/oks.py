"""COCO keypoint AP: object keypoint similarity (OKS) matching, scored by pycocotools, for any skeleton.

OKS compares a predicted pose with a true one through a Gaussian per keypoint whose width is the
keypoint's sigma times the instance's scale (the square root of its area); AP averages over OKS
thresholds 0.50:0.95 as COCO does.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# Per-keypoint sigmas. humanoid15: COCO's (cocoapi) for shoulders 0.079, elbows 0.072, wrists 0.062,
# hips 0.107, knees 0.087, ankles 0.089; COCO has no pelvis, chest or neck: the pelvis takes the hips'
# value, chest and neck the shoulders' (CrowdPose gives its neck 0.079 too). arm7: nobody has measured how
# people disagree on a robot's joints; every joint takes a shoulder's 0.079.
OKS_SIGMAS: dict[str, tuple[float, ...]] = {
    "humanoid15": (0.107, 0.079, 0.079, 0.079, 0.072, 0.062, 0.079, 0.072, 0.062, 0.107, 0.087, 0.089, 0.107,
                   0.087, 0.089),
    "arm7": (0.079,) * 7,
}
REPORTED = ("AP", "AP50", "AP75", "APm", "APl", "AR")


@dataclass(frozen=True)
class TruePose:
    image: int
    uv: np.ndarray  # (K, 2) image pixels
    visibility: np.ndarray  # (K,) 0 outside the image, 1 occluded, 2 visible (COCO's v)
    box: tuple[float, float, float, float]  # xyxy
    area: float  # COCO's scale: the instance's segment area in pixels
    ignore: bool = False  # counted neither as found nor as missed (COCO's crowd): too few joints to judge


@dataclass(frozen=True)
class PredictedPose:
    image: int
    uv: np.ndarray  # (K, 2)
    score: float


def sigmas_for(skeleton: str, keypoints: int) -> np.ndarray:
    sigmas = np.asarray(OKS_SIGMAS.get(skeleton, (0.079,) * keypoints), dtype=np.float64)
    if len(sigmas) != keypoints:
        raise ValueError(f"OKS sigmas of skeleton {skeleton}: {len(sigmas)} for {keypoints} keypoints")
    return sigmas


def oks_ap(truths: Sequence[TruePose], predictions: Sequence[PredictedPose], sigmas: np.ndarray
           ) -> dict[str, float]:
    """COCO keypoint AP@[.5:.95], AP50, AP75, AP medium / large and AR@[.5:.95] (-1 where nothing is true)."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    if not any(not t.ignore for t in truths):
        return dict.fromkeys(REPORTED, -1.0)
    if not predictions:
        return dict.fromkeys(REPORTED, 0.0)
    k = len(sigmas)
    images = sorted({t.image for t in truths} | {p.image for p in predictions})
    annotations = []
    for t in truths:
        x0, y0, x1, y1 = t.box
        flat = np.concatenate([np.where(t.visibility[:, None] > 0, t.uv, 0.0), t.visibility[:, None]], axis=1)
        annotations.append({"id": len(annotations) + 1, "image_id": t.image, "category_id": 1,
                            "iscrowd": int(t.ignore), "bbox": [x0, y0, x1 - x0, y1 - y0], "area": float(t.area),
                            "keypoints": flat.reshape(-1).tolist(), "num_keypoints": int((t.visibility > 0).sum())})
    results = [{"image_id": p.image, "category_id": 1, "score": float(p.score),
                "keypoints": np.concatenate([p.uv, np.ones((k, 1))], axis=1).reshape(-1).tolist()}
               for p in predictions]
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        gt = COCO()
        gt.dataset = {"images": [{"id": i} for i in images], "annotations": annotations,
                      "categories": [{"id": 1, "name": "x", "keypoints": [str(j) for j in range(k)]}]}
        gt.createIndex()
        ev = COCOeval(gt, gt.loadRes(results), "keypoints")
        ev.params.kpt_oks_sigmas = np.asarray(sigmas, dtype=np.float64)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    s = ev.stats  # keypoints: AP, AP50, AP75, APm, APl, AR, AR50, AR75, ARm, ARl
    return {"AP": float(s[0]), "AP50": float(s[1]), "AP75": float(s[2]), "APm": float(s[3]), "APl": float(s[4]),
            "AR": float(s[5])}
