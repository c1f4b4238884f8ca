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

from ropose.track.config import SimilarityWeights
from ropose.track.kernels import describe_arrays, has_zero_vector, pose_matrix, similarity_matrix, visible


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


def mean_scores(keypoints: np.ndarray) -> np.ndarray:
    """(N,) each pose's mean keypoint score over all its joints, a joint not found (NaN) counting 0: what a pose
    is trusted by (tracking-first's confidence, a tracker box kept, the referee's comparison)."""
    return np.nan_to_num(keypoints[..., 2], nan=0.0).mean(axis=1)


def visible_joints(keypoints: np.ndarray, min_score: float) -> np.ndarray:
    """(N, K) bool: a joint counts where its score reaches ``min_score`` and its coordinates are finite
    (a NaN keypoint is treated as not found, never as a number)."""
    return visible(np.ascontiguousarray(keypoints, dtype=np.float64), min_score)


def describe(keypoints: np.ndarray, boxes: np.ndarray, image_size: tuple[int, int], min_score: float) -> Descriptor:
    """Descriptors of (N, K, 3) keypoints (x, y, score in pixels) with their (N, 4) xyxy boxes in an image of
    ``image_size`` (width, height)."""
    return describe_visible(keypoints, boxes, image_size, min_score)[0]


def describe_visible(keypoints: np.ndarray, boxes: np.ndarray, image_size: tuple[int, int], min_score: float
                     ) -> tuple[Descriptor, np.ndarray]:
    """`describe` and the (N, K) `visible_joints` it describes."""
    kp = np.ascontiguousarray(keypoints, dtype=np.float64)
    base, target = joint_pairs(kp.shape[1])
    diagonal = float(np.hypot(*image_size))
    boxes = np.ascontiguousarray(boxes, dtype=np.float64).reshape(len(kp), 4)
    angles, lengths, valid, areas, vis = describe_arrays(kp, boxes, min_score, diagonal, base, target)
    return Descriptor(angles, lengths, valid, areas, diagonal), vis


def _columns(a: Descriptor, b: Descriptor) -> tuple[np.ndarray, int]:
    """The descriptor columns a comparison runs over and how many ordered pairs each stands for: the forward
    half, each standing for itself and its reverse, unless a visible pair is a zero vector (`forward_pairs`)."""
    if has_zero_vector(a.lengths, a.valid) or has_zero_vector(b.lengths, b.valid):
        return all_pairs(a.angles.shape[1]), 1
    return forward_pairs(a.angles.shape[1]), 2


@cache
def all_pairs(num_pairs: int) -> np.ndarray:
    return np.arange(num_pairs)


def pose_similarity(a: Descriptor, b: Descriptor, weights: SimilarityWeights, compare: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(Na, Nb) mean per-pair similarity over the pairs valid in both (eq. 4.9), and (Na, Nb) whether at
    least ``min_pairs`` such pairs exist (where not, the value is 0 and means nothing). Per pair:
    w (1 - |d_angle| / pi) + (1 - w)(1 - |d_len| / b_norm), each part in [0, 1], with b_norm the square root of
    the two boxes' mean area. ``compare`` (Na, Nb): only those instance pairs are compared (the rest count as
    not comparable)."""
    cols, stands_for = _columns(a, b)
    if compare is None:
        compare = np.ones((len(a), len(b)), bool)
    return pose_matrix(a.angles, a.lengths, a.valid, a.areas, b.angles, b.lengths, b.valid, b.areas, cols,
                       stands_for, a.diagonal, weights.angle, weights.min_pairs, compare)


def similarity(a: Descriptor, boxes_a: np.ndarray, b: Descriptor, boxes_b: np.ndarray,
               weights: SimilarityWeights, gate: float | None = None) -> np.ndarray:
    """(Na, Nb) similarity in [0, 1]: (1 - w_IoU) pose + w_IoU IoU (eq. 4.10). Where the two poses share
    too few visible joint pairs to compare, the boxes' IoU alone (a person seen from behind, a robot
    whose decoder found two joints: they still follow by position, never by a made-up pose). ``gate``:
    poses compared only for boxes whose centres lie within that many times their mean diagonal of each other
    (the instance pairs worth comparing between consecutive frames; the rest by IoU, which is 0 there)."""
    cols, stands_for = _columns(a, b)
    return similarity_matrix(a.angles, a.lengths, a.valid, a.areas, _boxes(boxes_a), b.angles, b.lengths, b.valid,
                             b.areas, _boxes(boxes_b), cols, stands_for, a.diagonal, weights.angle, weights.iou,
                             weights.min_pairs, 0.0 if gate is None else gate)


def _boxes(boxes: np.ndarray) -> np.ndarray:
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
