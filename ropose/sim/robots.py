"""A registry of robot descriptions: another arm is a new entry, not new code."""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import pybullet_data

from ropose.errors import RoposeError
from ropose.skeleton import UR_KEYPOINT_LINKS


@dataclass(frozen=True)
class RobotSpec:
    """An arm: its URDF inside example-robot-data, and the links whose frames are the keypoints."""

    name: str
    urdf: str
    keypoint_links: tuple[str, ...]
    skeleton: str = "arm7"


@dataclass(frozen=True)
class HumanSpec:
    """pybullet_data's humanoid: y-up, about 6.5 units tall at scale 1."""

    name: str = "humanoid"
    urdf: str = "humanoid/humanoid.urdf"
    skeleton: str = "humanoid15"
    nominal_height: float = 6.476
    # keypoint name -> link name; the pelvis is the 'root' link's frame.
    link_of: tuple[tuple[str, str], ...] = (
        ("pelvis", "root"),
        ("chest", "chest"),
        ("neck", "neck"),
        ("right_shoulder", "right_shoulder"),
        ("right_elbow", "right_elbow"),
        ("right_wrist", "right_wrist"),
        ("left_shoulder", "left_shoulder"),
        ("left_elbow", "left_elbow"),
        ("left_wrist", "left_wrist"),
        ("right_hip", "right_hip"),
        ("right_knee", "right_knee"),
        ("right_ankle", "right_ankle"),
        ("left_hip", "left_hip"),
        ("left_knee", "left_knee"),
        ("left_ankle", "left_ankle"),
    )
    # link name -> what covers it on a dressed worker (`sim.appearance.human_clothes`): the head and
    # hands are skin, the forearms a sleeve (skin when rolled up), the feet shoes; the base link has no shape
    clothing: tuple[tuple[str, str], ...] = (
        ("root", "trousers"), ("chest", "shirt"), ("neck", "skin"),
        ("right_shoulder", "shirt"), ("right_elbow", "sleeve"), ("right_wrist", "skin"),
        ("left_shoulder", "shirt"), ("left_elbow", "sleeve"), ("left_wrist", "skin"),
        ("right_hip", "trousers"), ("right_knee", "trousers"), ("right_ankle", "shoe"),
        ("left_hip", "trousers"), ("left_knee", "trousers"), ("left_ankle", "shoe"),
    )


ROBOTS: dict[str, RobotSpec] = {
    "ur10": RobotSpec("ur10", "ur_description/urdf/ur10_robot.urdf", UR_KEYPOINT_LINKS),
    "ur5": RobotSpec("ur5", "ur_description/urdf/ur5_robot.urdf", UR_KEYPOINT_LINKS),
    "ur3": RobotSpec("ur3", "ur_description/urdf/ur3_robot.urdf", UR_KEYPOINT_LINKS),
}

HUMAN = HumanSpec()

_PACKAGE_PREFIX = "package://example-robot-data/robots/"


def robots_dir() -> Path:
    """Where example-robot-data installed its robot descriptions."""
    try:
        dist = metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        raise RoposeError("package example-robot-data is not installed (pip install example-robot-data)") from None
    return Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))


def resolved_urdf(spec: RobotSpec, cache_dir: Path | None = None) -> Path:
    """The spec's URDF with `package://` mesh paths rewritten to absolute ones, as pybullet needs."""
    base = robots_dir()
    source = base / spec.urdf
    if not source.is_file():
        raise RoposeError(f"URDF of robot '{spec.name}' not found: {source}")
    text = source.read_text(encoding="utf-8").replace(_PACKAGE_PREFIX, f"{base}/")
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    folder = cache_dir or Path(tempfile.gettempdir()) / "ropose-urdf"
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{spec.name}-{digest}.urdf"
    if not target.is_file():
        tmp = target.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(target)
    return target


def human_urdf(spec: HumanSpec = HUMAN) -> Path:
    path = Path(pybullet_data.getDataPath()) / spec.urdf
    if not path.is_file():
        raise RoposeError(f"humanoid URDF not found: {path}")
    return path
