"""An AprilTag on a square plate fixed to the robot's flange (thesis 3.4's marker baseline): the tag's image,
its plate as a textured body in the simulator, its corners in the base frame by forward kinematics, and its
detection in an image (OpenCV's aruco module, which reads the AprilTag families).

The plate lies in the xy plane of a URDF link (`TagConfig.link`, `tool0`: the flange), its face `offset_m`
along the link's z axis. Seen from the front (from +z), the tag image's top edge is the link's +y side and
its right edge the +x side, so its corners in OpenCV's order (top-left, top-right, bottom-right, bottom-left)
are the four `corners_local` below.
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb
from pybullet_utils.bullet_client import BulletClient
from scipy.spatial.transform import Rotation

from ropose.calib.config import TagConfig
from ropose.calib.kinematics import ForwardKinematics
from ropose.geometry import F64, invert_transform, make_transform, project_points, quat_xyzw_to_matrix, transform_points
from ropose.io import atomic_write_bytes, atomic_write_text, encode_png
from ropose.sim.config import SimConfig
from ropose.sim.scene import Scene
from ropose.structures import CameraIntrinsics

FAMILIES = {"16h5": cv2.aruco.DICT_APRILTAG_16h5, "25h9": cv2.aruco.DICT_APRILTAG_25h9,
            "36h10": cv2.aruco.DICT_APRILTAG_36h10, "36h11": cv2.aruco.DICT_APRILTAG_36h11}
PLATE_FORMAT = 2  # part of the plate cache's key: a change to the files below writes new ones
TEXTURE_PX = 512  # the plate's texture: a tag cell spans ~50 texels, far finer than any camera sees it


def dictionary(cfg: TagConfig) -> cv2.aruco.Dictionary:
    d = cv2.aruco.getPredefinedDictionary(FAMILIES[cfg.family])
    if cfg.id >= d.bytesList.shape[0]:
        raise ValueError(f"calibrate.tag.id {cfg.id}: the {cfg.family} family has ids 0..{d.bytesList.shape[0] - 1}")
    return d


def plate_image(cfg: TagConfig) -> np.ndarray:
    """(TEXTURE_PX, TEXTURE_PX) uint8: the whole plate, the tag's black square centred in its white margin."""
    plate_m = cfg.size_m + 2 * cfg.margin_m
    tag_px = round(TEXTURE_PX * cfg.size_m / plate_m)
    tag = cv2.aruco.generateImageMarker(dictionary(cfg), cfg.id, tag_px, borderBits=1)
    out = np.full((TEXTURE_PX, TEXTURE_PX), 255, np.uint8)
    o = (TEXTURE_PX - tag_px) // 2
    out[o:o + tag_px, o:o + tag_px] = tag
    return out


def corners_local(cfg: TagConfig) -> F64:
    """(4, 3) corners of the black square in the link frame, OpenCV's order."""
    h, z = cfg.size_m / 2, cfg.offset_m
    return np.array([[-h, h, z], [h, h, z], [h, -h, z], [-h, -h, z]])


def plate_corners_local(cfg: TagConfig) -> F64:
    """(4, 3) corners of the whole plate (the tag and its margin) in the link frame, in the same order."""
    h, z = cfg.size_m / 2 + cfg.margin_m, cfg.offset_m
    return np.array([[-h, h, z], [h, h, z], [h, -h, z], [-h, -h, z]])


def tag_points(fk: ForwardKinematics, q: np.ndarray, cfg: TagConfig) -> F64:
    """(4, 3) base-frame corners of the tag at joint angles ``q``: what the controller's angles say."""
    return transform_points(fk.link_pose(q, cfg.link), corners_local(cfg))


def _plate_files(cfg: TagConfig) -> tuple[Path, Path]:
    """The plate's OBJ (a front quad mapped to the texture, a back quad on its white margin) and PNG, cached."""
    key = hashlib.sha256(f"{PLATE_FORMAT}:{cfg.model_dump_json()}".encode()).hexdigest()[:12]
    folder = Path(tempfile.gettempdir()) / "ropose-tag" / key
    obj, png = folder / "plate.obj", folder / "plate.png"
    if not (obj.is_file() and png.is_file()):
        corners = "".join(f"v {x} {y} {z}\n" for x, y, z in plate_corners_local(cfg))
        # v counts from the image's bottom row (OBJ); the back face's texels are the plate's white corner
        text = (corners +
                "vt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\nvt 0.01 0.01\nvn 0 0 1\nvn 0 0 -1\n"
                "f 4/4/1 3/3/1 2/2/1\nf 4/4/1 2/2/1 1/1/1\nf 1/5/2 2/5/2 3/5/2\nf 1/5/2 3/5/2 4/5/2\n")
        atomic_write_bytes(png, encode_png(np.repeat(plate_image(cfg)[..., None], 3, axis=2)))
        atomic_write_text(obj, text)
    return obj, png


