"""The kinematic-chain pose descriptor and the similarity of two instances (thesis 4.2.1).

For every ordered pair of joints (i, k), i != k, of a skeleton: the angle of the vector from joint i to
joint k against the image x-axis, and its length over the image diagonal (eq. 4.1-4.3; 42 pairs for
a 7-joint arm). Two descriptors compare pair by pair, over the pairs whose two joints are visible in
both instances (eq. 4.4-4.9), and the boxes' IoU is mixed in for the global position (eq. 4.10).

Two of the thesis's formulas are mended here, both in ROPOSE_FACTS.md's list of defects:
- the angle difference is wrapped to [-pi, pi] before 1 - |d| / pi (eq. 4.4 uses the raw difference of
  |atan2|, which calls a vector and its mirror image about the x-axis the same);
- the length similarity is 1 - |l_A - l_B| / b_norm with both lengths in pixels and b_norm the square
  root of the mean box area (eq. 4.7 divides a squared length by a length, so its value depends on the
  image's scale). Every per-pair value is clipped to [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from ropose.metrics.boxes import iou_matrix
from ropose.track.config import SimilarityWeights


@dataclass(frozen=True)
class Descriptor:
    """N instances' descriptors over P ordered joint pairs: ``angles`` (N, P) rad in [-pi, pi],
    ``lengths`` (N, P) in pixels / image diagonal, ``valid`` (N, P) both joints visible, ``areas`` (N,)
    the boxes' areas in pixels."""

    angles: np.ndarray
    lengths: np.ndarray
    valid: np.ndarray
    areas: np.ndarray
    diagonal: float

    def __len__(self) -> int:
        return len(self.angles)

    def take(self, rows: np.ndarray) -> Descriptor:
        """The descriptors of the instances at ``rows``."""
        return Descriptor(self.angles[rows], self.lengths[rows], self.valid[rows], self.areas[rows], self.diagonal)


