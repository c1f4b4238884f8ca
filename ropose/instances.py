"""`Instances`: what was found in one image, as arrays (in the spirit of detectron2's Instances).

The runtime counterpart of the pydantic label types: the detector returns them, the pose estimator
fills their keypoints, the tracker their track ids, the application writes them out. Converting to
and from `Detection` and `InstanceLabel` keeps one vocabulary across files and memory.
"""

from __future__ import annotations

from collections.abc import Sequence
from copy import copy
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ropose.structures import Box, Category, Detection, InstanceLabel

NO_TRACK = -1


@dataclass(frozen=True)
class Instances:
    """N things in one image. ``boxes`` (N, 4) xyxy image pixels, ``scores`` (N,) in [0, 1], ``categories``
    (N,) category names; optional ``keypoints`` (N, K, 3) x, y, score (a label's score is 1 where the joint
    is in the image, 0 where not) and ``track_ids`` (N,) int64, NO_TRACK where none."""

    boxes: np.ndarray
    scores: np.ndarray
    categories: np.ndarray
    keypoints: np.ndarray | None = None
    track_ids: np.ndarray | None = None

    def __post_init__(self) -> None:
        boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 4)
        n = len(boxes)
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(self, "scores", _vector(self.scores, n, np.float64, "scores"))
        object.__setattr__(self, "categories", _vector(self.categories, n, np.dtype("<U16"), "categories"))
        if not np.isfinite(boxes).all():
            raise ValueError("Instances.boxes: non-finite coordinates")
        if self.keypoints is not None:
            kp = np.asarray(self.keypoints, dtype=np.float64)
            if kp.ndim != 3 or kp.shape[0] != n or kp.shape[2] != 3:
                raise ValueError(f"Instances.keypoints: expected ({n}, K, 3), got {kp.shape}")
            object.__setattr__(self, "keypoints", kp)
        if self.track_ids is not None:
            object.__setattr__(self, "track_ids", _vector(self.track_ids, n, np.int64, "track_ids"))

    def __len__(self) -> int:
        return len(self.boxes)

    def __getitem__(self, index: Any) -> Instances:
        """A subset: by a boolean mask, an index array or a slice (an int keeps the instance as a batch of 1)."""
        index = [index] if isinstance(index, int | np.integer) else index
        return Instances(self.boxes[index], self.scores[index], self.categories[index],
                         None if self.keypoints is None else self.keypoints[index],
                         None if self.track_ids is None else self.track_ids[index])

    def of(self, category: Category | str) -> Instances:
        return self[self.categories == str(category)]

    def with_keypoints(self, keypoints: np.ndarray) -> Instances:
        return replace(self, keypoints=keypoints)

    def with_track_ids(self, track_ids: np.ndarray) -> Instances:
        out = copy(self)  # the other fields are checked already: only the ids are new
        object.__setattr__(out, "track_ids", _vector(track_ids, len(self), np.int64, "track_ids"))
        return out

    @classmethod
    def empty(cls, num_keypoints: int | None = None) -> Instances:
        kp = None if num_keypoints is None else np.zeros((0, num_keypoints, 3))
        return cls(np.zeros((0, 4)), np.zeros(0), np.zeros(0, dtype="<U16"), kp)

    @classmethod
    def cat(cls, parts: Sequence[Instances]) -> Instances:
        """One batch from several; keypoints and track ids stay only where every part has them."""
        if not parts:
            return cls.empty()
        kps = [p.keypoints for p in parts]
        ids = [p.track_ids for p in parts]
        return cls(np.concatenate([p.boxes for p in parts]), np.concatenate([p.scores for p in parts]),
                   np.concatenate([p.categories for p in parts]),
                   np.concatenate(kps) if all(k is not None for k in kps) else None,  # type: ignore[arg-type]
                   np.concatenate(ids) if all(i is not None for i in ids) else None)  # type: ignore[arg-type]

    @classmethod
    def from_detections(cls, detections: Sequence[Detection]) -> Instances:
        return cls(np.array([d.box.as_xyxy() for d in detections], dtype=np.float64).reshape(-1, 4),
                   np.array([d.score for d in detections], dtype=np.float64),
                   np.array([d.category.value for d in detections], dtype="<U16"))

    def to_detections(self) -> list[Detection]:
        return [Detection(box=Box(x0=b[0], y0=b[1], x1=b[2], y1=b[3]), category=Category(c), score=float(s))
                for b, s, c in zip(self.boxes.tolist(), self.scores.tolist(), self.categories.tolist(), strict=True)]

    @classmethod
    def from_labels(cls, labels: Sequence[InstanceLabel]) -> Instances:
        """Ground truth: label boxes (instances without one are left out), score 1, keypoints in pixels."""
        kept = [i for i in labels if i.box is not None]
        boxes = np.array([i.box.as_xyxy() for i in kept], dtype=np.float64).reshape(-1, 4)  # type: ignore[union-attr]
        sizes = {len(i.keypoints) for i in kept}
        keypoints = None
        if len(sizes) == 1:
            keypoints = np.stack([np.concatenate([i.uv(), (i.visibility() > 0)[:, None]], axis=1) for i in kept])
        return cls(boxes, np.ones(len(kept)), np.array([i.category.value for i in kept], dtype="<U16"), keypoints,
                   np.array([i.instance_id for i in kept], dtype=np.int64))

    def to_json(self) -> list[dict[str, Any]]:
        """One record per instance, for JSON lines."""
        out = []
        for i in range(len(self)):
            rec: dict[str, Any] = {"box": self.boxes[i].round(2).tolist(), "score": round(float(self.scores[i]), 4),
                                   "category": str(self.categories[i])}
            if self.keypoints is not None:
                rec["keypoints"] = self.keypoints[i].round(3).tolist()
            if self.track_ids is not None:
                rec["track_id"] = int(self.track_ids[i])
            out.append(rec)
        return out


def _vector(values: Any, n: int, dtype: Any, name: str) -> np.ndarray:
    out = np.asarray(values, dtype=dtype).reshape(-1)
    if len(out) != n:
        raise ValueError(f"Instances.{name}: {len(out)} values for {n} boxes")
    return out
