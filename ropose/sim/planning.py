"""What each frame shows, decided before anything is rendered: joints, humans, cameras.

Planning is cheap (collision checks, no rendering) and runs in one process, so the plan of a
split depends only on the seed: any number of render workers gives identical labels.
Every random split frame has its own random stream, seeded by (seed, split, index); a sequence
draws from one stream in order, so a longer sequence starts with the frames of a shorter one.
"""

from __future__ import annotations

import itertools
import math
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from ropose.errors import RoposeError
from ropose.geometry import (
    F64,
    invert_transform,
    look_at_rotation,
    make_transform,
    project_points,
    random_unit_vector,
    spherical_to_cartesian,
    transform_points,
)
from ropose.sim.config import Appearance
from ropose.sim.motions import BodyPose, clip_pose, load_clip, sample_pose
from ropose.sim.robots import HUMAN
from ropose.sim.scene import RGBA, DistractorState, HumanState, Light, Look, MountState, Scene
from ropose.sim.textures import random_rgb

# Max joint angle (rad) of each humanoid joint in a random pose, before humans.pose_scale.
HUMAN_SPHERICAL_LIMITS = {
    "chest": 0.35,
    "neck": 0.4,
    "right_shoulder": 1.4,
    "left_shoulder": 1.4,
    "right_hip": 0.5,
    "left_hip": 0.5,
    "right_ankle": 0.2,
    "left_ankle": 0.2,
}
HUMAN_REVOLUTE_RANGES = {"right_elbow": (0.0, 2.0), "left_elbow": (0.0, 2.0), "right_knee": (-1.3, 0.0),
                         "left_knee": (-1.3, 0.0)}
_Y_UP_TO_Z_UP = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))  # +90 deg about x
_MAX_CONFIG_TRIES = 500


@dataclass(frozen=True)
class FramePlan:
    index: int
    joints: tuple[float, ...]
    humans: tuple[HumanState, ...]
    cameras: tuple[F64, ...]  # world_from_camera per camera
    look: Look
    sequence: str | None = None
    timestamp: float | None = None
    redundant: bool = False
    distractors: tuple[DistractorState, ...] = ()
    mount: MountState | None = None


def stream(seed: int, name: str, index: int) -> np.random.Generator:
    """An independent random stream for (seed, name, index)."""
    return np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(name.encode()), index]))


def sample_joints(scene: Scene, rng: np.random.Generator, near: F64 | None = None, radius: float = 0.0) -> F64:
    """Uniform joint angles within the limits (and within ``radius`` of ``near`` if given),
    rejecting self-collision and the floor."""
    lo, hi = scene.joint_limits[:, 0], scene.joint_limits[:, 1]
    if near is not None:
        lo, hi = np.maximum(lo, near - radius), np.minimum(hi, near + radius)
    for _ in range(_MAX_CONFIG_TRIES):
        q = rng.uniform(lo, hi)
        scene.set_robot(q)
        if not scene.robot_in_collision():
            return q
    raise RoposeError(f"no collision-free joint configuration in {_MAX_CONFIG_TRIES} tries (check floor_clearance_m)")


def _random_pose(rng: np.random.Generator, scale: float) -> BodyPose:
    """Independent random joint angles within HUMAN_*_LIMITS x ``scale``, the root upright."""
    spherical = {}
    for name, limit in HUMAN_SPHERICAL_LIMITS.items():
        axis = random_unit_vector(rng)
        angle = rng.uniform(0, limit * scale)
        s = math.sin(angle / 2)
        spherical[name] = (float(axis[0] * s), float(axis[1] * s), float(axis[2] * s), math.cos(angle / 2))
    revolute = {n: float(rng.uniform(lo * scale, hi * scale)) for n, (lo, hi) in HUMAN_REVOLUTE_RANGES.items()}
    return BodyPose((0.0, 0.0, 0.0, 1.0), spherical, revolute)


def _human_pose(scene: Scene, rng: np.random.Generator) -> BodyPose:
    cfg = scene.config.humans
    if cfg.motions and rng.random() >= cfg.random_pose:
        return sample_pose(rng, cfg.motions, cfg.pose_noise)
    return _random_pose(rng, cfg.pose_scale)


