"""Labelling a real recording (thesis 3.3.2.2, RoPose-Real): images of a calibrated static camera plus the
robot controller's joint log become a dataset in the project's format, with no markers and no ROS.

Per image: the joint angles logged nearest its time (within ``max_gap_s``, else the frame is skipped and
counted); forward kinematics of the registered robot; the keypoints projected with the camera's lens
distortion; visibility by the image bounds and by a depth test against the robot model rendered from
the calibrated camera (self-occlusion labelled); the box from that render's silhouette. A distorted
camera is rendered as a pinhole camera on a canvas large enough for every pixel of the distorted
image, and the render is remapped into the distorted image before boxes, masks and depth tests.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from ropose import __version__
from ropose.app.source import Source, SourceFrame
from ropose.calib.config import CameraCalibration, LabelConfig
from ropose.calib.lens import distortion_maps, undistorted
from ropose.dataset.schema import DatasetMetadata
from ropose.dataset.writer import SplitWriter, frame_paths
from ropose.errors import DataError
from ropose.fingerprint import combine
from ropose.geometry import F64, invert_transform, transform_points
from ropose.io import read_model
from ropose.sim.config import SimConfig
from ropose.sim.labels import keypoint_visibility
from ropose.sim.robots import ROBOTS
from ropose.sim.scene import Render, Scene
from ropose.skeleton import get_skeleton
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

GENERATOR = "ropose.calib.recording"
TIME_COLUMNS = ("time", "t", "timestamp", "time_s", "stamp")  # a CSV joint log's first header column
CAMERA = "cam0"


@dataclass(frozen=True)
class JointLog:
    """Timestamps (N,) in seconds, increasing, and joint angles (N, dof) in radians."""

    times: F64
    angles: F64
    source: Path

    def nearest(self, t: float, max_gap: float) -> F64 | None:
        """The angles logged nearest ``t``, or None if none is within ``max_gap`` seconds."""
        i = int(np.searchsorted(self.times, t))
        best = min((j for j in (i - 1, i) if 0 <= j < len(self.times)), key=lambda j: abs(self.times[j] - t))
        return self.angles[best] if abs(self.times[best] - t) <= max_gap else None


def read_joint_log(path: Path, dof: int) -> JointLog:
    """A CSV (header: time, then one column per joint) or JSON ([{"time": t, "joints": [...]}, ...]) joint log;
    a row of another length than ``dof``, a non-number or time that goes backwards names the file and the row
    (a CSV's line in the file, a JSON list's entry, both counted from 1)."""
    if not path.is_file():
        raise DataError(path, "joint log not found")
    rows = [_joint_row(path, where, raw) for where, raw in _raw_rows(path)]
    if not rows:
        raise DataError(path, "the joint log has no samples")
    for i, (where, t, q) in enumerate(rows):
        if len(q) != dof:
            raise DataError(path, f"{where} has {len(q)} joint angles; the robot has {dof} (a log of another "
                            "robot model?)", field=where)
        if not (math.isfinite(t) and all(math.isfinite(v) for v in q)):
            raise DataError(path, f"{where} holds a non-finite number", field=where)
        if i and t <= rows[i - 1][1]:
            raise DataError(path, f"{where}: time {t} does not increase", field=where)
    return JointLog(np.array([r[1] for r in rows]), np.array([r[2] for r in rows]), path)


def _raw_rows(path: Path) -> list[tuple[str, object]]:
    """The log's rows as read, each with where it is in the file."""
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(path.read_text(encoding="utf-8"))
            if not isinstance(data, list):
                raise DataError(path, "a JSON joint log is a list of {\"time\": t, \"joints\": [...]}")
            return [(f"entry {i + 1}", r) for i, r in enumerate(data)]
        with path.open(newline="", encoding="utf-8") as f:
            table = list(csv.reader(f))
    except (ValueError, UnicodeDecodeError) as exc:
        raise DataError(path, f"cannot read the joint log: {exc}") from None
    if not table:
        return []
    header = [c.strip().lower() for c in table[0]]
    if not header or header[0] not in TIME_COLUMNS:
        raise DataError(path, f"line 1 should be the header (time, then one column per joint), got {table[0][:3]}: "
                        "a log without one would lose its first sample", field="line 1")
    return [(f"line {i + 2}", r) for i, r in enumerate(table[1:]) if r]


def _joint_row(path: Path, where: str, raw: object) -> tuple[str, float, list[float]]:
    try:
        if isinstance(raw, dict):
            return where, float(raw["time"]), [float(v) for v in raw["joints"]]
        if isinstance(raw, list):
            return where, float(raw[0]), [float(v) for v in raw[1:]]
        raise TypeError(f"expected a row or an object, got {type(raw).__name__}")
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise DataError(path, f"{where}: cannot read it ({exc})", field=where) from None


DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)  # OpenCV's models; any other length is its raw assertion error


def read_intrinsics(path: Path) -> CameraIntrinsics:
    """A camera's intrinsics JSON, its distortion list of a length OpenCV takes (named by file and field: the
    shared CameraIntrinsics model does not check it)."""
    k = read_model(path, CameraIntrinsics)
    if len(k.distortion) not in DISTORTION_LENGTHS:
        raise DataError(path, f"{len(k.distortion)} distortion coefficients; OpenCV takes "
                        f"{', '.join(map(str, DISTORTION_LENGTHS))} (k1 k2 p1 p2 [k3 [k4 k5 k6 [s1..s4 [tx ty]]]])",
                        field="distortion")
    if not all(math.isfinite(c) for c in k.distortion):
        raise DataError(path, "a distortion coefficient is not a finite number", field="distortion")
    return k


def check_intrinsics(k: CameraIntrinsics, image: np.ndarray, source: Path) -> None:
    """Refuse intrinsics made for another image size (a pose found with them would be silently wrong)."""
    h, w = image.shape[:2]
    if (k.width, k.height) != (w, h):
        raise DataError(source, f"the intrinsics are for {k.width}x{k.height} images, the recording's are {w}x{h}",
                        field="width" if k.width != w else "height")


def check_calibration(cal: CameraCalibration, path: Path, k: CameraIntrinsics, intrinsics_file: Path,
                      allow_flagged: bool = False) -> None:
    """Refuse a calibration its own report distrusts (``flagged``, unless ``allow_flagged``) or one found for
    another camera than ``k`` (its ``intrinsics``; a user's own file without them is taken as it is)."""
    if cal.flagged and not allow_flagged:
        raise DataError(path, f"this calibration is flagged ({cal.flagged}); recalibrate, or pass --allow-flagged "
                        "to label with it anyway", field="flagged")
    if cal.intrinsics is not None and (diff := _differing(cal.intrinsics, k)):
        raise DataError(path, f"found for another camera than {intrinsics_file}'s ({', '.join(diff)} differ): "
                        "recalibrate with these intrinsics", field="intrinsics")


def _differing(a: CameraIntrinsics, b: CameraIntrinsics) -> list[str]:
    """The intrinsics' fields that differ (distortion zero-padded: [] and [0, 0, 0, 0] are one lens)."""
    out = [f for f in ("width", "height", "fx", "fy", "cx", "cy")
           if not math.isclose(getattr(a, f), getattr(b, f), rel_tol=1e-6, abs_tol=1e-9)]
    n = max(len(a.distortion), len(b.distortion))
    da, db = (np.pad(np.asarray(d.distortion, np.float64), (0, n - len(d.distortion))) for d in (a, b))
    return [*out, "distortion"] if not np.allclose(da, db, rtol=1e-6, atol=1e-9) else out


def _pinhole_canvas(k: CameraIntrinsics) -> tuple[CameraIntrinsics, np.ndarray, np.ndarray]:
    """A pinhole camera (same focal length) whose image holds every ray of ``k``'s distorted image, and the
    maps that sample it at each pixel of the distorted image (cv2.remap)."""
    dist = np.asarray(k.distortion, dtype=np.float64)
    if not len(dist) or not dist.any():
        return k, np.empty(0), np.empty(0)
    w, h = k.width, k.height
    border = np.array([[x, y] for x in np.linspace(0, w - 1, 33) for y in (0, h - 1)] +
                      [[x, y] for y in np.linspace(0, h - 1, 25) for x in (0, w - 1)], dtype=np.float64)
    ideal = undistorted(border, k, k)
    lo = np.minimum(ideal.min(axis=0), 0) - 2
    hi = np.maximum(ideal.max(axis=0), [w - 1, h - 1]) + 2
    canvas = CameraIntrinsics(width=int(np.ceil(hi[0] - lo[0])) + 1, height=int(np.ceil(hi[1] - lo[1])) + 1,
                              fx=k.fx, fy=k.fy, cx=k.cx - lo[0], cy=k.cy - lo[1])
    return canvas, *distortion_maps(k, canvas)


