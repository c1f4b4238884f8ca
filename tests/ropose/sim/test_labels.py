"""The simulator's labels, checked against independent references on really rendered (small) frames.

Every frame is generated with ``generate()`` into a temporary folder and read back with
``open_split``, so what is checked is what lands on disk:

* 2D labels are the pinhole projection (cv2.projectPoints) of the camera-frame labels, and the
  camera-frame labels are inv(camera_pose) applied to the world labels;
* the robot's world keypoints are the URDF link frames, from a forward kinematics written here
  from the URDF XML (not pybullet's centres of mass), and agree with the manufacturer's DH;
* visible keypoints lie on their instance's pixels in the mask, and the boxes are the mask's;
* persons carry the 15 humanoid keypoints; a 1280x720 camera works too.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb
import pytest
from pybullet_utils.bullet_client import BulletClient

from ropose.dataset.reader import Frame, open_split
from ropose.geometry import look_at_rotation, make_transform
from ropose.sim.config import CameraSampling, HumanSampling, SequenceSampling, SimConfig
from ropose.sim.recorder import generate
from ropose.sim.robots import ROBOTS, resolved_urdf
from ropose.sim.scene import Scene
from ropose.skeleton import ARM_7, HUMANOID_15, UR_KEYPOINT_LINKS
from ropose.structures import CameraIntrinsics, Category, InstanceLabel, Visibility

SMALL = CameraIntrinsics(width=160, height=120, fx=131.25, fy=131.25, cx=79.5, cy=59.5)
HD = CameraIntrinsics(width=1280, height=720, fx=920.0, fy=920.0, cx=639.5, cy=359.5)
ROBOT_ID = 1
NEAR_PX = 3  # a visible keypoint has a pixel of its own instance within this many pixels


def _config(intrinsics: CameraIntrinsics, frames: int, humans: tuple[int, int], seed: int) -> SimConfig:
    return SimConfig(
        seed=seed,
        intrinsics=intrinsics,
        renderer="tiny",
        workers=1,
        splits={"t": frames},
        sequences=SequenceSampling(count=0),
        humans=HumanSampling(count=humans),
    )


def _generate(out: Path, config: SimConfig) -> list[Frame]:
    generate(config, out)
    reader = open_split(out / "t")
    assert reader.metadata.cameras == {"cam0": config.intrinsics}
    frames = list(reader)
    assert len(frames) == config.splits["t"] * config.cameras_per_scene
    return frames


@pytest.fixture(scope="module")
def robot_frames(tmp_path_factory: pytest.TempPathFactory) -> list[Frame]:
    """Six 160x120 frames of the UR10 alone."""
    return _generate(tmp_path_factory.mktemp("robot"), _config(SMALL, 6, (0, 0), seed=3))


@pytest.fixture(scope="module")
def human_frames(tmp_path_factory: pytest.TempPathFactory) -> list[Frame]:
    """Five 160x120 frames of the UR10 with one humanoid each."""
    return _generate(tmp_path_factory.mktemp("humans"), _config(SMALL, 5, (1, 1), seed=11))


@pytest.fixture(scope="module")
def hd_frames(tmp_path_factory: pytest.TempPathFactory) -> list[Frame]:
    """One 1280x720 frame."""
    return _generate(tmp_path_factory.mktemp("hd"), _config(HD, 1, (0, 0), seed=5))


def _robot(frame: Frame) -> InstanceLabel:
    robots = frame.label.instances_of(Category.ROBOT)
    assert len(robots) == 1
    assert robots[0].instance_id == ROBOT_ID
    return robots[0]


def _cv2_project(points_cam: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    uv, _ = cv2.projectPoints(points_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), intrinsics.matrix(), None)
    return uv.reshape(-1, 2)


def _assert_projection_consistent(frame: Frame) -> int:
    """2D = projection of camera-frame 3D; camera-frame = inv(camera_pose) world. Returns keypoints checked."""
    camera_from_world = np.linalg.inv(frame.label.camera_pose.matrix())
    checked = 0
    for inst in frame.label.instances:
        world, cam = inst.joints_world(), inst.joints_camera()
        assert world.shape == cam.shape == (len(inst.keypoints), 3)
        expected_cam = world @ camera_from_world[:3, :3].T + camera_from_world[:3, 3]
        np.testing.assert_allclose(cam, expected_cam, rtol=0, atol=1e-9)
        in_front = cam[:, 2] > 1e-6  # behind the camera the projection means nothing; those are OUTSIDE
        np.testing.assert_allclose(
            inst.uv()[in_front],
            _cv2_project(cam[in_front], frame.intrinsics),
            rtol=0,
            atol=1e-6,
            err_msg=f"frame {frame.label.frame} instance {inst.instance_id}",
        )
        for kp, z in zip(inst.keypoints, cam[:, 2], strict=True):
            if z <= 0:
                assert kp.visibility == Visibility.OUTSIDE
        checked += int(in_front.sum())
    return checked


def _has_pixel_near(mask: np.ndarray, value: int, u: float, v: float, radius: int = NEAR_PX) -> bool:
    r, c = round(v), round(u)
    h, w = mask.shape
    window = mask[max(r - radius, 0) : min(r + radius + 1, h), max(c - radius, 0) : min(c + radius + 1, w)]
    return bool((window == value).any())


def _inside(kp_u: float, kp_v: float, intrinsics: CameraIntrinsics) -> bool:
    return 0 <= kp_u < intrinsics.width and 0 <= kp_v < intrinsics.height


def _check_keypoints_on_mask(frame: Frame, inst: InstanceLabel, mask: np.ndarray) -> int:
    """Visible keypoints sit on the instance's pixels; occluded ones are inside the image. Returns #visible."""
    visible = 0
    for kp in inst.keypoints:
        where = f"frame {frame.label.frame} instance {inst.instance_id} keypoint {kp.name} at ({kp.u:.2f}, {kp.v:.2f})"
        if kp.visibility == Visibility.VISIBLE:
            assert _inside(kp.u, kp.v, frame.intrinsics), where
            assert _has_pixel_near(mask, inst.instance_id, kp.u, kp.v), f"{where}: no instance pixel within {NEAR_PX}px"
            visible += 1
        elif kp.visibility == Visibility.OCCLUDED:
            assert _inside(kp.u, kp.v, frame.intrinsics), where
            assert kp.camera is not None and kp.camera[2] > 0, where
        else:
            in_front = kp.camera is not None and kp.camera[2] > CameraSampling().near
            assert not (in_front and _inside(kp.u, kp.v, frame.intrinsics)), where
    return visible