def _quat_mul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def human_state(scene: Scene, pose: BodyPose, xy: tuple[float, float], yaw: float, build: int) -> HumanState:
    """``pose`` turned by ``yaw`` about the vertical, its root above ``xy`` (`stand_on_floor` sets the height)."""
    names = scene.human_joint_indices
    yaw_q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    orientation = _quat_mul(_quat_mul(yaw_q, _Y_UP_TO_Z_UP), pose.root)
    spherical = {names[n]: q for n, q in pose.spherical.items()}
    revolute = {names[n]: a for n, a in pose.revolute.items()}
    return HumanState((xy[0], xy[1], 0.0), orientation, build, spherical, revolute)


def stand_on_floor(scene: Scene, body: int, state: HumanState) -> HumanState:
    """``state`` lifted (or lowered) so that the posed ``body``'s lowest point touches the floor."""
    scene.pose_human(body, state)
    x, y, z = state.position
    z -= scene.body_min_z(body)
    if scene.floor_z:  # below the robot's pedestal
        z += scene.floor_z
    state = replace(state, position=(x, y, z))
    scene.pose_human(body, state)
    return state


def place_humans(scene: Scene, rng: np.random.Generator) -> tuple[HumanState, ...]:
    """People standing on the floor around the robot, touching neither it nor each other."""
    cfg = scene.config.humans
    wanted = int(rng.integers(cfg.count[0], cfg.count[1] + 1)) if scene.humans else 0
    placed: list[HumanState] = []
    bodies: list[int] = []
    for slot in range(min(wanted, len(scene.humans))):
        for _ in range(cfg.max_tries):
            dist, az, yaw = rng.uniform(*cfg.distance), rng.uniform(0, 2 * math.pi), rng.uniform(0, 2 * math.pi)
            build = int(rng.integers(len(scene.human_builds)))
            pose = _human_pose(scene, rng)
            body = scene.human_body(slot, build)
            state = stand_on_floor(scene, body, human_state(scene, pose, (dist * math.cos(az), dist * math.sin(az)),
                                                            yaw, build))
            on_mount = scene.mount is not None and scene.bodies_touch(scene.mount, body, 0.02)
            if on_mount or scene.bodies_touch(scene.robot, body, 0.05) or any(scene.bodies_touch(b, body, 0.02)
                                                                              for b in bodies):
                scene.park(body)
                continue
            placed.append(state)
            bodies.append(body)
            break
    scene.set_humans(list(placed))
    return tuple(placed)


def place_mount(scene: Scene, rng: np.random.Generator) -> MountState | None:
    """The pedestal under the robot, if the frame (the sequence) has one; drawn from its own stream."""
    cfg = scene.config.mounts
    state = None
    if scene.mounts and rng.random() < cfg.probability:
        state = MountState(int(rng.integers(len(scene.mounts))), float(rng.uniform(0, 2 * math.pi)),
                           _rgba(np.array(random_rgb(rng, scene.config.appearance.excluded_hue_deg)) * 0.8))
    scene.set_mount(state)
    return state


def place_distractors(scene: Scene, rng: np.random.Generator) -> tuple[DistractorState, ...]:
    """Objects of the scene's pool standing on the floor, touching neither the robot nor a person; drawn from
    their own stream (``rng``), so the frame's other draws are the same with and without them."""
    cfg = scene.config.distractors
    scene.set_distractors(())
    if not scene.distractors:
        return ()
    wanted = int(rng.integers(cfg.count[0], cfg.count[1] + 1))
    order = rng.permutation(len(scene.distractors))[:wanted]
    placed: list[DistractorState] = []
    for index in order.tolist():
        body, height = scene.distractors[index]
        for _ in range(cfg.max_tries):
            dist, az = rng.uniform(*cfg.distance), rng.uniform(0, 2 * math.pi)
            state = DistractorState(index, (dist * math.cos(az), dist * math.sin(az), height / 2),
                                    float(rng.uniform(0, 2 * math.pi)),
                                    _rgba(np.array(random_rgb(rng, scene.config.appearance.excluded_hue_deg))))
            scene.set_distractors((*placed, state))
            others = [scene.robot, *scene.active_humans, *(scene.distractors[p.index][0] for p in placed),
                      *([] if scene.mount is None else [scene.mount])]
            if not any(scene.bodies_touch(body, b, 0.05) for b in others):
                placed.append(state)
                break
        scene.set_distractors(tuple(placed))
    return tuple(placed)


