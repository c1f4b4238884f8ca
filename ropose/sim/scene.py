"""A headless pybullet scene: one robot, a pool of humanoids, a camera that renders them.

Each worker process owns one Scene (its own physics client). Renders use EGL where the plugin
loads and TinyRenderer otherwise; ``Scene.renderer`` says which.
"""

from __future__ import annotations

import contextlib
import os
import pkgutil
from dataclasses import dataclass, field

import cv2
import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

from ropose.geometry import F64, invert_transform
from ropose.sim.config import SimConfig
from ropose.sim.materials import material_urdf
from ropose.sim.robots import HUMAN, ROBOTS, human_urdf, resolved_urdf
from ropose.sim.textures import write_textures
from ropose.structures import CameraIntrinsics

PARKED = (0.0, 0.0, -1000.0)  # unused humanoids wait below here, far beyond the far plane
PARK_SPACING = 10.0  # m between parked bodies: overlapping ones would give the collision check every pair


@dataclass(frozen=True)
class HumanState:
    """Where a humanoid stands and how it is posed."""

    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    scale_index: int
    spherical: dict[int, tuple[float, float, float, float]] = field(default_factory=dict)
    revolute: dict[int, float] = field(default_factory=dict)


RGBA = tuple[float, float, float, float]


@dataclass(frozen=True)
class MountState:
    """The pedestal under the robot: a build of the scene's pool, turned by ``yaw``, in a colour."""

    index: int
    yaw: float
    rgba: RGBA


@dataclass(frozen=True)
class DistractorState:
    """One of the scene's distractor objects (its pool index) on the floor, turned by ``yaw``, in a colour."""

    index: int
    position: tuple[float, float, float]
    yaw: float
    rgba: RGBA


@dataclass(frozen=True)
class Light:
    direction: tuple[float, float, float]
    ambient: float
    diffuse: float
    specular: float


@dataclass(frozen=True)
class Look:
    """How a frame's bodies are coloured and lit (planned, so any worker renders the same)."""

    robot_rgba: tuple[RGBA, ...]  # per robot link, base first
    human_rgba: tuple[tuple[RGBA, ...], ...]  # per human slot, per link (base first, as robot_rgba)
    light: Light  # always explicit: TinyRenderer keeps the last light it was given
    robot_texture: int | None = None  # index into the scene's texture pool
    robot_materials: tuple[RGBA, ...] | None = None  # per visual shape (`Scene.robot_visuals`): the mesh materials
    shadows: bool = False  # the light casts shadows (TinyRenderer's shadow map)


@dataclass(frozen=True)
class Render:
    rgb: np.ndarray  # (H,W,3) uint8
    body: np.ndarray  # (H,W) int32 pybullet body id per pixel, -1 background
    depth: np.ndarray  # (H,W) float32 distance along the optical axis, m


def projection_matrix(k: CameraIntrinsics, near: float, far: float, renderer: str = "egl") -> list[float]:
    """OpenGL projection (column-major) that reproduces u = fx X/Z + cx, v = fy Y/Z + cy exactly.

    Pixel centres sit at integer coordinates (OpenCV); the image's top row is v = 0. OpenGL (EGL)
    samples pixel centres; TinyRenderer samples pixel (c, r) at (c - 0.5, r + 0.5), so its
    principal point is moved by (-0.5, +0.5) to compensate (measured: tests/ropose/sim/test_labels.py).
    """
    w, h = k.width, k.height
    cx, cy = (k.cx - 0.5, k.cy + 0.5) if renderer == "tiny" else (k.cx, k.cy)
    m = np.zeros((4, 4))
    m[0, 0] = 2 * k.fx / w
    m[0, 2] = 1 - (2 * cx + 1) / w
    m[1, 1] = 2 * k.fy / h
    m[1, 2] = (2 * cy + 1) / h - 1
    m[2, 2] = -(far + near) / (far - near)
    m[2, 3] = -2 * far * near / (far - near)
    m[3, 2] = -1
    return m.T.reshape(-1).tolist()


