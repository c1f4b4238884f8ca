"""A registry of robot descriptions: another arm is a new entry, not new code."""

from __future__ import annotations

import hashlib
import os
import re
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
        ("hair", "hair"), ("right_eye", "eyes"), ("left_eye", "eyes"), ("nose", "skin"),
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
    return _cached_urdf(source.read_text(encoding="utf-8").replace(_PACKAGE_PREFIX, f"{base}/"), spec.name, cache_dir)


def _cached_urdf(text: str, name: str, cache_dir: Path | None) -> Path:
    """``text`` as a URDF file named by its content, written once (atomically: workers race for it)."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    folder = cache_dir or Path(tempfile.gettempdir()) / "ropose-urdf"
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{name}-{digest}.urdf"
    if not target.is_file():
        tmp = target.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(target)
    return target


# the links whose shapes a build thickens: torso and limbs (the head, hands and feet keep their size)
_GIRTH_LINKS = ("root", "chest", "right_hip", "right_knee", "right_shoulder", "right_elbow", "left_hip",
                "left_knee", "left_shoulder", "left_elbow")
_RADIUS = re.compile(r'radius\s*=\s*"([0-9.eE+-]+)"')


def _thickened(urdf: str, girth: float) -> str:
    """The URDF with every sphere and capsule radius of the torso and limb links times ``girth``; the joint
    origins, and so the keypoints and the height, stay as they were."""
    def link(match: re.Match[str]) -> str:
        body = match.group(0)
        if match.group(1) not in _GIRTH_LINKS:
            return body
        return _RADIUS.sub(lambda r: f'radius="{float(r.group(1)) * girth:.6f}"', body)

    return re.sub(r'<link name="([^"]+)"\s*>.*?</link>', link, urdf, flags=re.S)


# hair over the back and top of the head (link 'neck': a sphere of radius 0.41 at y 0.7, the face at +x, where
# the feet point): a slightly larger sphere set back and up, drawn only (no collision, so no pose changes)
_HAIR = ('<link name="hair"><visual><origin rpy="0 0 0" xyz="-0.07 0.74 0"/><geometry><sphere radius="0.43"/>'
         '</geometry></visual></link><joint name="hair" type="fixed"><parent link="neck"/><child link="hair"/>'
         '<origin rpy="0 0 0" xyz="0 0 0"/></joint>')


# eyes and a nose on the face (+x), drawn only like the hair: each eye a small sphere sunk into the head so
# a dark disc shows, the nose a skin-coloured bump that shows in profile; the humanoid's right is +z
_FACE = "".join(
    f'<link name="{name}"><visual><origin rpy="0 0 0" xyz="{xyz}"/><geometry><sphere radius="{r}"/></geometry>'
    f'</visual></link><joint name="{name}" type="fixed"><parent link="neck"/><child link="{name}"/>'
    '<origin rpy="0 0 0" xyz="0 0 0"/></joint>'
    for name, xyz, r in (("right_eye", "0.35 0.77 0.14", 0.085), ("left_eye", "0.35 0.77 -0.14", 0.085),
                         ("nose", "0.40 0.64 0", 0.07)))


def human_urdf(spec: HumanSpec = HUMAN, girth: float = 1.0, hair: bool = False, face: bool = False,
               cache_dir: Path | None = None) -> Path:
    """pybullet_data's humanoid; at another ``girth``, with ``hair`` or a ``face``, a copy (thickened, with
    the extra drawn-only links) written once into a cache folder."""
    path = Path(pybullet_data.getDataPath()) / spec.urdf
    if not path.is_file():
        raise RoposeError(f"humanoid URDF not found: {path}")
    if girth == 1.0 and not hair and not face:
        return path
    text = _thickened(path.read_text(encoding="utf-8", errors="replace"), girth)
    extra = (_HAIR if hair else "") + (_FACE if face else "")
    if extra:
        text = text.replace("</robot>", f"{extra}\n</robot>", 1)
    return _cached_urdf(text, spec.name, cache_dir)