def joints_in_view(world_from_camera: F64, points_world: F64, scene: Scene) -> int:
    k = scene.config.intrinsics
    cam = transform_points(invert_transform(world_from_camera), points_world)
    uv = project_points(cam, k.matrix())
    inside = (cam[:, 2] > scene.config.camera.near) & (uv[:, 0] >= 0) & (uv[:, 0] < k.width)
    inside &= (uv[:, 1] >= 0) & (uv[:, 1] < k.height)
    return int(inside.sum())


def sample_camera(scene: Scene, rng: np.random.Generator, robot_points: F64) -> F64:
    """A camera pose on the sphere around the base that sees enough of the robot's joints."""
    c = scene.config.camera
    for _ in range(c.max_tries):
        eye = spherical_to_cartesian(rng.uniform(*c.radius), rng.uniform(*c.polar), rng.uniform(*c.azimuth))
        target = np.array([0.0, 0.0, c.lookat_height]) + rng.uniform(-c.lookat_offset, c.lookat_offset, 3)
        up = random_unit_vector(rng) if c.random_roll else np.array([0.0, 0.0, 1.0])
        try:
            pose = make_transform(look_at_rotation(eye, target, up), eye)
        except ValueError:
            continue
        if joints_in_view(pose, robot_points, scene) >= c.min_joints_in_view:
            return pose
    raise RoposeError(
        f"no camera in {c.max_tries} tries sees {c.min_joints_in_view} robot joints: "
        "loosen sim.camera.lookat_offset, sim.camera.radius or sim.camera.min_joints_in_view"
    )


def sample_look(scene: Scene, rng: np.random.Generator, hair_rng: np.random.Generator | None = None) -> Look:
    """Colours, texture and light of a frame; drawn last, so they never change the geometry's draws. The hair
    colours come from ``hair_rng`` (their own stream), so turning hair on leaves every other draw as it was."""
    a = scene.config.appearance
    look = scene.default_look()
    if rng.random() < a.random_colors:
        base = random_rgb(rng, a.excluded_hue_deg)
        # links of one arm share a paint with small variations, as real arms do; only the brightness
        # varies, since jittering channels separately can turn a dull colour green
        robot = tuple(_rgba(np.clip(np.array(base) * rng.uniform(0.85, 1.15), 0, 1)) for _ in scene.robot_links)
        humans = tuple((_rgba(random_rgb(rng, a.excluded_hue_deg)),) * len(scene.human_parts) for _ in scene.humans)
        look = replace(look, robot_rgba=robot, human_rgba=humans)
    if scene.textures and rng.random() < a.texture_probability:
        look = replace(look, robot_texture=int(rng.integers(len(scene.textures))),
                       robot_rgba=((1.0, 1.0, 1.0, 1.0),) * len(scene.robot_links))
    if a.random_light:
        d = random_unit_vector(rng)
        d[2] = abs(d[2])  # light from above the floor
        look = replace(look, light=Light(direction=(float(d[0]), float(d[1]), float(d[2])),
                                         ambient=float(rng.uniform(*a.light_ambient)),
                                         diffuse=float(rng.uniform(*a.light_diffuse)),
                                         specular=float(rng.uniform(*a.light_specular))))
    # drawn after everything else, so dressing the humans leaves the robots' colours and the light as they were
    hairs = [_hair(a, hair_rng) if hair_rng is not None and "hair" in scene.human_parts else None
             for _ in look.human_rgba]
    dressed = tuple(_clothes(scene.human_parts, a, rng, hair) if rng.random() < a.human_clothes else colours
                    for colours, hair in zip(look.human_rgba, hairs, strict=True))
    look = replace(look, human_rgba=dressed)
    # last of all, and only where asked for, so that without it every earlier draw stays as it was
    if a.mesh_materials > 0 and rng.random() < a.mesh_materials:
        j = a.material_jitter
        materials = tuple(_rgba(np.clip(np.array(rgba[:3]) * rng.uniform(1 - j, 1 + j), 0, 1))
                          for _, _, rgba in scene.robot_visuals)
        look = replace(look, robot_texture=None, robot_materials=materials)
    if a.shadows > 0 and rng.random() < a.shadows:
        look = replace(look, shadows=True)
    return look


