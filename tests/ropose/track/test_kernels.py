"""The compiled kernels against the array formulas they replace, written out here in numpy."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from ropose.metrics.boxes import iou_matrix
from ropose.track.config import Assignment, SimilarityWeights
from ropose.track.descriptor import describe, pose_similarity, similarity, visible_joints
from ropose.track.motion import kalman_boxes, kalman_start, kalman_step
from ropose.track.tracker import assign

SIZE = (640, 480)


def scene(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, 7, 3) noisy chains, some joints unseen, one NaN, some boxes overlapping, and their (n, 4) boxes."""
    rng = np.random.default_rng(seed)
    origins = rng.uniform(100, 500, (n, 2))
    steps = 30 * np.stack([np.cos(a := rng.uniform(-np.pi, np.pi, (n, 6))), np.sin(a)], axis=2)
    xy = np.concatenate([origins[:, None], origins[:, None] + np.cumsum(steps, axis=1)], axis=1)
    kp = np.concatenate([xy, rng.uniform(0.2, 1.0, (n, 7, 1))], axis=2)
    kp[0, 3, 0] = np.nan
    boxes = np.concatenate([xy.min(axis=1) - 5, xy.max(axis=1) + 5], axis=1)
    return kp, boxes


def reference_similarity(kp_a: np.ndarray, boxes_a: np.ndarray, kp_b: np.ndarray, boxes_b: np.ndarray,
                         w: SimilarityWeights, gate: float | None) -> np.ndarray:
    """Eq. 4.10 from the parts: the gate by box centres, `pose_similarity` where compared, IoU, clipped."""
    da, db = describe(kp_a, boxes_a, SIZE, 0.5), describe(kp_b, boxes_b, SIZE, 0.5)
    compare = None
    if gate is not None:
        centre = lambda b: (b[:, :2] + b[:, 2:]) / 2  # noqa: E731
        diag = lambda b: np.hypot(*(b[:, 2:] - b[:, :2]).T)  # noqa: E731
        dist = np.linalg.norm(centre(boxes_a)[:, None] - centre(boxes_b)[None], axis=2)
        compare = dist <= gate * (diag(boxes_a)[:, None] + diag(boxes_b)[None]) / 2
    pose, enough = pose_similarity(da, db, w, compare)
    iou = iou_matrix(boxes_a, boxes_b)
    return np.clip(np.where(enough, (1 - w.iou) * pose + w.iou * iou, iou), 0, 1)


@pytest.mark.parametrize("gate", [3.0, 0.5, None])
def test_the_fused_similarity_is_its_parts(gate: float | None) -> None:
    kp_a, boxes_a = scene(12, 0)
    kp_b, boxes_b = kp_a + np.random.default_rng(1).normal(0, 3, kp_a.shape), boxes_a + 4
    kp_b[..., 2] = kp_a[..., 2]
    w = SimilarityWeights(angle=0.4, iou=0.3, min_pairs=5)
    got = similarity(describe(kp_a, boxes_a, SIZE, 0.5), boxes_a, describe(kp_b, boxes_b, SIZE, 0.5), boxes_b, w,
                     gate)
    want = reference_similarity(kp_a, boxes_a, kp_b, boxes_b, w, gate)
    assert got == pytest.approx(want, abs=1e-12)
    assert (got > want.min()).any()  # not all at a bound


def test_pose_similarity_is_the_mean_over_pairs_seen_in_both() -> None:
    kp, boxes = scene(6, 2)
    a, b = describe(kp[:3], boxes[:3], SIZE, 0.5), describe(kp[3:], boxes[3:], SIZE, 0.5)
    w = SimilarityWeights(angle=0.3)
    mean, enough = pose_similarity(a, b, w)
    for i, j in itertools.product(range(3), range(3)):
        both = a.valid[i] & b.valid[j]
        d = np.abs(a.angles[i] - b.angles[j])
        d = np.minimum(d, 2 * np.pi - d)
        b_norm = np.sqrt((a.areas[i] + b.areas[j]) / 2) / a.diagonal
        per = w.angle * (1 - d / np.pi) + (1 - w.angle) * np.clip(1 - np.abs(a.lengths[i] - b.lengths[j]) / b_norm, 0,
                                                                     None)
        assert enough[i, j] == (both.sum() >= w.min_pairs)
        assert mean[i, j] == pytest.approx(per[both].mean() if enough[i, j] else 0.0, abs=1e-12)


def test_describe_marks_the_joints_it_sees() -> None:
    kp, boxes = scene(4, 3)
    d = describe(kp, boxes, SIZE, 0.5)
    vis = np.isfinite(kp).all(axis=2) & (kp[..., 2] >= 0.5)  # the rule, written out
    assert np.array_equal(visible_joints(kp, 0.5), vis) and not vis.all()
    i, k = np.nonzero(~np.eye(7, dtype=bool))
    assert np.array_equal(d.valid, vis[:, i] & vis[:, k])
    vec = np.where(vis[..., None], kp[..., :2], 0)[:, k] - np.where(vis[..., None], kp[..., :2], 0)[:, i]
    assert d.angles == pytest.approx(np.arctan2(vec[..., 1], vec[..., 0]), abs=1e-12)
    assert d.lengths == pytest.approx(np.hypot(vec[..., 0], vec[..., 1]) / np.hypot(*SIZE), abs=1e-12)


def reference_greedy(sim: np.ndarray, threshold: float) -> list[tuple[int, int]]:
    pairs = sorted(itertools.product(range(sim.shape[0]), range(sim.shape[1])), key=lambda rc: -sim[rc])
    used_r, used_c, out = set(), set(), []
    for r, c in pairs:  # a stable sort: ties in row-major order
        if sim[r, c] >= threshold and r not in used_r and c not in used_c:
            used_r.add(r)
            used_c.add(c)
            out.append((r, c))
    return out


@pytest.mark.parametrize("seed", range(5))
def test_greedy_assignment_takes_the_highest_first(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sim = np.round(rng.uniform(0, 1, (6, 4 + seed)), 1)  # rounded: ties
    for threshold in (0.4, 0.95):  # 0.95: columns left unmatched
        r, c = assign(sim, threshold, Assignment.GREEDY)
        assert list(zip(r.tolist(), c.tolist(), strict=True)) == reference_greedy(sim, threshold)


def test_kalman_boxes_move_the_state_on() -> None:
    x, p = kalman_start(np.array([[10.0, 20.0, 50.0, 80.0], [0, 0, 4, 4]]))
    x, _ = kalman_step(x, p, np.array([1.0, 2.0]), np.array([[14.0, 20.0, 54.0, 84.0], [2, 0, 6, 4]]))
    at = np.array([5.0, 9.0])
    got = kalman_boxes(x, np.array([1.0, 2.0]), at)
    z = x[:, :4] + (at - [1.0, 2.0])[:, None] * x[:, 4:]
    assert got == pytest.approx(np.concatenate([z[:, :2] - z[:, 2:] / 2, z[:, :2] + z[:, 2:] / 2], axis=1))
    assert np.isnan(kalman_boxes(np.full((1, 8), np.nan), np.zeros(1), 1)).all()  # NaN stays NaN, never 0
