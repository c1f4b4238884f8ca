"""The tracker's per-frame arithmetic as compiled loops (numba): what `descriptor` and `motion` define, one
pass over the instance pairs instead of a chain of small array operations (each of which costs a few
microseconds at these sizes, so twenty instances cost what their Python calls do, not their arithmetic).

Each kernel is the formula of the module that calls it, written as a loop; the callers hold the documentation.
Compiled on first use and cached beside this file (`cache=True`), so a process pays the compilation once per
machine.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _pair_mean(ang_a: np.ndarray, len_a: np.ndarray, val_a: np.ndarray, ang_b: np.ndarray, len_b: np.ndarray,
               val_b: np.ndarray, i: int, j: int, cols: np.ndarray, b_norm: float, w_angle: float
               ) -> tuple[float, int]:
    """Instance i of a against instance j of b over the joint pairs ``cols``: the sum of the per-pair
    similarities where both see the pair, and how many do (`descriptor.pose_similarity`, eq. 4.4-4.9)."""
    total, count = 0.0, 0
    for p in cols:
        if val_a[i, p] and val_b[j, p]:
            d = abs(ang_a[i, p] - ang_b[j, p])  # in [0, 2 pi]: both angles lie in [-pi, pi]
            d = min(d, 2 * math.pi - d)
            s_len = max(1.0 - abs(len_a[i, p] - len_b[j, p]) / b_norm, 0.0)
            total += d * (-w_angle / math.pi) + w_angle + s_len * (1.0 - w_angle)
            count += 1
    return total, count


@njit(cache=True)
def pose_matrix(ang_a: np.ndarray, len_a: np.ndarray, val_a: np.ndarray, area_a: np.ndarray, ang_b: np.ndarray,
                len_b: np.ndarray, val_b: np.ndarray, area_b: np.ndarray, cols: np.ndarray, stands_for: int,
                diagonal: float, w_angle: float, min_pairs: int, compare: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """(Na, Nb) mean pose similarity and whether enough pairs made it, for the pairs ``compare`` marks."""
    na, nb = ang_a.shape[0], ang_b.shape[0]
    mean, enough = np.zeros((na, nb)), np.zeros((na, nb), np.bool_)
    for i in range(na):
        for j in range(nb):
            if compare[i, j]:
                b_norm = max(math.sqrt((area_a[i] + area_b[j]) / 2.0), 1e-9) / diagonal
                total, count = _pair_mean(ang_a, len_a, val_a, ang_b, len_b, val_b, i, j, cols, b_norm, w_angle)
                if stands_for * count >= min_pairs:
                    mean[i, j], enough[i, j] = total / count, True
    return mean, enough


@njit(cache=True)
def _iou(a: np.ndarray, i: int, b: np.ndarray, j: int) -> float:
    w = max(min(a[i, 2], b[j, 2]) - max(a[i, 0], b[j, 0]), 0.0)
    h = max(min(a[i, 3], b[j, 3]) - max(a[i, 1], b[j, 1]), 0.0)
    inter = w * h
    union = (a[i, 2] - a[i, 0]) * (a[i, 3] - a[i, 1]) + (b[j, 2] - b[j, 0]) * (b[j, 3] - b[j, 1]) - inter
    return inter / union if union > 0 else 0.0


@njit(cache=True)
def _near(a: np.ndarray, i: int, b: np.ndarray, j: int, diagonals: float) -> bool:
    dx = (a[i, 0] + a[i, 2]) / 2 - (b[j, 0] + b[j, 2]) / 2
    dy = (a[i, 1] + a[i, 3]) / 2 - (b[j, 1] + b[j, 3]) / 2
    da = math.hypot(a[i, 2] - a[i, 0], a[i, 3] - a[i, 1])
    db = math.hypot(b[j, 2] - b[j, 0], b[j, 3] - b[j, 1])
    return math.sqrt(dx * dx + dy * dy) <= diagonals * (da + db) / 2


@njit(cache=True)
def similarity_matrix(ang_a: np.ndarray, len_a: np.ndarray, val_a: np.ndarray, area_a: np.ndarray,
                      boxes_a: np.ndarray, ang_b: np.ndarray, len_b: np.ndarray, val_b: np.ndarray,
                      area_b: np.ndarray, boxes_b: np.ndarray, cols: np.ndarray, stands_for: int, diagonal: float,
                      w_angle: float, w_iou: float, min_pairs: int, gate: float) -> np.ndarray:
    """(Na, Nb) (1 - w_iou) pose + w_iou IoU, or the IoU alone where the poses are not compared (boxes not
    within ``gate`` diagonals, gate <= 0: no gate) or share too few pairs; clipped to [0, 1]."""
    na, nb = ang_a.shape[0], ang_b.shape[0]
    out = np.empty((na, nb))
    for i in range(na):
        for j in range(nb):
            iou = _iou(boxes_a, i, boxes_b, j)
            value = iou
            if gate <= 0 or _near(boxes_a, i, boxes_b, j, gate):
                b_norm = max(math.sqrt((area_a[i] + area_b[j]) / 2.0), 1e-9) / diagonal
                total, count = _pair_mean(ang_a, len_a, val_a, ang_b, len_b, val_b, i, j, cols, b_norm, w_angle)
                if stands_for * count >= min_pairs:
                    value = (1.0 - w_iou) * (total / count) + w_iou * iou
            out[i, j] = min(max(value, 0.0), 1.0)
    return out


@njit(cache=True)
def has_zero_vector(lengths: np.ndarray, valid: np.ndarray) -> bool:
    """Whether a visible joint pair is a zero vector (two joints on one pixel)."""
    for i in range(lengths.shape[0]):
        for p in range(lengths.shape[1]):
            if valid[i, p] and lengths[i, p] == 0:
                return True
    return False


@njit(cache=True)
def greedy_pairs(sim: np.ndarray, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of (R, C) ``sim`` matched greedily from the highest value (ties: the first in row-major
    order), each pair at least ``threshold``, no row or column twice (`tracker.assign`)."""
    flat = sim.ravel()
    order = np.argsort(-flat, kind="mergesort")  # stable
    used_r, used_c = np.zeros(sim.shape[0], np.bool_), np.zeros(sim.shape[1], np.bool_)
    rows, cols = np.empty(min(sim.shape[0], sim.shape[1]), np.int64), np.empty(min(sim.shape[0], sim.shape[1]),
                                                                                   np.int64)
    n = 0
    for k in order:
        if flat[k] < threshold:
            break  # falling order: the rest are below too
        r, c = k // sim.shape[1], k % sim.shape[1]
        if not (used_r[r] or used_c[c]):
            used_r[r] = used_c[c] = True
            rows[n], cols[n] = r, c
            n += 1
    return rows[:n], cols[:n]


