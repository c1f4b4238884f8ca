"""Keypoint sets: one definition feeding simulation, training, drawing and metrics."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace


@dataclass(frozen=True)
class Skeleton:
    """A named set of keypoints with the chain's edges and the left/right pairs swapped by a flip."""

    name: str
    keypoints: tuple[str, ...]
    edges: tuple[tuple[int, int], ...]
    flip_pairs: tuple[tuple[int, int], ...] = ()
    colors: tuple[tuple[int, int, int], ...] = field(default=())

    def __post_init__(self) -> None:
        n = len(self.keypoints)
        for a, b in self.edges + self.flip_pairs:
            if not (0 <= a < n and 0 <= b < n):
                raise ValueError(f"skeleton {self.name}: index pair ({a}, {b}) out of range 0..{n - 1}")
        if self.colors and len(self.colors) != n:
            raise ValueError(f"skeleton {self.name}: {len(self.colors)} colours for {n} keypoints")

    @property
    def num_keypoints(self) -> int:
        return len(self.keypoints)

    def index(self, name: str) -> int:
        return self.keypoints.index(name)

    def with_flip_pairs(self, pairs: Sequence[tuple[str, str]]) -> Skeleton:
        """This skeleton with the left/right pairs ``pairs`` (by keypoint name) instead of its own; a name it
        does not have, a keypoint paired with itself or in two pairs is a ValueError naming it."""
        used: set[str] = set()
        indices = []
        for a, b in pairs:
            for name in (a, b):
                if name not in self.keypoints:
                    raise ValueError(f"'{name}' is not a keypoint of skeleton {self.name} "
                                     f"({', '.join(self.keypoints)})")
                if name in used or a == b:
                    raise ValueError(f"'{name}' is in more than one flip pair of skeleton {self.name}")
                used.add(name)
            indices.append((self.index(a), self.index(b)))
        return replace(self, flip_pairs=tuple(indices))

    def flip_permutation(self) -> list[int]:
        """Index map that swaps left and right keypoints (identity where there is no pair)."""
        perm = list(range(self.num_keypoints))
        for a, b in self.flip_pairs:
            perm[a], perm[b] = b, a
        return perm


def _chain(n: int) -> tuple[tuple[int, int], ...]:
    return tuple((i, i + 1) for i in range(n - 1))


# A serial arm has no left/right symmetry: flipping an image needs no channel swap.
ARM_7 = Skeleton(
    name="arm7",
    keypoints=("J0", "J1", "J2", "J3", "J4", "J5", "J6"),
    edges=_chain(7),
    colors=(
        (230, 25, 75),
        (245, 130, 48),
        (255, 225, 25),
        (60, 180, 75),
        (70, 240, 240),
        (0, 130, 200),
        (145, 30, 180),
    ),
)

# Keypoints at the link frames of pybullet_data's humanoid (15 links).
HUMANOID_15 = Skeleton(
    name="humanoid15",
    keypoints=(
        "pelvis",
        "chest",
        "neck",
        "right_shoulder",
        "right_elbow",
        "right_wrist",
        "left_shoulder",
        "left_elbow",
        "left_wrist",
        "right_hip",
        "right_knee",
        "right_ankle",
        "left_hip",
        "left_knee",
        "left_ankle",
    ),
    edges=(
        (0, 1),
        (1, 2),
        (1, 3),
        (3, 4),
        (4, 5),
        (1, 6),
        (6, 7),
        (7, 8),
        (0, 9),
        (9, 10),
        (10, 11),
        (0, 12),
        (12, 13),
        (13, 14),
    ),
    flip_pairs=((3, 6), (4, 7), (5, 8), (9, 12), (10, 13), (11, 14)),
)

# The links of a Universal Robots arm whose URDF frames are J0..J6 (the original's linkOrder).
UR_KEYPOINT_LINKS: tuple[str, ...] = (
    "base_link",
    "shoulder_link",
    "upper_arm_link",
    "forearm_link",
    "wrist_1_link",
    "wrist_2_link",
    "wrist_3_link",
)

SKELETONS: dict[str, Skeleton] = {s.name: s for s in (ARM_7, HUMANOID_15)}


def get_skeleton(name: str) -> Skeleton:
    try:
        return SKELETONS[name]
    except KeyError:
        raise KeyError(f"unknown skeleton '{name}'; known: {sorted(SKELETONS)}") from None