def _hair(a: Appearance, rng: np.random.Generator) -> np.ndarray | None:
    """One human's hair colour, or None (bald: the hair shape takes the skin's colour)."""
    if rng.random() >= a.hair:
        return None
    return np.array(a.hair_rgb[int(rng.integers(len(a.hair_rgb)))]) * rng.uniform(0.85, 1.15)


def _clothes(parts: list[str], a: Appearance, rng: np.random.Generator, hair: np.ndarray | None = None
             ) -> tuple[RGBA, ...]:
    """One worker's colours per link: a skin tone, a shirt, darker trousers, dark shoes, hair (or none), eyes."""
    skin = np.array(a.skin_rgb[int(rng.integers(len(a.skin_rgb)))]) * rng.uniform(0.9, 1.1)
    shirt = np.array(random_rgb(rng, a.excluded_hue_deg))
    colours = {"skin": skin, "shirt": shirt, "trousers": np.array(random_rgb(rng, a.excluded_hue_deg)) *
               rng.uniform(0.3, 0.8), "shoe": np.array(random_rgb(rng, a.excluded_hue_deg)) * rng.uniform(0.15, 0.4)}
    colours["sleeve"] = shirt if rng.random() < a.long_sleeves else skin
    colours["hair"] = skin if hair is None else hair
    colours["eyes"] = np.array(a.eye_rgb)
    return tuple(_rgba(np.clip(colours[p], 0, 1)) for p in parts)


def _rgba(rgb: tuple[float, float, float] | np.ndarray) -> tuple[float, float, float, float]:
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)


def plan_random_frame(scene: Scene, split: str, index: int) -> FramePlan:
    rng = stream(scene.config.seed, split, index)
    q = sample_joints(scene, rng)
    mount = place_mount(scene, stream(scene.config.seed, f"{split}/mount", index))
    humans = place_humans(scene, rng)
    scene.set_robot(q)
    distractors = place_distractors(scene, stream(scene.config.seed, f"{split}/distractors", index))
    points = scene.robot_keypoints()
    cameras = tuple(sample_camera(scene, rng, points) for _ in range(scene.config.cameras_per_scene))
    return FramePlan(index=index, joints=tuple(q.tolist()), humans=humans, cameras=cameras,
                     look=sample_look(scene, rng, stream(scene.config.seed, f"{split}/hair", index)),
                     distractors=distractors, mount=mount)


def plan_random_split(scene: Scene, split: str, frames: int) -> list[FramePlan]:
    return [plan_random_frame(scene, split, i) for i in range(frames)]


def _segment(scene: Scene, q0: F64, q1: F64, n: int) -> list[F64] | None:
    """Smooth (smoothstep) path q0 -> q1 in n steps, or None if any step collides."""
    path = []
    for t in np.arange(1, n + 1) / n:
        s = t * t * (3 - 2 * t)
        q = q0 + s * (q1 - q0)
        scene.set_robot(q)
        if scene.robot_in_collision() or any(scene.bodies_touch(scene.robot, b, 0.0) for b in scene.active_humans):
            return None
        path.append(q)
    return path


def _trajectory(scene: Scene, rng: np.random.Generator, q0: F64) -> Iterator[F64]:
    """Endless joint trajectory: smooth moves between random waypoints, with pauses at them."""
    s = scene.config.sequences
    q = q0
    yield q
    while True:
        for _ in range(_MAX_CONFIG_TRIES):
            target = sample_joints(scene, rng, near=q, radius=s.waypoint_range)
            n = int(rng.integers(s.segment_frames[0], s.segment_frames[1] + 1))
            # smoothstep's peak speed is 1.5x the mean: keep every step under max_joint_step
            n = max(n, math.ceil(1.5 * float(np.abs(target - q).max()) / s.max_joint_step))
            path = _segment(scene, q, target, n)
            if path is not None:
                break
        else:
            raise RoposeError("no collision-free trajectory segment found")
        yield from path
        q = target
        for _ in range(int(rng.integers(s.dwell_frames[0], s.dwell_frames[1] + 1))):
            yield q


