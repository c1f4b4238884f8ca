"""Natural human poses: frames of the DeepMimic motion-capture clips that pybullet_data ships for its
humanoid (the same body as ours: spherical chest, neck, hips, ankles and shoulders; revolute knees and
elbows). A frame holds a root rotation and one rotation per joint, so a pose is a person's, with the
joint limits a person has; a little noise on top keeps two draws of one frame apart.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet_data
from scipy.spatial.transform import Rotation

from ropose.errors import DataError, RoposeError

# A clip frame: duration, root position (3), root rotation (w x y z), then these joints in order,
# rotations as w x y z (pybullet_envs/deep_mimic/env/humanoid_pose_interpolator.py reads them so).
CLIP_JOINTS: tuple[tuple[str, int], ...] = (
    ("chest", 4), ("neck", 4), ("right_hip", 4), ("right_knee", 1), ("right_ankle", 4), ("right_shoulder", 4),
    ("right_elbow", 1), ("left_hip", 4), ("left_knee", 1), ("left_ankle", 4), ("left_shoulder", 4),
    ("left_elbow", 1),
)
FRAME_VALUES = 8 + sum(n for _, n in CLIP_JOINTS)  # 44
CLIP_PREFIX = "humanoid3d_"


def motions_dir() -> Path:
    return Path(pybullet_data.getDataPath()) / "data" / "motions"


def available_clips() -> tuple[str, ...]:
    """Clip names (walk, run, punch, ...) of the humanoid's motion files that are installed."""
    return tuple(sorted(p.stem.removeprefix(CLIP_PREFIX) for p in motions_dir().glob(f"{CLIP_PREFIX}*.txt")))


CLIP_BODY_HEIGHT = 1.619  # m: the clips' humanoid, pybullet_data's at globalScaling 0.25 (6.476 units tall)


@dataclass(frozen=True)
class Clip:
    name: str
    root: np.ndarray  # (F, 4) root rotation, x y z w (y-up, as the URDF)
    spherical: dict[str, np.ndarray]  # joint -> (F, 4) x y z w
    revolute: dict[str, np.ndarray]  # joint -> (F,) rad
    root_position: np.ndarray  # (F, 3) m, y-up, for a body CLIP_BODY_HEIGHT tall
    frame_time: float  # s per frame

    @property
    def frames(self) -> int:
        return int(self.root.shape[0])

    def ground_speed(self) -> tuple[float, float]:
        """Mean root velocity over the floor, (x, z) of the clip's y-up frame, in body heights per second."""
        d = self.root_position[-1] - self.root_position[0]
        seconds = max(self.frame_time * (self.frames - 1), 1e-9)
        return float(d[0]) / seconds / CLIP_BODY_HEIGHT, float(d[2]) / seconds / CLIP_BODY_HEIGHT


def _xyzw(wxyz: np.ndarray) -> np.ndarray:
    q = wxyz[:, [1, 2, 3, 0]]
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    return q / np.where(norm > 0, norm, 1.0)


@functools.cache
def load_clip(name: str) -> Clip:
    path = motions_dir() / f"{CLIP_PREFIX}{name}.txt"
    if not path.is_file():
        raise RoposeError(f"motion clip '{name}' not found ({path}); installed: {list(available_clips())}")
    try:
        frames = np.asarray(json.loads(path.read_text(encoding="utf-8"))["Frames"], dtype=np.float64)
    except (ValueError, KeyError, TypeError) as exc:
        raise DataError(path, f"Frames: not a DeepMimic motion file ({exc})") from None
    if frames.ndim != 2 or frames.shape[1] != FRAME_VALUES or not np.isfinite(frames).all():
        raise DataError(path, f"Frames: expected finite rows of {FRAME_VALUES} values, got shape {frames.shape}")
    spherical, revolute, col = {}, {}, 8
    for joint, n in CLIP_JOINTS:
        if n == 4:
            spherical[joint] = _xyzw(frames[:, col:col + 4])
        else:
            revolute[joint] = frames[:, col].copy()
        col += n
    frame_time = float(np.median(frames[:-1, 0])) if len(frames) > 1 else float(frames[0, 0])
    if frame_time <= 0:
        raise DataError(path, f"Frames: frame durations must be positive, got {frame_time}")
    return Clip(name, _xyzw(frames[:, 4:8]), spherical, revolute, frames[:, 1:4].copy(), frame_time)


@dataclass(frozen=True)
class BodyPose:
    """A humanoid pose by joint name: root rotation in the URDF's y-up frame, joint rotations and angles."""

    root: tuple[float, float, float, float]
    spherical: dict[str, tuple[float, float, float, float]]
    revolute: dict[str, float]


def _jitter(q: np.ndarray, rng: np.random.Generator, max_angle: float) -> tuple[float, float, float, float]:
    axis = rng.normal(size=3)
    axis /= max(float(np.linalg.norm(axis)), 1e-12)
    turn = Rotation.from_rotvec(axis * rng.uniform(0.0, max_angle))
    return tuple(float(v) for v in (turn * Rotation.from_quat(q)).as_quat())  # type: ignore[return-value]


def clip_pose(clip: Clip, frame: int, rng: np.random.Generator | None = None, noise: float = 0.0) -> BodyPose:
    """Frame ``frame`` of ``clip``; with ``rng`` every joint turns by up to ``noise`` rad more (about a
    random axis; knees and elbows along their hinge, kept bent the way they bend)."""
    f = frame % clip.frames
    root = clip.root[f]
    jitter = noise if rng is not None else 0.0
    spherical = {j: _jitter(q[f], rng, jitter) if rng is not None and jitter > 0 else tuple(float(v) for v in q[f])
                 for j, q in clip.spherical.items()}
    revolute = {}
    for j, angles in clip.revolute.items():
        a = float(angles[f]) + (float(rng.uniform(-jitter, jitter)) if rng is not None else 0.0)
        revolute[j] = min(a, 0.0) if "knee" in j else max(a, 0.0)  # knees bend back (<= 0), elbows forward
    return BodyPose(tuple(float(v) for v in root), spherical, revolute)  # type: ignore[arg-type]


def sample_pose(rng: np.random.Generator, weights: dict[str, float], noise: float) -> BodyPose:
    """A random frame of a clip drawn by ``weights`` (clip name -> relative weight), jittered by ``noise``."""
    names = sorted(weights)
    p = np.array([weights[n] for n in names], dtype=np.float64)
    clip = load_clip(names[int(rng.choice(len(names), p=p / p.sum()))])
    return clip_pose(clip, int(rng.integers(clip.frames)), rng, noise)
