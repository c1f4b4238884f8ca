"""Reader for the original RoPose dataset format (T. Gulde's thesis; guthom/ropose code).

One set is laid out as (docs/original_format.md):

    <set>/metadata.json                       {"simulated", "greenscreened", "robotType"}
    <set>/world_transforms/dataset_<N>.json   link poses in the world (robot base) frame
    <set>/<cam>/transforms/dataset_<N>.json   the same link poses in that camera's OpenCV frame
    <set>/<cam>/rgb/<N>.png                   the image of frame N
    <set>/<cam>/CameraInfo.json               a ROS CameraInfo dump

The files were written from ROS with every value a string ("0.127300", "false", "[922.3, ...]"),
so the raw models below parse each value strictly; a bad one is reported with its file and field.
Labels are derived the way the original did: keypoints are link origins, 2D points are their
pinhole projections (no distortion), and nothing is known about occlusion.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, model_validator

from ropose.dataset.frame import Frame
from ropose.dataset.schema import METADATA_FILE, DatasetMetadata
from ropose.errors import DataError
from ropose.geometry import F64, invert_transform, make_transform, project_points, quat_xyzw_to_matrix
from ropose.io import read_model
from ropose.skeleton import ARM_7, UR_KEYPOINT_LINKS
from ropose.structures import (
    Box,
    CameraIntrinsics,
    Category,
    FrameLabel,
    InstanceLabel,
    KeypointLabel,
    Pose,
    Visibility,
)

WORLD_DIR = "world_transforms"
TRANSFORMS_DIR = "transforms"
RGB_DIR = "rgb"
CAMERA_INFO_FILE = "CameraInfo.json"
GENERATOR = "ropose-original"

# Keypoints J0..J6 are the origins of the UR links in UR_KEYPOINT_LINKS, in that order.
assert len(UR_KEYPOINT_LINKS) == ARM_7.num_keypoints

_FRAME_FILE = re.compile(r"dataset_(\d+)\.json")


# --- strict parsing of the string-typed values --------------------------------------------------


# These validators raise ValueError even for a wrong type: pydantic turns only ValueError (not
# TypeError) into a validation error that names the field.


def _number(value: object) -> float:
    """A finite number written as a string; a real JSON number is taken as it is."""
    # bool is an int subclass; "true" as a coordinate is a broken file, not 1.0.
    if isinstance(value, bool) or not isinstance(value, str | int | float):
        raise ValueError(f"expected a number string, got {type(value).__name__} {value!r}")
    try:
        out = float(value)
    except ValueError:
        raise ValueError(f"not a number: {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"not a finite number: {value!r}")
    return out


def _integer(value: object) -> int:
    """A whole number written as a string ("1280")."""
    if isinstance(value, bool) or not isinstance(value, str | int):
        raise ValueError(f"expected an integer string, got {type(value).__name__} {value!r}")
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"not an integer: {value!r}") from None


def _flag(value: object) -> bool:
    """A "true"/"false" string in any case, or a real JSON boolean; anything else is an error."""
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("true", "false"):
        return value.strip().lower() == "true"
    raise ValueError(f"expected 'true' or 'false', got {value!r}")


def _json_list(value: object) -> object:
    """A string holding a JSON list (how CameraInfo stores K, D, R, P); a real list passes."""
    if isinstance(value, list):
        return value
    if not isinstance(value, str):
        raise ValueError(f"expected a string holding a JSON list, got {type(value).__name__}")
    try:
        out = json.loads(value)
    except json.JSONDecodeError as exc:
        raise ValueError(f"not a JSON list ({exc})") from None
    if not isinstance(out, list):
        raise ValueError(f"expected a JSON list, got {value!r}")
    return out


Num = Annotated[float, BeforeValidator(_number)]
Int = Annotated[int, BeforeValidator(_integer)]
Flag = Annotated[bool, BeforeValidator(_flag)]
NumList = Annotated[list[Num], BeforeValidator(_json_list)]


# --- raw file shapes ----------------------------------------------------------------------------


class _Fixed(BaseModel):
    """A small fixed shape: unknown keys mean a misread file, so they are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class RawVector3(_Fixed):
    x: Num
    y: Num
    z: Num

    def array(self) -> F64:
        return np.array([self.x, self.y, self.z], dtype=np.float64)


class RawQuaternion(_Fixed):
    x: Num
    y: Num
    z: Num
    w: Num

    @model_validator(mode="after")
    def _not_zero(self) -> RawQuaternion:
        # quat_xyzw_to_matrix normalises; a zero quaternion would silently become NaNs.
        if math.hypot(self.x, self.y, self.z, self.w) < 1e-9:
            raise ValueError("quaternion has zero length")
        return self

    def matrix(self) -> F64:
        return quat_xyzw_to_matrix(np.array([self.x, self.y, self.z, self.w], dtype=np.float64))