def project_distorted(cam: F64, k: CameraIntrinsics, canvas: CameraIntrinsics, near: float) -> F64:
    """(N, 2) pixels of (N, 3) camera-frame points through ``k``'s lens. A point the lens cannot show gets a pixel
    outside the image (finite, in its direction from the centre): behind the camera or nearer than ``near``, its
    ray outside the pinhole ``canvas`` that holds every ray of the image, or folded over (strong barrel
    distortion maps a point 60 deg off-axis back inside the image: k1 -0.4, u 137.6 of 640)."""
    dist = np.asarray(k.distortion, dtype=np.float64)
    ahead = cam[:, 2] > near
    safe = np.where(ahead[:, None], cam, np.array([0.0, 0.0, 1.0]))
    uv = cv2.projectPoints(safe.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k.matrix(),
                           dist if len(dist) else None)[0].reshape(-1, 2)
    ideal = safe[:, :2] / safe[:, 2:] * [k.fx, k.fy] + [k.cx, k.cy]
    shown = ahead.copy()
    if len(dist) and dist.any():
        on_canvas = ideal + np.array([canvas.cx - k.cx, canvas.cy - k.cy])
        shown &= (on_canvas >= 0).all(axis=1) & (on_canvas[:, 0] < canvas.width) & (on_canvas[:, 1] < canvas.height)
        if shown.any():  # a folded-over pixel undistorts to another ray than its own
            back = undistorted(uv[shown], k, k)
            shown[shown] = np.linalg.norm(back - ideal[shown], axis=1) < 1.0
    if not shown.all():
        uv[~shown] = _outside_pixels(cam[~shown], k, near)
    return uv


def _outside_pixels(cam: F64, k: CameraIntrinsics, near: float) -> F64:
    """Pixels beyond the image for points it cannot show: in the direction of their pinhole projection from the
    image centre, at least w + h from it (farther than any pixel of the image)."""
    d = cam[:, :2] * [k.fx, k.fy]
    length = np.linalg.norm(d, axis=1, keepdims=True)
    unit = np.where(length > 0, d / np.maximum(length, 1e-300), -np.sqrt(0.5))
    radius = np.where(cam[:, 2:] > near, length / np.maximum(cam[:, 2:], near), 0.0)
    return np.array([k.cx, k.cy]) + unit * np.maximum(radius, k.width + k.height)


class RecordingLabeller:
    """Labels of ``robot`` at any joint angles, seen by one calibrated camera."""

    def __init__(self, intrinsics: CameraIntrinsics, camera_from_base: F64, cfg: LabelConfig) -> None:
        if cfg.robot not in ROBOTS:
            raise DataError(Path(cfg.robot), f"unknown robot; registered: {sorted(ROBOTS)}", field="robot")
        self.k, self.cfg = intrinsics, cfg
        self.camera_from_world = camera_from_base  # the robot base is the world origin
        self.world_from_camera = invert_transform(camera_from_base)
        self.canvas, self.map_x, self.map_y = _pinhole_canvas(intrinsics)
        sim = SimConfig(robot=cfg.robot, renderer="tiny", humans={"count": (0, 0)},
                        camera={"near": cfg.near, "far": cfg.far}, self_collision=False)  # type: ignore[arg-type]
        self.scene = Scene(sim, max_humans=0)
        self.skeleton = get_skeleton(ROBOTS[cfg.robot].skeleton)
        self.dof = len(self.scene.robot_joints)

    def render(self) -> Render:
        """The robot as the camera sees it, in the camera's own (distorted) pixels."""
        r = self.scene.render(self.world_from_camera, self.canvas)
        if not self.map_x.size:
            return r
        def remap(a: np.ndarray) -> np.ndarray:
            return cv2.remap(a, self.map_x, self.map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                             borderValue=-1)

        return Render(rgb=np.zeros((self.k.height, self.k.width, 3), np.uint8), body=remap(r.body.astype(np.float32))
                      .astype(np.int32), depth=remap(r.depth))

    def project(self, cam: F64) -> F64:
        """(N, 2) pixels, with the lens distortion, of (N, 3) points in the camera frame (`project_distorted`)."""
        return project_distorted(cam, self.k, self.canvas, self.cfg.near)

    def label(self, q: F64) -> tuple[InstanceLabel, np.ndarray]:
        """The robot's label at joint angles ``q`` and its (H, W) bool silhouette."""
        self.scene.set_robot(q)
        points = self.scene.robot_keypoints()
        render = self.render()
        cam = transform_points(self.camera_from_world, points)
        uv = self.project(cam)
        vis = keypoint_visibility(uv, cam[:, 2], render, self.scene.robot, self.cfg.near,
                                  self.cfg.occlusion_tolerance_m, self.cfg.occlusion_window_px)
        silhouette = render.body == self.scene.robot
        keypoints = [KeypointLabel(name=n, u=float(p[0]), v=float(p[1]), visibility=s, world=pw.tolist(),
                                   camera=pc.tolist())
                     for n, p, s, pw, pc in zip(self.skeleton.keypoints, uv, vis, points, cam, strict=True)]
        label = InstanceLabel(instance_id=1, category=Category.ROBOT, model=self.cfg.robot, skeleton=self.skeleton.name,
                              box=Box.from_mask(silhouette), keypoints=keypoints, joint_positions=list(map(float, q)))
        return label, silhouette

    def close(self) -> None:
        self.scene.close()


