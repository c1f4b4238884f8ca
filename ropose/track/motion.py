"""Where a tracked instance will be: weighted motion history, extrapolated forward (thesis 4.2.3).

Each point (a joint for method A, a box corner for method B) moves by the weighted mean of its last H
per-frame motions, newest first with weights exp(-k h), h = 1..H, normalised to sum 1 (eq. 4.11-4.12).
ROPOSE_FACTS.md lists the original's defects, mended here: the motion is new - old (it extrapolated
backwards), the weighted sum is not divided by H a second time, and motions are per frame, so a gap
of missed frames is bridged by velocity x frames instead of being counted as one step. For k < 0 the
thesis divides by exp(-k H) before normalising, which normalising undoes: one formula serves both.
All of it is arrays over tracks, so twenty instances cost what one does.
"""

from __future__ import annotations

import numpy as np

from ropose.track import kernels
from ropose.track.config import Method


def history_weights(count: int, decay: float) -> np.ndarray:
    """(count,) weights exp(-k h) for h = 1 (newest) .. count, summing to 1."""
    if count < 1:
        return np.zeros(0)
    w = np.exp(-decay * np.arange(1, count + 1, dtype=np.float64))
    return w / w.sum()


def predict_points(points: np.ndarray, valid: np.ndarray, frames: np.ndarray, at: np.ndarray | int,
                   decay: float) -> tuple[np.ndarray, np.ndarray]:
    """Extrapolate M points of T tracks to frame ``at``.

    ``points`` (T, S, M, 2) observed positions, newest first over S = H + 1 slots; ``valid`` (T, S, M)
    where a point was observed; ``frames`` (T, S) the frame of each slot (-1: empty). Returns (T, M, 2)
    positions and (T, M) whether the point was ever observed. A point's velocity is its own weighted
    motion; a point seen in too few slots to move borrows its track's mean velocity; a track seen once
    stays where it was."""
    t, s, m = valid.shape
    at = np.broadcast_to(np.asarray(at, dtype=np.float64), (t,))
    filled = frames >= 0
    dt = (frames[:, :-1] - frames[:, 1:]).astype(np.float64)  # (T, H) frames between consecutive slots
    step_ok = filled[:, :-1] & filled[:, 1:] & (dt > 0)
    moved = valid[:, :-1] & valid[:, 1:] & step_ok[..., None]  # (T, H, M)
    velocity = (points[:, :-1] - points[:, 1:]) / np.where(dt > 0, dt, 1.0)[..., None, None]
    w = history_weights(s - 1, decay)[None, :, None] * moved  # (T, H, M)
    total = w.sum(axis=1)
    own = np.einsum("thm,thmc->tmc", w, np.where(moved[..., None], velocity, 0.0)) / np.maximum(total, 1e-12)[..., None]
    has_own = total > 0
    track_mean = (own * has_own[..., None]).sum(axis=1) / np.maximum(has_own.sum(axis=1), 1)[:, None]  # (T, 2)
    v = np.where(has_own[..., None], own, track_mean[:, None, :])
    seen = valid.any(axis=1)  # (T, M)
    latest = np.argmax(valid, axis=1)  # the newest slot where each point was seen
    rows = np.arange(t)[:, None]
    last_xy = points[rows, latest, np.arange(m)[None, :]]  # (T, M, 2)
    last_frame = frames[rows, latest].astype(np.float64)  # (T, M)
    out = last_xy + v * (at[:, None] - last_frame)[..., None]
    return np.where(seen[..., None], out, 0.0), seen