# --- 1. 2D labels are the projection of the 3D labels ---------------------------------------------
def test_2d_labels_are_the_projection_of_camera_frame_labels(
    robot_frames: list[Frame], human_frames: list[Frame]
) -> None:
    checked = sum(_assert_projection_consistent(f) for f in robot_frames + human_frames)
    assert checked >= 6 * 7 + 5 * 7  # every robot keypoint of every frame at least (cameras look at the robot)


# --- 2. 3D labels are the URDF link frames --------------------------------------------------------
def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF rpy: fixed-axis x, then y, then z, i.e. R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' formula."""
    a = axis / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * (k @ k)


def _floats(text: str | None, default: str = "0 0 0") -> np.ndarray:
    return np.array([float(x) for x in (text or default).split()])


class UrdfChain:
    """Forward kinematics straight from the URDF XML: origin xyz/rpy of each joint, rotation about its axis."""

    def __init__(self, urdf: Path) -> None:
        root = ET.parse(urdf).getroot()
        links = {link.get("name") for link in root.findall("link")}
        self.joints: dict[str, dict] = {}  # child link -> joint
        for joint in root.findall("joint"):
            origin = joint.find("origin")
            axis = joint.find("axis")
            child = joint.find("child").get("link")  # type: ignore[union-attr]
            self.joints[child] = {
                "name": joint.get("name"),
                "type": joint.get("type"),
                "parent": joint.find("parent").get("link"),  # type: ignore[union-attr]
                "xyz": _floats(None if origin is None else origin.get("xyz")),
                "rpy": _floats(None if origin is None else origin.get("rpy")),
                "axis": _floats(None if axis is None else axis.get("xyz"), "1 0 0"),
            }
        roots = links - set(self.joints)
        assert roots == {"world"}, roots

    def path(self, link: str) -> list[str]:
        """Child links from the root to ``link``."""
        out = []
        while link in self.joints:
            out.append(link)
            link = self.joints[link]["parent"]
        return out[::-1]

    def revolute_chain(self, tip: str) -> list[str]:
        return [self.joints[c]["name"] for c in self.path(tip) if self.joints[c]["type"] == "revolute"]

    def world_from_link(self, link: str, q: dict[str, float]) -> np.ndarray:
        t = np.eye(4)  # the root link 'world' sits at the world origin
        for child in self.path(link):
            j = self.joints[child]
            step = np.eye(4)
            step[:3, :3] = _rpy_matrix(*j["rpy"])
            step[:3, 3] = j["xyz"]
            motion = np.eye(4)
            if j["type"] in ("revolute", "continuous"):
                motion[:3, :3] = _axis_angle(j["axis"], q[j["name"]])
            elif j["type"] == "prismatic":
                motion[:3, 3] = j["axis"] / np.linalg.norm(j["axis"]) * q[j["name"]]
            else:
                assert j["type"] == "fixed", j["type"]
            t = t @ step @ motion
        return t