class RawLinkPose(_Fixed):
    translation: RawVector3
    rotation: RawQuaternion

    def matrix(self) -> F64:
        return make_transform(self.rotation.matrix(), self.translation.array())


class RawTransforms(BaseModel):
    """One dataset_<N>.json: the arm's links, plus whatever else tf held (camera links...)."""

    model_config = ConfigDict(extra="ignore", frozen=True)

    ros_time: Num
    redundant: Flag
    base_link: RawLinkPose
    shoulder_link: RawLinkPose
    upper_arm_link: RawLinkPose
    forearm_link: RawLinkPose
    wrist_1_link: RawLinkPose
    wrist_2_link: RawLinkPose
    wrist_3_link: RawLinkPose

    def arm(self) -> list[RawLinkPose]:
        """The seven keypoint links in skeleton order (J0..J6)."""
        return [getattr(self, name) for name in UR_KEYPOINT_LINKS]

    def joints(self) -> F64:
        """(7,3) link origins in this file's frame."""
        return np.stack([link.translation.array() for link in self.arm()])


class RawMetadata(BaseModel):
    model_config = ConfigDict(extra="ignore", frozen=True)

    simulated: Flag
    greenscreened: Flag
    # the published sample sets omit robotType; every one of them shows the UR10
    robot_type: str = Field(default="UR10", alias="robotType", min_length=1)


class RawCameraInfo(BaseModel):
    """The parts of the CameraInfo dump a label needs; R, P and binning are not used."""

    model_config = ConfigDict(extra="ignore", frozen=True)

    k: NumList = Field(alias="K", min_length=9, max_length=9)
    d: NumList = Field(alias="D")
    width: Int = Field(gt=0)
    height: Int = Field(gt=0)


# --- folder scanning ----------------------------------------------------------------------------


def _scan_frames(folder: Path) -> dict[int, Path]:
    """Frame number -> dataset_<N>.json in a transforms folder, by number."""
    if not folder.is_dir():
        raise DataError(folder, "folder is missing")
    out: dict[int, Path] = {}
    for path in folder.glob("*.json"):
        match = _FRAME_FILE.fullmatch(path.name)
        if match is None:
            raise DataError(path, "file name is not dataset_<N>.json")
        index = int(match.group(1))
        if index in out:
            raise DataError(path, f"frame {index} is also in {out[index].name}")
        out[index] = path
    return dict(sorted(out.items()))


def _find_cameras(root: Path) -> list[str]:
    """Camera folders are the subfolders holding both transforms/ and rgb/."""
    return sorted(
        p.name
        for p in root.iterdir()
        if p.is_dir() and (p / TRANSFORMS_DIR).is_dir() and (p / RGB_DIR).is_dir()
    )


def _camera_info_path(cam_dir: Path) -> Path:
    # guthom/ropose_dataset_tools keeps CameraInfo.json beside the images; accept that place too.
    primary = cam_dir / CAMERA_INFO_FILE
    beside_images = cam_dir / RGB_DIR / CAMERA_INFO_FILE
    if not primary.is_file() and not beside_images.is_file():
        raise DataError(primary, f"camera info is missing (looked here and at {beside_images})")
    return primary if primary.is_file() else beside_images


def _read_intrinsics(path: Path) -> CameraIntrinsics:
    info = read_model(path, RawCameraInfo)
    k = np.array(info.k, dtype=np.float64).reshape(3, 3)
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise DataError(path, f"focal lengths must be positive, got fx={k[0, 0]} fy={k[1, 1]}", field="K")
    return CameraIntrinsics(
        width=info.width,
        height=info.height,
        fx=float(k[0, 0]),
        fy=float(k[1, 1]),
        cx=float(k[0, 2]),
        cy=float(k[1, 2]),
        distortion=list(info.d),
    )


# --- labels -------------------------------------------------------------------------------------


def _project(points_cam: F64, intrinsics: CameraIntrinsics) -> tuple[F64, np.ndarray]:
    """Pixel positions and an in-view mask: in front of the camera and inside [0,w)x[0,h)."""
    uv = project_points(points_cam, intrinsics.matrix())
    # A point on the camera plane (Z=0) has no projection; -1 is the original's "not visible" value.
    uv = np.where(np.isfinite(uv), uv, -1.0)
    inside = (
        (points_cam[:, 2] > 0)
        & (uv[:, 0] >= 0)
        & (uv[:, 0] < intrinsics.width)
        & (uv[:, 1] >= 0)
        & (uv[:, 1] < intrinsics.height)
    )
    return uv, inside


