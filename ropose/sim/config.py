"""Settings of the simulated data generator (plain pydantic; the pipeline fills them from params.yaml)."""

from __future__ import annotations

import hashlib
import math
from typing import Literal

from pydantic import Field, ValidationInfo, field_validator, model_validator

from ropose.sim.motions import available_clips
from ropose.structures import CameraIntrinsics, CountInterval, Interval, PositiveInterval, Strict


class CameraSampling(Strict):
    """Thesis 3.3.2.1: a camera on a sphere around the base, looking at a shifted point."""

    radius: Interval = (2.0, 8.0)
    polar: Interval = Field(default=(0.3, 1.7), description="from the +z axis, rad")
    azimuth: Interval = (0.0, 2 * math.pi)
    lookat_height: float = Field(default=0.5, description="look-at point above the base before the offset, m")
    lookat_offset: float = Field(default=2.0, ge=0, description="max |offset| per axis of the look-at point, m")
    random_roll: bool = Field(default=True, description="random up vector: random roll about the optical axis")
    min_joints_in_view: int = Field(default=4, ge=0, description="resample the camera until this many fit")
    max_tries: int = Field(default=200, ge=1)
    near: float = Field(default=0.05, gt=0)
    far: float = Field(default=50.0, gt=0)

    @field_validator("radius")
    @classmethod
    def _positive_radius(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] <= 0:
            raise ValueError(f"radius must be positive, got {v[0]}")
        return v

    @field_validator("polar")
    @classmethod
    def _polar_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        if v[0] < 0 or v[1] > math.pi:
            raise ValueError(f"polar angles must lie in [0, pi], got [{v[0]}, {v[1]}]")
        return v


# Upright work-like motions weigh most; getting up from the floor covers crouching and kneeling, crawl
# all fours; flips, cartwheels and rolls are left out (nobody does them beside a robot).
DEFAULT_MOTIONS: dict[str, float] = {"walk": 3.0, "run": 1.0, "punch": 2.0, "kick": 1.0, "dance_a": 1.0,
                                     "dance_b": 1.0, "jump": 1.0, "spin": 1.0, "getup_faceup": 1.0,
                                     "getup_facedown": 1.0, "crawl": 0.5}


class HumanSampling(Strict):
    """Humanoid figures (pybullet_data's humanoid) standing around the robot."""

    count: CountInterval = (0, 2)
    distance: Interval = Field(default=(1.2, 3.5), description="from the robot base, m")
    height: Interval = Field(default=(1.55, 1.95), description="standing height, m")
    girth: PositiveInterval = Field(default=(0.85, 1.25), description="torso and limb thickness factor (3 builds "
                            "from thin to broad, each at 3 heights)")
    motions: dict[str, float] = Field(default_factory=lambda: dict(DEFAULT_MOTIONS), description="motion-capture "
                                      "clip -> weight: a person's pose is a random frame of one (ropose.sim.motions)")
    random_pose: float = Field(default=0.15, ge=0, le=1, description="chance of a random joint-angle pose instead "
                               "(scaled by pose_scale); 1 when motions is empty")
    pose_noise: float = Field(default=0.15, ge=0, le=1, description="a clip pose's joints turn by up to this, rad")
    pose_scale: float = Field(default=1.0, ge=0, description="scales the random joint angles")
    max_tries: int = Field(default=30, ge=1)

    @field_validator("motions")
    @classmethod
    def _known_clips(cls, v: dict[str, float]) -> dict[str, float]:
        known = available_clips()
        unknown = sorted(set(v) - set(known))
        if unknown:
            raise ValueError(f"unknown motion clips {unknown}; installed: {list(known)}")
        if any(w < 0 for w in v.values()) or (v and sum(v.values()) <= 0):
            raise ValueError("motion weights must be >= 0 with a positive sum")
        return v


class SequenceSampling(Strict):
    """`seq_*` splits: a static camera and the arm moving smoothly between random waypoints."""

    count: int = Field(default=2, ge=0)
    frames: int = Field(default=100, ge=1)
    segment_frames: CountInterval = Field(default=(15, 40), description="frames to move between waypoints")
    dwell_frames: CountInterval = Field(default=(0, 6), description="frames standing still at a waypoint")
    waypoint_range: float = Field(default=1.5, gt=0, description="max joint change to the next waypoint, rad")
    max_joint_step: float = Field(default=0.12, gt=0, description="max joint change per frame, rad")
    fps: float = Field(default=10.0, gt=0, description="frame rate of the recorded sequence")
    walkers: CountInterval = Field(default=(0, 1), description="people walking past (the `walk` clip), besides "
                                   "the standing ones: they enter, cross the view and leave")
    walk_distance: Interval = Field(default=(1.8, 3.5), description="a walker's closest approach to the base, m "
                                    "(beyond the arm's reach: the trajectory never meets them)")