@pytest.fixture(scope="module")
def ur10() -> UrdfChain:
    return UrdfChain(resolved_urdf(ROBOTS["ur10"]))


def _dh_frames(q: np.ndarray) -> list[np.ndarray]:
    """UR10 frames 0..6 from the manufacturer's (standard) DH table, in the URDF's base_link.

    The URDF's base_link is the UR controller's 'Base' frame turned by pi about z.
    """
    d = (0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922)
    a = (0.0, -0.612, -0.5723, 0.0, 0.0, 0.0)
    alpha = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
    t = np.diag([-1.0, -1.0, 1.0, 1.0])
    frames = [t]
    for theta, di, ai, al in zip(q, d, a, alpha, strict=True):
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(al), math.sin(al)
        step = np.array(
            [[ct, -st * ca, st * sa, ai * ct], [st, ct * ca, -ct * sa, ai * st], [0, sa, ca, di], [0, 0, 0, 1]]
        )
        t = t @ step
        frames.append(t)
    return frames


def _distance_to_line(p: np.ndarray, origin: np.ndarray, direction: np.ndarray) -> float:
    d = p - origin
    return float(np.linalg.norm(d - (d @ direction) * direction))


def test_robot_world_keypoints_are_the_urdf_link_frames(robot_frames: list[Frame], ur10: UrdfChain) -> None:
    spec = ROBOTS["ur10"]
    assert spec.keypoint_links == UR_KEYPOINT_LINKS
    joint_names = ur10.revolute_chain("wrist_3_link")
    assert joint_names == [
        "shoulder_pan_joint",
        "shoulder_lift_joint",
        "elbow_joint",
        "wrist_1_joint",
        "wrist_2_joint",
        "wrist_3_joint",
    ]
    client = BulletClient(connection_mode=pb.DIRECT)
    try:
        body = client.loadURDF(str(resolved_urdf(spec)), useFixedBase=True)
        link_index = {client.getJointInfo(body, j)[12].decode(): j for j in range(client.getNumJoints(body))}
        joint_index = {client.getJointInfo(body, j)[1].decode(): j for j in range(client.getNumJoints(body))}
        com_differs = False
        for frame in robot_frames:
            inst = _robot(frame)
            assert [kp.name for kp in inst.keypoints] == list(ARM_7.keypoints)
            q = np.asarray(inst.joint_positions)
            assert q.shape == (6,)
            q_by_name = dict(zip(joint_names, q.tolist(), strict=True))
            expected = np.array([ur10.world_from_link(link, q_by_name)[:3, 3] for link in spec.keypoint_links])
            np.testing.assert_allclose(
                inst.joints_world(),
                expected,
                rtol=0,
                atol=1e-5,
                err_msg=f"frame {frame.label.frame}: world keypoints are not the link frames",
            )

            # pybullet's centres of mass are somewhere else: the labels are frames, not COMs
            for name, angle in q_by_name.items():
                client.resetJointState(body, joint_index[name], angle)
            coms = np.array(
                [
                    client.getLinkState(body, link_index[link], computeForwardKinematics=True)[0]
                    for link in spec.keypoint_links
                ]
            )
            com_differs |= bool((np.linalg.norm(coms - inst.joints_world(), axis=1) > 0.05).any())
        assert com_differs
    finally:
        client.disconnect()