@cache
def joint_pairs(num_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """The ordered pairs (base i, target k), i != k: num_joints x (num_joints - 1) of them."""
    base, target = np.nonzero(~np.eye(num_joints, dtype=bool))
    return base, target


@cache
def forward_pairs(num_pairs: int) -> np.ndarray:
    """The columns of a descriptor of ``num_pairs`` ordered pairs with base < target. The pair (k, i) holds
    the vector -v of (i, k): the same length and, wrapped, the same angle difference to any other pose, and
    it is valid where (i, k) is, so a comparison over these half counts each pair's value once, not twice.
    Not so for a zero vector (two joints on one pixel): atan2 calls it 0 both ways (`pose_similarity`)."""
    joints = (1 + math.isqrt(1 + 4 * num_pairs)) // 2  # num_pairs = joints (joints - 1)
    base, target = joint_pairs(joints)
    return np.flatnonzero(base < target)


def visible_joints(keypoints: np.ndarray, min_score: float) -> np.ndarray:
    """(N, K) bool: a joint counts where its score reaches ``min_score`` and its coordinates are finite
    (a NaN keypoint is treated as not found, never as a number)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    return np.isfinite(kp).all(axis=2) & (kp[..., 2] >= min_score)  # a NaN score compares False


def describe(keypoints: np.ndarray, boxes: np.ndarray, image_size: tuple[int, int], min_score: float) -> Descriptor:
    """Descriptors of (N, K, 3) keypoints (x, y, score in pixels) with their (N, 4) xyxy boxes in an image of
    ``image_size`` (width, height)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    n, k = kp.shape[:2]
    vis = visible_joints(kp, min_score)
    xy = np.where(vis[..., None], kp[..., :2], 0.0)
    base, target = joint_pairs(k)
    vec = xy[:, target] - xy[:, base]
    diagonal = float(np.hypot(*image_size))
    boxes = np.asarray(boxes, dtype=np.float64).reshape(n, 4)
    areas = np.clip(boxes[:, 2] - boxes[:, 0], 0, None) * np.clip(boxes[:, 3] - boxes[:, 1], 0, None)
    return Descriptor(np.arctan2(vec[..., 1], vec[..., 0]), np.hypot(vec[..., 0], vec[..., 1]) / diagonal,
                      vis[:, base] & vis[:, target], areas, diagonal)


def _pair_mean(angles_a: np.ndarray, angles_b: np.ndarray, lengths_a: np.ndarray, lengths_b: np.ndarray,
               both: np.ndarray, b_norm: np.ndarray, weights: SimilarityWeights, stands_for: int
               ) -> tuple[np.ndarray, np.ndarray]:
    """Per-pair similarities of two broadcastable (..., P) descriptor sets averaged over the pairs ``both``
    marks (eq. 4.4-4.9): the mean and whether at least ``min_pairs`` ordered joint pairs made it, each
    column standing for ``stands_for`` of them (2 for the forward half)."""
    d_angle = np.subtract(angles_a, angles_b)
    np.abs(d_angle, out=d_angle)  # in [0, 2 pi]: both angles lie in [-pi, pi]
    np.minimum(d_angle, 2 * np.pi - d_angle, out=d_angle)  # wrapped: |d| <= pi
    sim_len = np.subtract(lengths_a, lengths_b)
    np.abs(sim_len, out=sim_len)
    sim_len /= b_norm[..., None]
    np.subtract(1.0, sim_len, out=sim_len)
    np.maximum(sim_len, 0.0, out=sim_len)
    # per pair: w (1 - |d_angle| / pi) + (1 - w)(1 - |d_len| / b_norm), each part in [0, 1]
    d_angle *= -weights.angle / np.pi
    d_angle += weights.angle
    sim_len *= 1.0 - weights.angle
    d_angle += sim_len
    d_angle *= both
    count = both.sum(axis=-1)
    enough = stands_for * count >= weights.min_pairs
    return np.where(enough, d_angle.sum(axis=-1) / np.maximum(count, 1), 0.0), enough


def pose_similarity(a: Descriptor, b: Descriptor, weights: SimilarityWeights, compare: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(Na, Nb) mean per-pair similarity over the pairs valid in both (eq. 4.9), and (Na, Nb) whether at
    least ``min_pairs`` such pairs exist (where not, the value is 0 and means nothing). ``compare`` (Na, Nb):
    only those instance pairs are compared (the rest count as not comparable)."""
    b_norm = np.maximum(np.sqrt((a.areas[:, None] + b.areas[None, :]) / 2.0), 1e-9) / a.diagonal  # (Na, Nb)
    half = forward_pairs(a.angles.shape[1])
    a_angles, a_lengths, a_valid = a.angles[:, half], a.lengths[:, half], a.valid[:, half]
    b_angles, b_lengths, b_valid = b.angles[:, half], b.lengths[:, half], b.valid[:, half]
    stands_for = 2  # each forward pair stands for itself and its reverse
    if ((a_lengths == 0) & a_valid).any() or ((b_lengths == 0) & b_valid).any():  # a zero vector: not so
        a_angles, a_lengths, a_valid, b_angles, b_lengths, b_valid = (a.angles, a.lengths, a.valid, b.angles,
                                                                      b.lengths, b.valid)
        stands_for = 1
    # all pairs at once where most are compared; gathering the compared ones is cheaper below about 70 %
    # (20 instances, all 42 pairs: 65 against 183 us at 10 %, 157 against 186 at 60 %, 201 against 184 at 80 %)
    if compare is None or compare.mean() >= 0.7:
        both = a_valid[:, None, :] & b_valid[None, :, :]
        if compare is not None:
            both &= compare[..., None]
        return _pair_mean(a_angles[:, None], b_angles[None], a_lengths[:, None], b_lengths[None], both, b_norm,
                          weights, stands_for)
    rows, cols = np.nonzero(compare)  # few near each other: only those
    mean, enough = np.zeros(compare.shape), np.zeros(compare.shape, bool)
    mean[rows, cols], enough[rows, cols] = _pair_mean(a_angles[rows], b_angles[cols], a_lengths[rows],
                                                      b_lengths[cols], a_valid[rows] & b_valid[cols],
                                                      b_norm[rows, cols], weights, stands_for)
    return mean, enough


def near(boxes_a: np.ndarray, boxes_b: np.ndarray, diagonals: float) -> np.ndarray:
    """(Na, Nb) whether two boxes' centres lie within ``diagonals`` x their mean diagonal of each other: the
    instance pairs worth comparing by pose between consecutive frames."""
    ca, cb = (boxes_a[:, :2] + boxes_a[:, 2:]) / 2, (boxes_b[:, :2] + boxes_b[:, 2:]) / 2
    da, db = np.hypot(*(boxes_a[:, 2:] - boxes_a[:, :2]).T), np.hypot(*(boxes_b[:, 2:] - boxes_b[:, :2]).T)
    d = ca[:, None] - cb[None]
    d *= d
    return np.sqrt(d[..., 0] + d[..., 1]) <= diagonals * (da[:, None] + db[None]) / 2  # np.linalg.norm's sum


def similarity(a: Descriptor, boxes_a: np.ndarray, b: Descriptor, boxes_b: np.ndarray,
               weights: SimilarityWeights, gate: float | None = None) -> np.ndarray:
    """(Na, Nb) similarity in [0, 1]: (1 - w_IoU) pose + w_IoU IoU (eq. 4.10). Where the two poses share
    too few visible joint pairs to compare, the boxes' IoU alone (a person seen from behind, a robot
    whose decoder found two joints: they still follow by position, never by a made-up pose). ``gate``:
    poses compared only for boxes `near` by that many diagonals (the rest by IoU, which is 0 there)."""
    pose, enough = pose_similarity(a, b, weights, None if gate is None else near(boxes_a, boxes_b, gate))
    iou = iou_matrix(boxes_a, boxes_b)
    mixed = np.where(enough, (1.0 - weights.iou) * pose + weights.iou * iou, iou)
    return np.minimum(np.maximum(mixed, 0.0, out=mixed), 1.0, out=mixed)  # np.clip, without its wrapper