@njit(cache=True)
def visible(keypoints: np.ndarray, min_score: float) -> np.ndarray:
    """(N, K) whether each (x, y, score) keypoint is finite with a score of at least ``min_score``
    (`descriptor.visible_joints`)."""
    vis = np.zeros(keypoints.shape[:2], np.bool_)
    for i in range(keypoints.shape[0]):
        for j in range(keypoints.shape[1]):
            x, y, s = keypoints[i, j, 0], keypoints[i, j, 1], keypoints[i, j, 2]
            vis[i, j] = np.isfinite(x) and np.isfinite(y) and np.isfinite(s) and s >= min_score
    return vis


@njit(cache=True)
def describe_arrays(keypoints: np.ndarray, boxes: np.ndarray, min_score: float, diagonal: float, base: np.ndarray,
                    target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """`descriptor.describe` of (N, K, 3) keypoints: angles, lengths over ``diagonal``, valid (N, P), the
    boxes' areas (N,) and which joints are visible (N, K)."""
    n, pairs = keypoints.shape[0], base.shape[0]
    vis = visible(keypoints, min_score)
    angles, lengths, valid = np.empty((n, pairs)), np.empty((n, pairs)), np.empty((n, pairs), np.bool_)
    areas = np.empty(n)
    for i in range(n):
        for p in range(pairs):
            a, b = base[p], target[p]
            xa, ya = (keypoints[i, a, 0], keypoints[i, a, 1]) if vis[i, a] else (0.0, 0.0)
            xb, yb = (keypoints[i, b, 0], keypoints[i, b, 1]) if vis[i, b] else (0.0, 0.0)
            dx, dy = xb - xa, yb - ya
            angles[i, p], lengths[i, p] = math.atan2(dy, dx), math.hypot(dx, dy) / diagonal
            valid[i, p] = vis[i, a] and vis[i, b]
        areas[i] = max(boxes[i, 2] - boxes[i, 0], 0.0) * max(boxes[i, 3] - boxes[i, 1], 0.0)
    return angles, lengths, valid, areas, vis


# method C's noise, a share of the box's size per axis (`motion`): position 1/20, velocity 1/160
POSITION_NOISE, VELOCITY_NOISE = 1 / 20, 1 / 160


@njit(cache=True)
def _cxcywh(box: np.ndarray, z: np.ndarray) -> None:
    z[0], z[1] = (box[0] + box[2]) / 2, (box[1] + box[3]) / 2
    z[2], z[3] = max(box[2] - box[0], 1.0), max(box[3] - box[1], 1.0)


@njit(cache=True)
def kalman_start_row(box: np.ndarray, x: np.ndarray, p: np.ndarray) -> None:
    """One new track's state (cx, cy, w, h, zero velocities) and per-axis covariance (`motion.kalman_start`)."""
    _cxcywh(box, x)
    for a in range(4):
        s = x[2 + a % 2]
        x[4 + a] = 0.0
        q, r = 2 * POSITION_NOISE * s, 10 * VELOCITY_NOISE * s
        p[0, a], p[1, a], p[2, a] = q * q, 0.0, r * r


@njit(cache=True)
def kalman_predict_row(x: np.ndarray, p: np.ndarray, dt: float) -> None:
    """One state predicted ``dt`` frames on, in place, its process noise from the state's size
    (`motion.kalman_step`'s x' = F x, P' = F P F^T + Q)."""
    grow = max(dt, 1.0)
    s = (x[2], x[3], x[2], x[3])
    for a in range(4):
        q, r = POSITION_NOISE * s[a], VELOCITY_NOISE * s[a]
        pp = p[0, a] + 2 * dt * p[1, a] + dt * dt * p[2, a] + q * q * grow
        pv = p[1, a] + dt * p[2, a]
        x[a] += dt * x[4 + a]
        p[0, a], p[1, a], p[2, a] = pp, pv, p[2, a] + r * r * grow


@njit(cache=True)
def kalman_correct_row(x: np.ndarray, p: np.ndarray, box: np.ndarray) -> None:
    """A predicted state corrected by its measured xyxy box, in place. The measurement noise scales with the
    predicted size, not the measured one (ByteTrack's `project`): a box measured far too small must not be
    trusted the more for it."""
    z = np.empty(4)
    _cxcywh(box, z)
    size = (max(x[2], 1.0), max(x[3], 1.0))
    for a in range(4):
        m = POSITION_NOISE * size[a % 2]
        pp, pv, vv = p[0, a], p[1, a], p[2, a]
        innovation = pp + m * m
        k_pos, k_vel = pp / innovation, pv / innovation
        residual = z[a] - x[a]
        x[a], x[4 + a] = x[a] + k_pos * residual, x[4 + a] + k_vel * residual
        p[0, a], p[1, a], p[2, a] = pp - k_pos * pp, pv - k_pos * pv, vv - k_vel * pv


@njit(cache=True)
def kalman_step_row(x: np.ndarray, p: np.ndarray, dt: float, box: np.ndarray) -> None:
    """One state predicted ``dt`` frames on and corrected by its measured xyxy box, in place
    (`motion.kalman_step`)."""
    kalman_predict_row(x, p, dt)
    kalman_correct_row(x, p, box)


@njit(cache=True)
def kalman_start(boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, p = np.empty((boxes.shape[0], 8)), np.empty((boxes.shape[0], 3, 4))
    for i in range(boxes.shape[0]):
        kalman_start_row(boxes[i], x[i], p[i])
    return x, p


@njit(cache=True)
def kalman_step(x: np.ndarray, p: np.ndarray, dt: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, p = x.copy(), p.copy()
    for i in range(boxes.shape[0]):
        kalman_step_row(x[i], p[i], dt[i], boxes[i])
    return x, p


@njit(cache=True)
def is_cut(box: np.ndarray, width: float, height: float, border: float) -> bool:
    """Whether an xyxy box touches an image border (within ``border`` pixels)."""
    return box[0] <= border or box[1] <= border or box[2] >= width - border or box[3] >= height - border


@njit(cache=True)
def is_degenerate(box: np.ndarray, min_side: float) -> bool:
    """Whether an xyxy box is no box: not finite, inverted, empty or a side under ``min_side``."""
    for v in box:
        if not np.isfinite(v):
            return True
    w, h = box[2] - box[0], box[3] - box[1]
    return w <= 0.0 or h <= 0.0 or w < min_side or h < min_side


@njit(cache=True)
def _state_box(x: np.ndarray, box: np.ndarray) -> None:
    """The xyxy box of a (cx, cy, w, h, ...) state, into ``box``."""
    for a in range(2):
        half = max(x[2 + a], 0.0) / 2
        box[a], box[2 + a] = x[a] - half, x[a] + half


@njit(cache=True)
def push_observations(rows: np.ndarray, frames: np.ndarray, keypoints: np.ndarray, visible: np.ndarray,
                      boxes: np.ndarray, width: float, height: float, border: float, min_side: float,
                      hist_kp: np.ndarray, hist_vis: np.ndarray, hist_boxes: np.ndarray, hist_frames: np.ndarray,
                      kf_x: np.ndarray, kf_p: np.ndarray) -> None:
    """Each track at ``rows`` gets a new newest history slot (the oldest falls off) holding its observation at
    ``frames`` (one per row), and
    its box filter steps to it, or starts again from it where an image border cuts the box (`Tracks.observe`).
    A degenerate box (`is_degenerate`) measures nothing: the filter only predicts to the frame and the slot
    holds that predicted box beside the observation's joints."""
    for n in range(rows.shape[0]):
        t = rows[n]
        dt = float(frames[n] - hist_frames[t, 0])
        degenerate = is_degenerate(boxes[n], min_side)
        if degenerate:
            kalman_predict_row(kf_x[t], kf_p[t], dt)
        elif is_cut(boxes[n], width, height, border):
            kalman_start_row(boxes[n], kf_x[t], kf_p[t])
        else:
            kalman_step_row(kf_x[t], kf_p[t], dt, boxes[n])
        for s in range(hist_frames.shape[1] - 1, 0, -1):
            hist_kp[t, s], hist_vis[t, s] = hist_kp[t, s - 1], hist_vis[t, s - 1]
            hist_boxes[t, s], hist_frames[t, s] = hist_boxes[t, s - 1], hist_frames[t, s - 1]
        hist_kp[t, 0], hist_vis[t, 0] = keypoints[n, :, :2], visible[n]
        if degenerate:
            _state_box(kf_x[t], hist_boxes[t, 0])
        else:
            hist_boxes[t, 0] = boxes[n]
        hist_frames[t, 0] = frames[n]


@njit(cache=True)
def kalman_boxes(x: np.ndarray, last: np.ndarray, at: np.ndarray) -> np.ndarray:
    """(T, 4) xyxy boxes of the states ``x`` (filtered at frames ``last``) moved on to frames ``at``."""
    out = np.empty((x.shape[0], 4))
    for i in range(x.shape[0]):
        dt = at[i] - last[i]
        for a in range(2):
            centre, size = x[i, a] + dt * x[i, 4 + a], x[i, 2 + a] + dt * x[i, 6 + a]
            half = (size if not size < 0.0 else 0.0) / 2  # np.maximum's NaN, which max() would drop
            out[i, a], out[i, 2 + a] = centre - half, centre + half
    return out