# --- a recording -> a dataset split ------------------------------------------------------------------
@dataclass
class LabelSummary:
    """Frames seen, labelled, skipped for lack of a joint sample within max_gap_s, and unreadable."""

    frames: int = 0
    labelled: int = 0
    no_joints: int = 0
    unreadable: int = 0

    def as_metrics(self) -> dict[str, int]:
        return {"frames": self.frames, "labelled": self.labelled, "skipped_no_joints": self.no_joints,
                "unreadable": self.unreadable}


def frame_time(frame: SourceFrame, fps: float | None, start: float) -> float:
    """A frame's time in the joint log's clock: ``start`` plus its index / ``fps`` where a rate is given (a
    video's own), else its own timestamp, else the number its file is named by (e.g. 1718000123.250.png)."""
    if fps:
        return start + frame.index / fps
    if frame.timestamp is not None:
        return start + frame.timestamp
    try:
        return start + float(Path(frame.name).stem)
    except ValueError:
        raise DataError(Path(frame.name), "no time for this frame: name the images by their time in seconds, "
                        "or give the recording's frame rate (--fps)") from None


def label_recording(source: Source, log: JointLog, labeller: RecordingLabeller, out: Path, start: float = 0.0,
                    fps: float | None = None, intrinsics_file: Path = Path("intrinsics"), progress: bool = True
                    ) -> LabelSummary:
    """Write ``source``'s frames that have a joint sample as the split ``out`` (replaced; written into a temporary
    folder first); every label's provenance names its image and the gap to its joint sample. Intrinsics for
    another image size are refused, naming ``intrinsics_file``."""
    if log.angles.shape[1] != labeller.dof:
        raise DataError(log.source, f"{log.angles.shape[1]} joints per row; {labeller.cfg.robot} has {labeller.dof}")
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    meta = DatasetMetadata(robot_type=labeller.cfg.robot, simulated=False, greenscreened=False, generator=GENERATOR,
                           generator_version=__version__, cameras={CAMERA: labeller.k},
                           skeletons={Category.ROBOT.value: labeller.skeleton.name}, occlusion_labelled=True,
                           config_hash=combine(labeller.cfg.model_dump_json(), str(log.source)),
                           settings={"joint_log": str(log.source), "start_s": start, "fps": fps,
                                     "labels": labeller.cfg.model_dump(mode="json")})
    try:
        summary = _write_split(source, log, labeller, tmp, meta, start, fps, intrinsics_file, progress)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)  # an error or Ctrl-C half-way: no half split left behind
        raise
    _swap_in(tmp, out)
    return summary


def _swap_in(new: Path, out: Path) -> None:
    """``new`` becomes ``out``; an existing ``out`` is moved aside first and removed only once ``new`` is in
    place, so at every moment one complete split is there (or, on a crash, the old one beside it)."""
    old = out.with_name(out.name + ".old")
    shutil.rmtree(old, ignore_errors=True)
    if out.exists():
        out.rename(old)
    new.rename(out)
    shutil.rmtree(old, ignore_errors=True)


def _write_split(source: Source, log: JointLog, labeller: RecordingLabeller, tmp: Path, meta: DatasetMetadata,
                 start: float, fps: float | None, intrinsics_file: Path, progress: bool) -> LabelSummary:
    writer = SplitWriter(tmp, meta)
    writer.write_metadata()
    summary, labels = LabelSummary(), []
    pose = Pose.from_matrix(labeller.world_from_camera)
    for frame in tqdm(source, total=source.count, unit="frame", desc="label-recording", disable=not progress):
        summary.frames += 1
        if frame.image is None:
            summary.unreadable += 1
            continue
        if summary.labelled == 0 and summary.no_joints == 0:
            check_intrinsics(labeller.k, frame.image, intrinsics_file)
        t = frame_time(frame, fps, start)
        q = log.nearest(t, labeller.cfg.max_gap_s)
        if q is None:
            summary.no_joints += 1
            continue
        instance, silhouette = labeller.label(q)
        index = summary.labelled
        image, mask = frame_paths(index)
        gap = float(np.min(np.abs(log.times - t)))
        label = FrameLabel(frame=index, camera=CAMERA, image=image, mask=mask, timestamp=t, camera_pose=pose,
                           instances=[instance] if instance.box is not None or any(
                               k.visibility != Visibility.OUTSIDE for k in instance.keypoints) else [],
                           provenance={"image": frame.name, "gap_s": round(gap, 6)})
        writer.write_frame(label, frame.image, silhouette.astype(np.uint8))
        labels.append(label)
        summary.labelled += 1
    writer.write_manifest(labels)
    return summary