def test_robot_world_keypoints_agree_with_manufacturer_dh(robot_frames: list[Frame]) -> None:
    """J0, J1, J5, J6 are DH origins 0, 1, 4, 5; J2, J3, J4 lie on the DH axes of joints 2, 3, 4.

    So |J1 - J0| = d1, the shoulder-lift and elbow axes through J2 and J3 are |a2| apart, the
    elbow and wrist-1 axes through J3 and J4 are |a3| apart, and |J6 - J5| = d5.
    """
    for frame in robot_frames:
        inst = _robot(frame)
        j = inst.joints_world()
        dh = _dh_frames(np.asarray(inst.joint_positions))
        origin = [t[:3, 3] for t in dh]
        z = [t[:3, 2] for t in dh]
        np.testing.assert_allclose(j[0], origin[0], atol=1e-5)
        np.testing.assert_allclose(j[1], origin[1], atol=1e-5)
        np.testing.assert_allclose(j[1] - j[0], [0.0, 0.0, 0.1273], atol=1e-5)
        np.testing.assert_allclose(j[5], origin[4], atol=1e-5)
        np.testing.assert_allclose(j[6], origin[5], atol=1e-5)
        assert np.linalg.norm(j[6] - j[5]) == pytest.approx(0.1157, abs=1e-5)
        # the shoulder-lift, elbow and wrist-1 axes are parallel (DH z1 = z2 = z3)
        n = z[1]
        np.testing.assert_allclose(z[2], n, atol=1e-9)
        np.testing.assert_allclose(z[3], n, atol=1e-9)
        for keypoint, axis in ((2, 1), (3, 2), (4, 3)):
            assert _distance_to_line(j[keypoint], origin[axis], n) < 1e-5, f"J{keypoint} is off DH axis {axis + 1}"
        assert _distance_to_line(j[3], j[2], n) == pytest.approx(0.612, abs=1e-5)  # |a2|
        assert _distance_to_line(j[4], j[3], n) == pytest.approx(0.5723, abs=1e-5)  # |a3|
        assert float((j[5] - j[1]) @ n) == pytest.approx(0.163941, abs=1e-5)  # d4 along the parallel axes


# --- 3. visible keypoints lie on their instance's pixels ------------------------------------------
def test_visible_robot_keypoints_lie_on_the_robot_mask(robot_frames: list[Frame]) -> None:
    visible = 0
    for frame in robot_frames:
        mask = frame.mask()
        assert mask is not None
        assert mask.shape == (SMALL.height, SMALL.width)
        visible += _check_keypoints_on_mask(frame, _robot(frame), mask)
    assert visible >= 25  # of 6 x 7 keypoints: the check really ran over many joints


def test_robot_keypoints_project_onto_the_rendered_robot(robot_frames: list[Frame]) -> None:
    """Independent of the visibility rule: every in-image joint (inside its link) projects onto the robot's
    silhouette when nothing else is in the scene, so the render and the projection agree."""
    for frame in robot_frames:
        mask = frame.mask()
        assert mask is not None
        for kp in _robot(frame).keypoints:
            if kp.visibility != Visibility.OUTSIDE:
                assert _has_pixel_near(mask, ROBOT_ID, kp.u, kp.v), f"frame {frame.label.frame} {kp.name}"


# --- 4. boxes are the masks' tight boxes ----------------------------------------------------------
def test_instance_boxes_are_tight_boxes_of_the_mask(robot_frames: list[Frame], human_frames: list[Frame]) -> None:
    for frame in robot_frames + human_frames:
        mask = frame.mask()
        assert mask is not None
        ids = {inst.instance_id for inst in frame.label.instances}
        assert set(np.unique(mask).tolist()) <= ids | {0}
        for inst in frame.label.instances:
            rows, cols = np.nonzero(mask == inst.instance_id)
            if rows.size == 0:
                assert inst.box is None
                continue
            assert inst.box is not None
            assert inst.box.as_xyxy() == (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)


# --- 5. persons -----------------------------------------------------------------------------------
def test_person_instances_have_humanoid15_keypoints_on_their_mask(human_frames: list[Frame]) -> None:
    persons = 0
    visible = 0
    for frame in human_frames:
        mask = frame.mask()
        assert mask is not None
        ids = [inst.instance_id for inst in frame.label.instances]
        assert ids == list(range(1, len(ids) + 1))  # robot 1, persons 2.. in label order
        for inst in frame.label.instances_of(Category.PERSON):
            persons += 1
            assert inst.skeleton == HUMANOID_15.name
            assert [kp.name for kp in inst.keypoints] == list(HUMANOID_15.keypoints)
            assert inst.box is not None  # a person out of view is no instance
            assert inst.joint_positions == []
            visible += _check_keypoints_on_mask(frame, inst, mask)
    assert persons >= 3
    assert visible >= 20


