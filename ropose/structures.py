"""The shared vocabulary: cameras, poses, boxes, keypoints and per-frame labels.

These are pydantic models because they cross file boundaries (label JSON, metadata); every
stage, from simulation to tracking, speaks in them. Numbers are stored as numbers.
"""

from __future__ import annotations

from enum import IntEnum, StrEnum
from typing import Annotated, Any

import numpy as np
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    NonNegativeInt,
    PositiveFloat,
    field_validator,
    model_validator,
)

from ropose.geometry import F64

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
FrameKey = tuple[int, str, int]  # a frame of a list of readers: reader index, camera, frame index


def _ordered(v: tuple[float, float]) -> tuple[float, float]:
    if v[0] > v[1]:
        raise ValueError(f"range [{v[0]}, {v[1]}] has its low end above its high end")
    return v


Interval = Annotated[tuple[float, float], AfterValidator(_ordered)]  # a [low, high] range of a setting
IntInterval = Annotated[tuple[int, int], AfterValidator(_ordered)]
CountInterval = Annotated[tuple[NonNegativeInt, NonNegativeInt], AfterValidator(_ordered)]  # a range of counts
PositiveInterval = Annotated[tuple[PositiveFloat, PositiveFloat], AfterValidator(_ordered)]  # e.g. a scale factor


class Strict(BaseModel):
    """Base for file-boundary models (labels, metadata, params): unknown keys are errors, not silently dropped,
    and so are NaN and infinite numbers (Python's json and pydantic's floats take them by default)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class Visibility(IntEnum):
    """Per keypoint: outside the image (or behind the camera), inside but occluded, visible."""

    OUTSIDE = 0
    OCCLUDED = 1
    VISIBLE = 2


class Category(StrEnum):
    ROBOT = "robot"
    PERSON = "person"


class CameraIntrinsics(Strict):
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float
    distortion: list[float] = Field(default_factory=list)

    def matrix(self) -> F64:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


class Pose(Strict):
    """A rigid transform; for a camera it is world_from_camera (OpenCV camera axes)."""

    rotation: Annotated[list[Vec3], Field(min_length=3, max_length=3)]
    translation: Vec3

    @field_validator("rotation")
    @classmethod
    def _orthonormal(cls, r: list[list[float]]) -> list[list[float]]:
        m = np.asarray(r)
        if not np.allclose(m @ m.T, np.eye(3), atol=1e-4) or np.linalg.det(m) < 0:
            raise ValueError("rotation is not a proper orthonormal matrix")
        return r

    @classmethod
    def from_matrix(cls, t: F64) -> Pose:
        return cls(rotation=t[:3, :3].tolist(), translation=t[:3, 3].tolist())

    def matrix(self) -> F64:
        t = np.eye(4)
        t[:3, :3] = self.rotation
        t[:3, 3] = self.translation
        return t


class Box(Strict):
    """Axis-aligned box in pixels, corners (x0, y0) top-left and (x1, y1) bottom-right."""

    x0: float
    y0: float
    x1: float
    y1: float

    @model_validator(mode="after")
    def _ordered(self) -> Box:
        if self.x1 < self.x0 or self.y1 < self.y0:
            raise ValueError(f"box corners are not ordered: {self.as_xyxy()}")
        return self

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return self.width * self.height

    def as_xyxy(self) -> tuple[float, float, float, float]:
        return (self.x0, self.y0, self.x1, self.y1)

    @classmethod
    def from_points(cls, uv: F64) -> Box:
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        return cls(x0=float(lo[0]), y0=float(lo[1]), x1=float(hi[0]), y1=float(hi[1]))

    @classmethod
    def from_mask(cls, pixels: np.ndarray) -> Box | None:
        """Tight box around a boolean mask, pixel edges included (x1 = last column + 1); None if empty."""
        rows = np.flatnonzero(pixels.any(axis=1))
        if rows.size == 0:
            return None
        cols = np.flatnonzero(pixels.any(axis=0))
        return cls(x0=float(cols[0]), y0=float(rows[0]), x1=float(cols[-1] + 1), y1=float(rows[-1] + 1))

    def clip(self, width: int, height: int) -> Box:
        return Box(
            x0=min(max(self.x0, 0.0), width),
            y0=min(max(self.y0, 0.0), height),
            x1=min(max(self.x1, 0.0), width),
            y1=min(max(self.y1, 0.0), height),
        )


class Detection(Strict):
    """A detector's finding in image pixels: a box, what it holds, and how sure the detector is."""

    box: Box
    category: Category
    score: float = Field(ge=0, le=1)


class KeypointLabel(Strict):
    name: str
    u: float
    v: float
    visibility: Visibility
    world: Vec3 | None = None
    camera: Vec3 | None = None


class InstanceLabel(Strict):
    """One robot or person in a frame. Keypoints of a robot pasted in 2D (composite clutter) have no
    world/camera coordinates: they are not in this camera's 3D frame."""

    instance_id: int = Field(ge=1, description="value of this instance in the frame's mask")
    category: Category
    model: str = Field(description="robot type (ur10, ...) or human model name")
    skeleton: str
    box: Box | None = Field(description="tight box of the visible pixels; null if none are")
    keypoints: list[KeypointLabel]
    joint_positions: list[float] = Field(default_factory=list, description="robot joint angles, rad")

    def uv(self) -> F64:
        return np.array([[k.u, k.v] for k in self.keypoints], dtype=np.float64).reshape(-1, 2)

    def visibility(self) -> np.ndarray:
        return np.array([int(k.visibility) for k in self.keypoints], dtype=np.int64)

    def joints_world(self) -> F64:
        return np.array([k.world for k in self.keypoints], dtype=np.float64)

    def joints_camera(self) -> F64:
        return np.array([k.camera for k in self.keypoints], dtype=np.float64)


class FrameLabel(Strict):
    """Everything known about one image: where the camera was and every instance in view."""

    frame: int = Field(ge=0)
    camera: str
    image: str = Field(description="image path relative to the camera folder")
    mask: str | None = Field(default=None, description="instance mask path relative to the camera folder")
    sequence: str | None = None
    timestamp: float | None = None
    redundant: bool = False
    camera_pose: Pose
    instances: list[InstanceLabel]
    provenance: dict[str, Any] = Field(default_factory=dict, description="how the image was made (seeded choices)")

    def instances_of(self, category: Category) -> list[InstanceLabel]:
        return [i for i in self.instances if i.category == category]