def _robot_instance(
    world: RawTransforms, cam: RawTransforms, intrinsics: CameraIntrinsics, model: str
) -> InstanceLabel:
    joints_world, joints_cam = world.joints(), cam.joints()
    uv, inside = _project(joints_cam, intrinsics)
    keypoints = [
        KeypointLabel(
            name=name,
            u=float(uv[i, 0]),
            v=float(uv[i, 1]),
            # The original never labelled occlusion: in view means visible.
            visibility=Visibility.VISIBLE if inside[i] else Visibility.OUTSIDE,
            world=joints_world[i].tolist(),
            camera=joints_cam[i].tolist(),
        )
        for i, name in enumerate(ARM_7.keypoints)
    ]
    box = Box.from_points(uv[inside]).clip(intrinsics.width, intrinsics.height) if inside.any() else None
    return InstanceLabel(
        instance_id=1,
        category=Category.ROBOT,
        model=model,
        skeleton=ARM_7.name,
        box=box,
        keypoints=keypoints,
    )


def _world_from_camera(world: RawTransforms, cam: RawTransforms) -> F64:
    """T_world_cam = T_world_base @ T_base_cam; both files hold the base link, so no camera link is needed."""
    return world.base_link.matrix() @ invert_transform(cam.base_link.matrix())


def build_label(
    camera: str,
    index: int,
    world: RawTransforms,
    cam: RawTransforms,
    intrinsics: CameraIntrinsics,
    model: str,
) -> FrameLabel:
    """The label of frame ``index`` seen by ``camera``; time and redundancy come from the camera's file."""
    return FrameLabel(
        frame=index,
        camera=camera,
        image=f"{RGB_DIR}/{index}.png",
        mask=None,
        sequence=None,
        timestamp=cam.ros_time,
        redundant=cam.redundant,
        camera_pose=Pose.from_matrix(_world_from_camera(world, cam)),
        instances=[_robot_instance(world, cam, intrinsics, model)],
    )


# --- the reader ---------------------------------------------------------------------------------


class OriginalSplitReader:
    """A set in the original RoPose format, read into the same frames as RoposeSplitReader."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)
        raw = read_model(self.root / METADATA_FILE, RawMetadata)
        self._world_files = _scan_frames(self.root / WORLD_DIR)
        cameras = _find_cameras(self.root)
        if not cameras:
            raise DataError(
                self.root, f"no camera folder (a subfolder with {TRANSFORMS_DIR}/ and {RGB_DIR}/)"
            )
        # Checked up front so a gap fails when the set is opened, not halfway through training.
        self._camera_files = {cam: self._match_world(cam) for cam in cameras}
        self.metadata = DatasetMetadata(
            robot_type=raw.robot_type.lower(),
            simulated=raw.simulated,
            greenscreened=raw.greenscreened,
            generator=GENERATOR,
            generator_version="unknown",
            cameras={cam: _read_intrinsics(_camera_info_path(self.root / cam)) for cam in cameras},
            skeletons={Category.ROBOT.value: ARM_7.name},
            occlusion_labelled=False,
        )

    def _match_world(self, camera: str) -> dict[int, Path]:
        """The camera's transforms file for every world frame; extra camera files are ignored."""
        folder = self.root / camera / TRANSFORMS_DIR
        files = _scan_frames(folder)
        for index in self._world_files:
            if index not in files:
                raise DataError(
                    folder / f"dataset_{index}.json",
                    f"missing: frame {index} is in {WORLD_DIR}/ but camera {camera} has no transforms for it",
                )
        return {index: files[index] for index in self._world_files}

    @property
    def cameras(self) -> list[str]:
        return list(self.metadata.cameras)

    def indices(self, camera: str) -> list[int]:
        return list(self._camera_files[camera])

    def frame(self, camera: str, index: int) -> Frame:
        files = self._camera_files.get(camera)
        if files is None:
            raise KeyError(f"no camera {camera!r} in {self.root}; cameras are {self.cameras}")
        if index not in files:
            raise KeyError(f"no frame {index} in {self.root / WORLD_DIR}")
        world = read_model(self._world_files[index], RawTransforms)
        cam = read_model(files[index], RawTransforms)
        intrinsics = self.metadata.cameras[camera]
        label = build_label(camera, index, world, cam, intrinsics, self.metadata.robot_type)
        return Frame(
            label=label,
            intrinsics=intrinsics,
            image_path=self.root / camera / label.image,
            mask_path=None,
        )

    def __iter__(self) -> Iterator[Frame]:
        for cam in self.cameras:
            for index in self._camera_files[cam]:
                yield self.frame(cam, index)

    def __len__(self) -> int:
        return sum(len(files) for files in self._camera_files.values())