# --- 6. a 1280x720 camera -------------------------------------------------------------------------
def test_hd_frame_has_the_right_size_and_consistent_labels(hd_frames: list[Frame]) -> None:
    (frame,) = hd_frames
    assert frame.intrinsics == HD
    assert frame.rgb().shape == (720, 1280, 3)
    mask = frame.mask()
    assert mask is not None
    assert mask.shape == (720, 1280)
    assert _assert_projection_consistent(frame) >= 4
    inst = _robot(frame)
    assert _check_keypoints_on_mask(frame, inst, mask) >= CameraSampling().min_joints_in_view - 1
    rows, cols = np.nonzero(mask == ROBOT_ID)
    assert inst.box is not None
    assert inst.box.as_xyxy() == (cols.min(), rows.min(), cols.max() + 1, rows.max() + 1)


# --- the rendered image lines up with the projection to the sub-pixel ----------------------------
def _matrix_to_quat_xyzw(r: np.ndarray) -> list[float]:
    w = math.sqrt(max(0.0, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1 + r[0, 0] - r[1, 1] - r[2, 2])) / 2, r[2, 1] - r[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] + r[1, 1] - r[2, 2])) / 2, r[0, 2] - r[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1 - r[0, 0] - r[1, 1] + r[2, 2])) / 2, r[1, 0] - r[0, 1])
    return [x, y, z, w]


@pytest.mark.parametrize(("intrinsics", "trials"), [(SMALL, 12), (HD, 2)], ids=["160x120", "1280x720"])
def test_tiny_render_lines_up_with_the_projection(intrinsics: CameraIntrinsics, trials: int) -> None:
    """A thin rectangle facing the camera covers exactly the pixels whose centres its projection contains."""
    config = _config(intrinsics, 1, (0, 0), seed=0)
    scene = Scene(config)
    assert scene.renderer == "tiny"
    client = scene.client
    try:
        client.resetBasePositionAndOrientation(scene.robot, (0.0, 0.0, -1000.0), (0.0, 0.0, 0.0, 1.0))
        rng = np.random.default_rng(7)
        misses = []
        for trial in range(trials):
            eye, target = rng.uniform(-3, 3, 3), rng.uniform(-1, 1, 3)
            world_from_camera = make_transform(look_at_rotation(eye, target, rng.normal(size=3)), eye)
            half_w, half_h = rng.uniform(0.2, 0.6, 2)
            centre = np.array([*rng.uniform(-0.3, 0.3, 2), 3.0])  # camera frame, 3 m ahead
            thickness = 1e-3
            shape = client.createVisualShape(pb.GEOM_BOX, halfExtents=[half_w, half_h, thickness])
            body = client.createMultiBody(
                baseMass=0,
                baseVisualShapeIndex=shape,
                basePosition=(world_from_camera[:3, :3] @ centre + world_from_camera[:3, 3]).tolist(),
                baseOrientation=_matrix_to_quat_xyzw(world_from_camera[:3, :3]),
            )
            pixels = scene.render(world_from_camera, intrinsics).body == body
            client.removeBody(body)
            rows, cols = np.flatnonzero(pixels.any(axis=1)), np.flatnonzero(pixels.any(axis=0))
            z = centre[2] - thickness  # the face towards the camera
            u = intrinsics.fx * (centre[0] + np.array([-half_w, half_w])) / z + intrinsics.cx
            v = intrinsics.fy * (centre[1] + np.array([-half_h, half_h])) / z + intrinsics.cy
            # first/last covered pixel centres are the first/last integers inside [u0, u1], [v0, v1]
            expected = (math.ceil(u[0]), math.floor(u[1]), math.ceil(v[0]), math.floor(v[1]))
            got = (int(cols[0]), int(cols[-1]), int(rows[0]), int(rows[-1]))
            slack = 0.02  # an edge this close to a pixel centre may go either way
            for e, g, edge in zip(expected, got, (u[0], u[1], v[0], v[1]), strict=True):
                if e != g and abs(edge - round(edge)) > slack:
                    misses.append((trial, edge, g))
        assert not misses, f"rendered edges off the projection (trial, projected edge, rendered pixel): {misses}"
    finally:
        scene.close()