def box_of_points(points: np.ndarray, seen: np.ndarray, enlarge: float) -> tuple[np.ndarray, np.ndarray]:
    """(T, M, 2) points -> (T, 4) xyxy boxes around the seen ones, each side grown by enlarge / 2 of the
    box's size (the thesis's 20 %), and (T,) whether two points made a box."""
    lo = np.where(seen[..., None], points, np.inf).min(axis=1, initial=np.inf)
    hi = np.where(seen[..., None], points, -np.inf).max(axis=1, initial=-np.inf)
    ok = seen.sum(axis=1) >= 2
    size = np.where(ok[:, None], hi - lo, 0.0)
    boxes = np.concatenate([lo - size * enlarge / 2, hi + size * enlarge / 2], axis=1)
    return np.where(ok[:, None], boxes, 0.0), ok


def corner_boxes(boxes: np.ndarray, frames: np.ndarray, at: np.ndarray | int, decay: float) -> np.ndarray:
    """Method B: (T, 4) boxes at frame ``at`` from the motion of the (T, S, 4) history's two corners."""
    filled = frames >= 0
    corners, _ = predict_points(boxes.reshape(*boxes.shape[:2], 2, 2), np.repeat(filled[..., None], 2, axis=2),
                                frames, at, decay)
    out = corners.reshape(-1, 4)
    return np.concatenate([np.minimum(out[:, :2], out[:, 2:]), np.maximum(out[:, :2], out[:, 2:])], axis=1)


def predict_boxes(method: Method, keypoints: np.ndarray, visible: np.ndarray, boxes: np.ndarray,
                  frames: np.ndarray, at: np.ndarray | int, decay: float, enlarge: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """(T, 4) predicted boxes at frame ``at`` and (T, K, 2) predicted joints, from histories (T, S, K, 2)
    ``keypoints`` with (T, S, K) ``visible`` and (T, S, 4) ``boxes``. Method A takes the box around the
    predicted joints where at least two were seen, else (and always for method B) the corners' motion."""
    by_corners = corner_boxes(boxes, frames, at, decay)
    joints, seen = predict_points(keypoints, visible, frames, at, decay)
    if method == Method.CORNERS:
        return by_corners, joints
    by_joints, ok = box_of_points(joints, seen, enlarge)
    return np.where(ok[:, None], by_joints, by_corners), joints


# Method C: a constant-velocity Kalman filter on the box (SORT's and ByteTrack's model, on cx, cy, w, h), its
# noise a share of the box's size per axis as ByteTrack sets it (`kernels.POSITION_NOISE`, `VELOCITY_NOISE`)
def kalman_start(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 8) states (cx, cy, w, h and their per-frame velocities) and (N, 3, 4) covariances for new tracks.

    The four axes never mix (F couples an axis only with its own velocity; Q, R and the first P are diagonal),
    so each axis's covariance is a 2x2 block kept as three (N, 4) rows: position variance, position-velocity
    covariance, velocity variance. The step is then elementwise: no 8x8 products, no solve."""
    return kernels.kalman_start(np.ascontiguousarray(boxes, dtype=np.float64).reshape(-1, 4))


def kalman_step(x: np.ndarray, p: np.ndarray, dt: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Predict each state ``dt`` frames on, then correct it with its measured (N, 4) xyxy box (the standard
    predict and update, x' = F x, P' = F P F^T + Q, K = P' H^T (H P' H^T + R)^-1, written per axis)."""
    boxes = np.ascontiguousarray(boxes, dtype=np.float64).reshape(-1, 4)
    dt = np.ascontiguousarray(np.broadcast_to(np.asarray(dt, dtype=np.float64), (len(boxes),)))
    return kernels.kalman_step(np.asarray(x, np.float64), np.asarray(p, np.float64), dt, boxes)


def kalman_boxes(x: np.ndarray, last: np.ndarray, at: np.ndarray | int) -> np.ndarray:
    """(T, 4) xyxy boxes of the states ``x`` (filtered at frames ``last``) moved on to frame ``at``."""
    last = np.ascontiguousarray(last, dtype=np.float64)
    at = np.ascontiguousarray(np.broadcast_to(np.asarray(at, dtype=np.float64), last.shape))
    return kernels.kalman_boxes(np.asarray(x, np.float64), last, at)