_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])


def view_matrix(world_from_camera: F64) -> list[float]:
    """OpenGL view matrix (column-major) of an OpenCV camera pose."""
    return (_CV_TO_GL @ invert_transform(world_from_camera)).T.reshape(-1).tolist()


def _load_egl(client: BulletClient) -> bool:
    loader = pkgutil.get_loader("eglRenderer")
    if loader is None:
        return False
    with _quiet_stdout():
        plugin = client.loadPlugin(loader.get_filename(), "_eglRendererPlugin")  # type: ignore[attr-defined]
    return plugin >= 0


@contextlib.contextmanager
def _quiet_stdout():  # type: ignore[no-untyped-def]
    """pybullet's C code prints to fd 1; keep the progress bar readable."""
    fd = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(fd, 1)
        os.close(fd)


class Scene:
    def __init__(self, config: SimConfig, max_humans: int | None = None, render: bool = True) -> None:
        self.config = config
        with _quiet_stdout():
            self.client = BulletClient(connection_mode=pb.DIRECT)
        self.renderer = "none"
        if render:
            self.renderer = self._choose_renderer(config.renderer)
        spec = ROBOTS[config.robot]
        flags = pb.URDF_USE_SELF_COLLISION if config.self_collision else 0
        # the materials' URDF has the same links and silhouette, one visual per material (tests/ropose/sim)
        urdf = material_urdf(spec) if config.appearance.mesh_materials > 0 else resolved_urdf(spec)
        with _quiet_stdout():
            self.robot = self.client.loadURDF(str(urdf), useFixedBase=True, flags=flags)
        links = self._links(self.robot)
        self.robot_keypoint_links = [links[name] for name in spec.keypoint_links]
        self.robot_joints = [
            j for j in range(self.client.getNumJoints(self.robot))
            if self.client.getJointInfo(self.robot, j)[2] == pb.JOINT_REVOLUTE
        ]
        self.joint_limits = np.array(
            [self.client.getJointInfo(self.robot, j)[8:10] for j in self.robot_joints], dtype=np.float64
        )
        # only links behind a revolute joint can reach the floor; the base stands on it
        self.moving_links = self._moving_links(self.robot)
        self.robot_links = list(range(-1, self.client.getNumJoints(self.robot)))
        self.robot_visuals = self._visuals(self.robot)
        self.textures = [self.client.loadTexture(str(p)) for p in write_textures(config)]
        self.active_humans: list[int] = []
        n_humans = config.humans.count[1] + config.sequences.walkers[1] if max_humans is None else max_humans
        self.human_builds = self._human_builds()
        self.humans: list[list[int]] = [self._load_humans() for _ in range(n_humans)]
        self.human_keypoint_links: list[int] = []
        self.human_parts: list[str] = []  # per human link, base first: what a dressed worker wears there
        self.human_joint_indices: dict[str, int] = {}  # joint name -> pybullet joint index (all builds alike)
        if self.humans:
            body = self.humans[0][0]
            self.human_joint_indices = {self.client.getJointInfo(body, j)[1].decode(): j
                                        for j in range(self.client.getNumJoints(body))}
            hl = self._links(body)
            self.human_keypoint_links = [hl[link] for _, link in HUMAN.link_of]
            worn = dict(HUMAN.clothing)
            self.human_parts = [worn.get(name, "skin") for name, _ in sorted(hl.items(), key=lambda kv: kv[1])]

        self.distractors = self._build_distractors()  # (body, height) per pool object
        self.active_distractors: list[int] = []
        self.mounts = self._build_mounts()  # (body, height) per build
        self.mount: int | None = None  # the body under the robot now
        self.floor_z = 0.0  # where people and objects stand: the base's floor, or below its pedestal
        self.light = self.default_look().light
        self.shadows = False
        self.apply_look(self.default_look())

    # --- construction -------------------------------------------------------------------------
    def _choose_renderer(self, wanted: str) -> str:
        if wanted in ("auto", "egl") and _load_egl(self.client):
            return "egl"
        if wanted == "egl":
            from ropose.errors import RoposeError

            raise RoposeError("sim.renderer is 'egl' but pybullet's EGL plugin did not load on this machine")
        return "tiny"

    def _links(self, body: int) -> dict[str, int]:
        out = {self.client.getBodyInfo(body)[0].decode(): -1}
        for j in range(self.client.getNumJoints(body)):
            out[self.client.getJointInfo(body, j)[12].decode()] = j
        return out

    def _visuals(self, body: int) -> list[tuple[int, int, RGBA]]:
        """(link, its shape index, the URDF's colour) of every visual shape of ``body``."""
        out: list[tuple[int, int, RGBA]] = []
        for shape in self.client.getVisualShapeData(body):
            link = shape[1]
            index = sum(1 for other, _, _ in out if other == link)
            out.append((link, index, tuple(float(c) for c in shape[7])))  # type: ignore[arg-type]
        return out

    def _moving_links(self, body: int) -> list[int]:
        moving: list[int] = []
        for j in range(self.client.getNumJoints(body)):  # parents come before children
            info = self.client.getJointInfo(body, j)
            if info[2] == pb.JOINT_REVOLUTE or info[16] in moving:
                moving.append(j)
        return moving

    def _human_builds(self) -> list[tuple[float, float]]:
        """pybullet sizes a body only at load time: keep a few builds per humanoid slot, (scale, girth) for
        3 heights x 3 girths (fewer where an interval is a single value)."""
        cfg = self.config.humans
        heights = sorted({float(h) for h in np.linspace(*cfg.height, 3)})
        girths = sorted({float(g) for g in np.linspace(*cfg.girth, 3)})
        return [(h / HUMAN.nominal_height, g) for g in girths for h in heights]

    def _build_distractors(self) -> list[tuple[int, float]]:
        """The pool: boxes and cylinders of sizes from `distractors.size`, drawn once from the seed, parked."""
        cfg = self.config.distractors
        if cfg.count[1] == 0:
            return []
        rng = np.random.default_rng([self.config.seed, 104729])  # the pool's own stream: no frame draws change
        out = []
        for i in range(cfg.pool):
            w, d, h = rng.uniform(*cfg.size, 3)
            out.append((self._solid(i % 3 == 2, float(w), float(d), float(h)), float(h)))  # every third a cylinder
        return out

    def _build_mounts(self) -> list[tuple[int, float]]:
        """Pedestals from `mounts`' ranges, drawn once from the seed (their own stream), parked."""
        cfg = self.config.mounts
        if cfg.probability == 0:
            return []
        rng = np.random.default_rng([self.config.seed, 130363])
        out = []
        for i in range(cfg.builds):
            h, w = float(rng.uniform(*cfg.height)), float(rng.uniform(*cfg.width))
            out.append((self._solid(i % 2 == 1, w, w, h), h))
        return out

    def _solid(self, cylinder: bool, width: float, depth: float, height: float) -> int:
        """A massless box (width x depth x height, m) or cylinder (diameter width), parked."""
        if cylinder:
            shape = self.client.createVisualShape(pb.GEOM_CYLINDER, radius=width / 2, length=height)
            collision = self.client.createCollisionShape(pb.GEOM_CYLINDER, radius=width / 2, height=height)
        else:
            half = [width / 2, depth / 2, height / 2]
            shape = self.client.createVisualShape(pb.GEOM_BOX, halfExtents=half)
            collision = self.client.createCollisionShape(pb.GEOM_BOX, halfExtents=half)
        body = self.client.createMultiBody(baseMass=0, baseCollisionShapeIndex=collision,
                                           baseVisualShapeIndex=shape, basePosition=PARKED)
        self.park(body)
        return body

    def _load_humans(self) -> list[int]:
        bodies = []
        hair, face = self.config.appearance.hair > 0, self.config.appearance.face
        for scale, girth in self.human_builds:
            with _quiet_stdout():
                b = self.client.loadURDF(str(human_urdf(girth=girth, hair=hair, face=face)), PARKED, useFixedBase=True,
                                         globalScaling=scale)
            self.park(b)
            bodies.append(b)
        return bodies

    # --- state ----------------------------------------------------------------------------------
    def set_robot(self, q: F64) -> None:
        for j, angle in zip(self.robot_joints, q, strict=True):
            self.client.resetJointState(self.robot, j, float(angle))

    def default_look(self) -> Look:
        a = self.config.appearance
        human = (a.human_rgba,) * len(self.human_parts)
        return Look(robot_rgba=(a.robot_rgba,) * len(self.robot_links), human_rgba=(human,) * len(self.humans),
                    light=Light(a.light_direction, a.light_ambient_default, a.light_diffuse_default,
                                a.light_specular_default))

    def apply_look(self, look: Look) -> None:
        texture = -1 if look.robot_texture is None else self.textures[look.robot_texture]
        if look.robot_materials is not None:
            for (link, index, _), rgba in zip(self.robot_visuals, look.robot_materials, strict=True):
                self.client.changeVisualShape(self.robot, link, shapeIndex=index, rgbaColor=list(rgba),
                                              textureUniqueId=-1)
        else:
            for link, rgba in zip(self.robot_links, look.robot_rgba, strict=True):
                self.client.changeVisualShape(self.robot, link, rgbaColor=list(rgba), textureUniqueId=texture)
        for bodies, colours in zip(self.humans, look.human_rgba, strict=False):
            for body in bodies:
                for link, rgba in zip(range(-1, self.client.getNumJoints(body)), colours, strict=True):
                    self.client.changeVisualShape(body, link, rgbaColor=list(rgba))
        self.light = look.light
        self.shadows = look.shadows

    def human_body(self, slot: int, scale_index: int) -> int:
        return self.humans[slot][scale_index]

    def set_humans(self, states: list[HumanState]) -> list[int]:
        """Pose the first len(states) humanoid slots, park everything else; return the bodies used."""
        used = []
        for slot, bodies in enumerate(self.humans):
            for si, body in enumerate(bodies):
                state = states[slot] if slot < len(states) else None
                if state is None or state.scale_index != si:
                    self.park(body)
                    continue
                self.pose_human(body, state)
                used.append(body)
        self.active_humans = used
        return used

    def set_mount(self, state: MountState | None) -> None:
        """The pedestal under the robot (its top 1 mm under the base), or none; the floor follows."""
        for body, _ in self.mounts:
            self.park(body)
        self.mount, self.floor_z = None, 0.0
        if state is None:
            return
        body, height = self.mounts[state.index]
        quat = self.client.getQuaternionFromEuler([0.0, 0.0, state.yaw])
        self.client.resetBasePositionAndOrientation(body, (0.0, 0.0, -height / 2 - 0.001), quat)
        self.client.changeVisualShape(body, -1, rgbaColor=list(state.rgba))
        self.mount, self.floor_z = body, -height - 0.001

    @property
    def occluders(self) -> list[int]:
        """Bodies in the frame that hide instances and are none: the distractors and the pedestal."""
        return self.active_distractors + ([] if self.mount is None else [self.mount])

    def set_distractors(self, states: tuple[DistractorState, ...]) -> None:
        """Pose the planned distractors, park the rest."""
        used = {s.index: s for s in states}
        self.active_distractors = []
        for i, (body, _) in enumerate(self.distractors):
            state = used.get(i)
            if state is None:
                self.park(body)
                continue
            quat = self.client.getQuaternionFromEuler([0.0, 0.0, state.yaw])
            x, y, z = state.position
            self.client.resetBasePositionAndOrientation(body, (x, y, z + self.floor_z), quat)
            self.client.changeVisualShape(body, -1, rgbaColor=list(state.rgba))
            self.active_distractors.append(body)

    def park(self, body: int) -> None:
        """Move an unused humanoid out of sight, apart from the others (measured: 36 bodies parked on one spot
        made every self-collision check of the arm cost 7 ms, the broadphase pairing them all)."""
        self.client.resetBasePositionAndOrientation(body, (PARKED[0], PARKED[1], PARKED[2] - PARK_SPACING * body),
                                                    (0, 0, 0, 1))

    def pose_human(self, body: int, state: HumanState) -> None:
        self.client.resetBasePositionAndOrientation(body, state.position, state.orientation)
        for j, quat in state.spherical.items():
            self.client.resetJointStateMultiDof(body, j, targetValue=list(quat))
        for j, angle in state.revolute.items():
            self.client.resetJointState(body, j, angle)

    def link_frames(self, body: int, links: list[int]) -> F64:
        """World positions of link frames (the URDF frames, not the centres of mass)."""
        out = np.empty((len(links), 3))
        for i, link in enumerate(links):
            if link == -1:
                out[i] = self.client.getBasePositionAndOrientation(body)[0]
            else:
                out[i] = self.client.getLinkState(body, link, computeForwardKinematics=True)[4]
        return out

    def robot_keypoints(self) -> F64:
        return self.link_frames(self.robot, self.robot_keypoint_links)

    def human_keypoints(self, body: int) -> F64:
        return self.link_frames(body, self.human_keypoint_links)

    def body_min_z(self, body: int, links: list[int] | None = None) -> float:
        ids = range(-1, self.client.getNumJoints(body)) if links is None else links
        return min(self.client.getAABB(body, link)[0][2] for link in ids)

    # --- checks -----------------------------------------------------------------------------------
    def robot_in_collision(self) -> bool:
        """Self-collision, or a moving link below the floor."""
        if self.body_min_z(self.robot, self.moving_links) < self.config.floor_clearance_m:
            return True
        if not self.config.self_collision:
            return False
        self.client.performCollisionDetection()
        return len(self.client.getContactPoints(self.robot, self.robot)) > 0

    def bodies_touch(self, a: int, b: int, margin: float) -> bool:
        return len(self.client.getClosestPoints(a, b, distance=margin)) > 0

    # --- rendering --------------------------------------------------------------------------------
    def render(self, world_from_camera: F64, k: CameraIntrinsics) -> Render:
        near, far = self.config.camera.near, self.config.camera.far
        renderer = pb.ER_BULLET_HARDWARE_OPENGL if self.renderer == "egl" else pb.ER_TINY_RENDERER
        _, _, rgba, depth, seg = self.client.getCameraImage(
            k.width,
            k.height,
            viewMatrix=view_matrix(world_from_camera),
            projectionMatrix=projection_matrix(k, near, far, self.renderer),
            renderer=renderer,
            **self._light_args(),
            shadow=int(self.shadows),  # always said: TinyRenderer keeps the last call's setting
        )
        rgb = cv2.cvtColor(np.asarray(rgba, dtype=np.uint8).reshape(k.height, k.width, 4), cv2.COLOR_RGBA2RGB)
        body = np.asarray(seg, dtype=np.int32).reshape(k.height, k.width)
        d = np.asarray(depth, dtype=np.float32).reshape(k.height, k.width)
        z = far * near / (far - (far - near) * d)
        return Render(rgb=rgb, body=body, depth=z.astype(np.float32))

    def _light_args(self) -> dict[str, object]:
        return {"lightDirection": list(self.light.direction), "lightAmbientCoeff": self.light.ambient,
                "lightDiffuseCoeff": self.light.diffuse, "lightSpecularCoeff": self.light.specular}

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.disconnect()