# Light to dark, roughly the Fitzpatrick scale's six types as rendered sRGB (0-1).
SKIN_RGB: tuple[tuple[float, float, float], ...] = (
    (0.96, 0.84, 0.75), (0.91, 0.74, 0.62), (0.80, 0.62, 0.48), (0.66, 0.47, 0.34), (0.48, 0.33, 0.23),
    (0.31, 0.21, 0.15),
)
# black, dark brown, brown, auburn, blond, grey (sRGB 0-1)
HAIR_RGB: tuple[tuple[float, float, float], ...] = (
    (0.06, 0.05, 0.05), (0.20, 0.13, 0.08), (0.38, 0.25, 0.15), (0.50, 0.24, 0.12), (0.78, 0.64, 0.40),
    (0.62, 0.62, 0.60),
)


class Appearance(Strict):
    """Renderer-side randomisation against the sim-to-real gap (2D effects live in `composite`)."""

    robot_rgba: tuple[float, float, float, float] = (0.78, 0.80, 0.84, 1.0)
    human_rgba: tuple[float, float, float, float] = (0.80, 0.72, 0.64, 1.0)
    background_rgb: tuple[int, int, int] = Field(default=(0, 177, 64), description="chroma-key green")
    random_colors: float = Field(default=0.0, ge=0, le=1, description="chance of random link and human colours")
    human_clothes: float = Field(default=0.0, ge=0, le=1, description="chance a human is dressed: skin on head "
                                 "and hands, a shirt, trousers and shoes (else one colour, like a mannequin)")
    skin_rgb: tuple[tuple[float, float, float], ...] = Field(
        default=SKIN_RGB, min_length=1, description="skin tones a dressed human draws from (brightness varies 10 %)")
    long_sleeves: float = Field(default=0.5, ge=0, le=1, description="chance a dressed human's forearms are covered")
    hair: float = Field(default=0.0, ge=0, le=1, description="chance a dressed human has hair over the back and "
                        "top of the head, the face left bare: without it the humanoid looks the same from the front "
                        "and the back, so its left and right are a guess (0: no hair shape in the body at all)")
    hair_rgb: tuple[tuple[float, float, float], ...] = Field(
        default=HAIR_RGB, min_length=1, description="hair colours a human draws from (brightness varies 15 %)")
    face: bool = Field(default=False, description="two dark eyes and a nose on every humanoid's head: a front "
                       "that shows whatever the hair and skin colours (a uniform head is a face or hair alike)")
    eye_rgb: tuple[float, float, float] = Field(default=(0.08, 0.06, 0.05), description="a dressed human's eyes")
    textures: int = Field(default=0, ge=0, description="procedural textures in the pool; 0 = none")
    texture_probability: float = Field(default=0.0, ge=0, le=1, description="chance a frame's robot is textured")
    mesh_materials: float = Field(default=0.0, ge=0, le=1, description="chance a frame's robot wears its meshes' "
                                  "own materials (the product's look: ropose/sim/materials.py), each jittered")
    material_jitter: float = Field(default=0.15, ge=0, le=1, description="each material's brightness times "
                                   "U(1 - j, 1 + j)")
    shadows: float = Field(default=0.0, ge=0, le=1, description="chance a frame is rendered with shadows (the "
                           "bodies on each other: the green background receives none)")
    light_direction: tuple[float, float, float] = Field(default=(0.4, -0.3, 1.0), description="fixed light")
    light_ambient_default: float = Field(default=0.6, ge=0)
    light_diffuse_default: float = Field(default=0.35, ge=0)
    light_specular_default: float = Field(default=0.05, ge=0)
    random_light: bool = Field(default=False, description="random light direction and strength per frame")
    light_ambient: Interval = (0.45, 0.75)
    light_diffuse: Interval = (0.2, 0.6)
    light_specular: Interval = (0.0, 0.3)
    excluded_hue_deg: Interval = Field(default=(60.0, 180.0), description="hues never drawn: the key's greens")

    @field_validator("eye_rgb")
    @classmethod
    def _unit_eye(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(0.0 <= c <= 1.0 for c in v):
            raise ValueError(f"eye_rgb = {v}: each channel must be in [0, 1]")
        return v

    @field_validator("skin_rgb", "hair_rgb")
    @classmethod
    def _unit_rgb(cls, v: tuple[tuple[float, float, float], ...], info: ValidationInfo
                  ) -> tuple[tuple[float, float, float], ...]:
        for i, rgb in enumerate(v):
            if not all(0.0 <= c <= 1.0 for c in rgb):
                raise ValueError(f"{info.field_name}[{i}] = {rgb}: each channel must be in [0, 1]")
        return v


class DistractorSampling(Strict):
    """Boxes and cylinders on the floor around the robot (crates, cabinets, barrels, posts): they hide parts of
    the arm and the people, their pixels are the scene's and no instance's (off by default)."""

    count: CountInterval = Field(default=(0, 0), description="objects per random frame")
    distance: PositiveInterval = Field(default=(0.9, 3.5), description="from the robot base, m")
    size: PositiveInterval = Field(default=(0.15, 1.2), description="each side, m (a cylinder: diameter, height)")
    pool: int = Field(default=10, ge=1, description="objects built once per scene, posed per frame")
    max_tries: int = Field(default=20, ge=1)


class MountSampling(Strict):
    """A pedestal under the robot (off by default): the arm's base on top of it, the floor that much lower, so
    the people and objects stand lower; the pedestal hides the base from below and is no instance."""

    probability: float = Field(default=0.0, ge=0, le=1, description="chance a frame (a sequence) has one")
    height: PositiveInterval = Field(default=(0.3, 0.9), description="m, the floor below the base")
    width: PositiveInterval = Field(default=(0.3, 0.7), description="m, a side or the diameter")
    builds: int = Field(default=6, ge=1, description="pedestals built once per scene (half boxes, half cylinders)")


class SimConfig(Strict):
    robot: str = "ur10"
    seed: int = 0
    renderer: Literal["auto", "egl", "tiny"] = "auto"
    workers: int = Field(default=2, ge=1)
    intrinsics: CameraIntrinsics = CameraIntrinsics(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)
    cameras_per_scene: int = Field(default=1, ge=1)
    splits: dict[str, int] = Field(default_factory=lambda: {"train": 100, "val": 20, "test": 20})
    camera: CameraSampling = CameraSampling()
    humans: HumanSampling = HumanSampling()
    distractors: DistractorSampling = DistractorSampling()
    mounts: MountSampling = MountSampling()
    sequences: SequenceSampling = SequenceSampling()
    appearance: Appearance = Appearance()
    occlusion_tolerance_m: float = Field(default=0.12, ge=0, description="depth slack before a joint is hidden")
    occlusion_window_px: int = Field(default=2, ge=0, description="half-size of the window searched for the joint")
    floor_clearance_m: float = Field(default=0.02, description="links above the base must stay this high")
    self_collision: bool = True
    write_masks: bool = True

    @field_validator("robot")
    @classmethod
    def _known_robot(cls, name: str) -> str:
        from ropose.sim.robots import ROBOTS

        if name not in ROBOTS:
            raise ValueError(f"unknown robot '{name}'; known: {sorted(ROBOTS)}")
        return name

    @field_validator("splits")
    @classmethod
    def _split_names(cls, splits: dict[str, int]) -> dict[str, int]:
        for name, n in splits.items():
            if name.startswith("seq_"):
                raise ValueError(f"split '{name}': seq_* splits come from 'sequences', not 'splits'")
            if n < 0:
                raise ValueError(f"split '{name}' has a negative frame count {n}")
        return splits

    @model_validator(mode="after")
    def _far_beyond_near(self) -> SimConfig:
        if self.camera.far <= self.camera.near:
            raise ValueError("camera.far must exceed camera.near")
        return self

    def fingerprint(self, exclude: frozenset[str] = frozenset({"workers", "splits"})) -> str:
        """Hash of what changes a frame's content (not how many frames, nor how many workers)."""
        data = self.model_dump_json(exclude=set(exclude))
        return hashlib.sha256(data.encode()).hexdigest()[:16]