@dataclass(frozen=True)
class Walk:
    """A person walking a straight line past the robot: the `walk` clip played at its own pace."""

    slot: int
    build: int
    start_frame: int  # of the clip
    closest: tuple[float, float]  # the point of the line nearest the base, m
    heading: tuple[float, float]  # unit direction of travel
    speed: float  # m/s
    passing: float  # s into the sequence at which they pass the closest point


def plan_walks(scene: Scene, rng: np.random.Generator, first_slot: int) -> list[Walk]:
    """The walkers of one sequence, in the human slots from ``first_slot`` on."""
    cfg = scene.config.sequences
    wanted = int(rng.integers(cfg.walkers[0], cfg.walkers[1] + 1))
    clip = load_clip("walk")
    along, _ = clip.ground_speed()  # the clip walks along its +x
    duration = cfg.frames / cfg.fps
    walks = []
    for slot in range(first_slot, min(first_slot + wanted, len(scene.humans))):
        build = int(rng.integers(len(scene.human_builds)))
        height = scene.human_builds[build][0] * HUMAN.nominal_height
        az, dist = rng.uniform(0, 2 * math.pi), rng.uniform(*cfg.walk_distance)
        turn = 1.0 if rng.random() < 0.5 else -1.0  # either way round the base
        heading = (-math.sin(az) * turn, math.cos(az) * turn)  # tangent to the circle at the closest point
        walks.append(Walk(slot, build, int(rng.integers(clip.frames)), (dist * math.cos(az), dist * math.sin(az)),
                          heading, along * height, float(rng.uniform(0.2, 0.8)) * duration))
    return walks


def walk_state(scene: Scene, walk: Walk, t: float) -> HumanState:
    """Where ``walk`` is at ``t`` s, in step: the clip's frame advances with the distance walked."""
    clip = load_clip("walk")
    frame = walk.start_frame + round(t / clip.frame_time)
    pose = clip_pose(clip, frame)  # the clip's own root turn kept: the hips' sway of the gait
    s = walk.speed * (t - walk.passing)
    xy = (walk.closest[0] + walk.heading[0] * s, walk.closest[1] + walk.heading[1] * s)
    state = human_state(scene, pose, xy, math.atan2(walk.heading[1], walk.heading[0]), walk.build)
    return stand_on_floor(scene, scene.human_body(walk.slot, walk.build), state)


def plan_sequence(scene: Scene, k: int) -> list[FramePlan]:
    """Split seq_k: static camera(s) and standing people, people walking past, the arm moving along a
    random trajectory."""
    name = f"seq_{k}"
    cfg = scene.config.sequences
    rng = stream(scene.config.seed, "seq", k)
    q0 = sample_joints(scene, rng)
    mount = place_mount(scene, stream(scene.config.seed, "seq/mount", k))  # one pedestal for the whole sequence
    humans = place_humans(scene, rng)
    scene.set_robot(q0)
    cameras = tuple(sample_camera(scene, rng, scene.robot_keypoints()) for _ in range(scene.config.cameras_per_scene))
    # one look for the whole sequence: a robot does not repaint itself
    look = sample_look(scene, rng, stream(scene.config.seed, "seq/hair", k))
    joints = list(itertools.islice(_trajectory(scene, rng, q0), cfg.frames))
    walks = plan_walks(scene, rng, len(humans))  # drawn after the arm's path: walkers leave it as it was
    plans: list[FramePlan] = []
    previous: F64 | None = None
    for i, q in enumerate(joints):
        scene.set_robot(q)
        rounded = np.round(scene.robot_keypoints(), 3)
        redundant = previous is not None and bool(np.array_equal(rounded, previous))
        previous = rounded
        people = humans + tuple(walk_state(scene, w, i / cfg.fps) for w in walks)
        plans.append(FramePlan(i, tuple(q.tolist()), people, cameras, look, name, i / cfg.fps, redundant,
                               mount=mount))
    scene.set_humans(list(humans))
    return plans
