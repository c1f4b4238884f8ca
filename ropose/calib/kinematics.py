"""Forward kinematics of a registered arm: joint angles -> the keypoints' 3D positions in its base frame.

This is what the controller knows about a real robot, so calibration needs no 3D labels: only the
recorded joint angles and the arm's URDF (the simulator's registry, `ropose.sim.robots.ROBOTS`),
evaluated by pybullet without rendering.
"""

from __future__ import annotations

import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient

from ropose.errors import RoposeError
from ropose.geometry import F64, make_transform, quat_xyzw_to_matrix
from ropose.sim.robots import ROBOTS, resolved_urdf
from ropose.sim.scene import _quiet_stdout


class ForwardKinematics:
    """The keypoint frames (J0..J6 for a UR arm) of ``robot`` at any joint angles, base frame, metres."""

    def __init__(self, robot: str) -> None:
        if robot not in ROBOTS:
            raise RoposeError(f"unknown robot '{robot}'; registered: {sorted(ROBOTS)}")
        spec = ROBOTS[robot]
        with _quiet_stdout():
            self.client = BulletClient(connection_mode=pb.DIRECT)
            self.body = self.client.loadURDF(str(resolved_urdf(spec)), useFixedBase=True)
        names = {self.client.getJointInfo(self.body, j)[12].decode(): j for j in range(self.client.getNumJoints(
            self.body))}
        base = self.client.getBodyInfo(self.body)[0].decode()
        self.link_index = names | {base: -1}
        self.links = [self.link_index[n] for n in spec.keypoint_links]
        self.joints = [j for j in range(self.client.getNumJoints(self.body))
                       if self.client.getJointInfo(self.body, j)[2] == pb.JOINT_REVOLUTE]
        self.robot = robot

    @property
    def dof(self) -> int:
        return len(self.joints)

    def _set(self, q: np.ndarray) -> None:
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if len(q) != self.dof or not np.isfinite(q).all():
            raise ValueError(f"{self.robot}: expected {self.dof} finite joint angles, got {q.tolist()}")
        for j, angle in zip(self.joints, q, strict=True):
            self.client.resetJointState(self.body, j, float(angle))

    def link_pose(self, q: np.ndarray, link: str) -> F64:
        """base_from_link (4, 4) of the URDF link named ``link`` at joint angles ``q``."""
        if link not in self.link_index:
            raise RoposeError(f"{self.robot} has no link '{link}'; its links: {sorted(self.link_index)}")
        self._set(q)
        index = self.link_index[link]
        if index == -1:
            position, orientation = self.client.getBasePositionAndOrientation(self.body)
        else:
            position, orientation = self.client.getLinkState(self.body, index, computeForwardKinematics=True)[4:6]
        return make_transform(quat_xyzw_to_matrix(np.array(orientation)), np.array(position))

    def points(self, q: np.ndarray) -> F64:
        """(K, 3) keypoints for joint angles ``q`` (rad), one per revolute joint."""
        self._set(q)
        out = np.empty((len(self.links), 3))
        for i, link in enumerate(self.links):
            if link == -1:
                out[i] = self.client.getBasePositionAndOrientation(self.body)[0]
            else:
                out[i] = self.client.getLinkState(self.body, link, computeForwardKinematics=True)[4]
        return out