class TagPlate:
    """The plate as a massless body in a pybullet client; `place` puts it on its link's pose."""

    def __init__(self, client: BulletClient, cfg: TagConfig) -> None:
        obj, png = _plate_files(cfg)
        shape = client.createVisualShape(pb.GEOM_MESH, fileName=str(obj), rgbaColor=[1, 1, 1, 1])
        self.client, self.cfg = client, cfg
        self.body = client.createMultiBody(baseMass=0, baseVisualShapeIndex=shape)
        client.changeVisualShape(self.body, -1, textureUniqueId=client.loadTexture(str(png)))

    def place(self, world_from_link: F64) -> None:
        quat = Rotation.from_matrix(world_from_link[:3, :3]).as_quat().tolist()  # xyzw, as pybullet
        self.client.resetBasePositionAndOrientation(self.body, world_from_link[:3, 3].tolist(), quat)


def tag_keypoints(found: F64 | None) -> F64:
    """A detection as (4, 3) keypoints (x, y, confidence 1), NaN where the tag was not seen."""
    return np.full((4, 3), np.nan) if found is None else np.concatenate([found, np.ones((4, 1))], axis=1)


class TagDetector:
    """The corners of one tag (family and id of `TagConfig`) in RGB images, sub-pixel refined."""

    def __init__(self, cfg: TagConfig) -> None:
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX  # unbiased; measured: docs/stages/calibrate.md
        self.detector = cv2.aruco.ArucoDetector(dictionary(cfg), params)
        self.id = cfg.id

    def __call__(self, rgb: np.ndarray) -> F64 | None:
        """(4, 2) pixel corners in OpenCV's order, or None where the tag is not seen."""
        corners, ids, _ = self.detector.detectMarkers(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
        if ids is None:
            return None
        hits = [c for c, i in zip(corners, ids.reshape(-1), strict=True) if i == self.id]
        return np.asarray(hits[0], dtype=np.float64).reshape(4, 2) if len(hits) == 1 else None


class TagPainter:
    """Frames of a static camera with the plate painted in: the arm at the frame's joint angles and the plate
    rendered together, so the arm hides the plate where it is in front of it, and the plate's pixels pasted
    over the frame. The people in a frame do not hide it (they are not in this render)."""

    def __init__(self, robot: str, cfg: TagConfig) -> None:
        sim = SimConfig(robot=robot, renderer="tiny", humans={"count": (0, 0)},  # type: ignore[arg-type]
                        self_collision=False)
        self.scene = Scene(sim, max_humans=0)
        self.plate = TagPlate(self.scene.client, cfg)
        self.link = self.scene._links(self.scene.robot)[cfg.link]
        self.corners = plate_corners_local(cfg)

    def paint(self, rgb: np.ndarray, q: np.ndarray, camera_from_base: F64, k: CameraIntrinsics) -> np.ndarray:
        """``rgb`` (a pinhole image of ``k``) with the plate at joint angles ``q``; a copy."""
        self.scene.set_robot(q)
        position, orientation = self.scene.client.getLinkState(self.scene.robot, self.link,
                                                               computeForwardKinematics=True)[4:6]
        world_from_link = make_transform(quat_xyzw_to_matrix(np.array(orientation)), np.array(position))
        self.plate.place(world_from_link)
        cam = transform_points(camera_from_base @ world_from_link, self.corners)
        out = rgb.copy()
        if (cam[:, 2] <= self.scene.config.camera.near).any():
            return out
        # render only the window around the plate (its corners' box, a few pixels more): the rest is the frame
        uv = project_points(cam, k.matrix())
        x0, y0 = np.maximum(np.floor(uv.min(axis=0)) - 3, 0).astype(int)
        x1, y1 = np.minimum(np.ceil(uv.max(axis=0)) + 3, [k.width, k.height]).astype(int)
        if x1 <= x0 or y1 <= y0:
            return out
        window = k.model_copy(update={"width": int(x1 - x0), "height": int(y1 - y0), "cx": k.cx - x0,
                                      "cy": k.cy - y0, "distortion": []})
        r = self.scene.render(invert_transform(camera_from_base), window)
        mask = r.body == self.plate.body
        out[y0:y1, x0:x1][mask] = r.rgb[mask]
        return out

    def close(self) -> None:
        self.scene.close()
