"""Small, real configurations and data sets for tests (the one place tests share builders)."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ropose.geometry import F64, quat_xyzw_to_matrix
from ropose.sim.config import SimConfig
from ropose.skeleton import UR_KEYPOINT_LINKS
from ropose.structures import CameraIntrinsics


def small_sim_config(**update: object) -> SimConfig:
    """A 160x120 TinyRenderer config with a few frames: real rendering, test-sized."""
    base = SimConfig(
        intrinsics=CameraIntrinsics(width=160, height=120, fx=131.25, fy=131.25, cx=79.5, cy=59.5),
        renderer="tiny",
        workers=1,
        splits={"train": 4},
    )
    data = base.model_dump()
    data["sequences"].update(count=1, frames=12)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(value)
        else:
            data[key] = value
    return SimConfig.model_validate(data)


# --- an interrupted training -------------------------------------------------------------------
class Interrupted(Exception):
    """Raised from on_epoch, which runs after last.pt is written: a kill right after epoch 0's checkpoint."""


def stop_after_first_epoch(epoch: object) -> None:
    raise Interrupted


class KilledAtItem:
    """A training set that raises `Interrupted` at its ``calls``-th item: a kill in the middle of an epoch (load
    with ``workers: 0``, so the count is the loop's)."""

    def __init__(self, base: Any, calls: int) -> None:
        self.base, self.left = base, calls

    def set_epoch(self, epoch: int) -> None:
        self.base.set_epoch(epoch)

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> Any:
        self.left -= 1
        if self.left <= 0:
            raise Interrupted
        return self.base[i]


def assert_resume_is_exact(train: Any, weights: Any, tmp_path: Path) -> None:
    """``train(out, resume, on_epoch)`` run through, and stopped after its first checkpoint then resumed: the same
    last.pt weights (``weights(path)``, tensor for tensor) and every epoch's validation metrics."""
    import torch

    full = train(tmp_path / "full", False, None)
    try:
        train(tmp_path / "cut", False, stop_after_first_epoch)
        raise AssertionError("the run was not interrupted")
    except Interrupted:
        resumed = train(tmp_path / "cut", True, None)
    a, b = weights(tmp_path / "full" / "last.pt"), weights(tmp_path / "cut" / "last.pt")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert [e.val for e in resumed.epochs] == [e.val for e in full.epochs]


# --- a small set in the original RoPose format, written the way its tools wrote it ---------------
CAMERA = "depthcam1"
WIDTH, HEIGHT = 80, 60
K = np.array([[60.0, 0.0, 40.5], [0.0, 61.0, 29.5], [0.0, 0.0, 1.0]])
FRAMES = {3: False, 10: True}  # frame number -> redundant; 10 sorts before 3 as text


def _qmul(a: F64, b: F64) -> F64:
    """Hamilton product of xyzw quaternions."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ]
    )


def _qconj(q: F64) -> F64:
    return np.array([-q[0], -q[1], -q[2], q[3]])


def _qaxis(axis: tuple[float, float, float], angle: float) -> F64:
    return np.array([*(np.sin(angle / 2) * np.asarray(axis)), np.cos(angle / 2)])


# The camera stands 2 m in front of the robot looking along world +y, yawed by 10 degrees.
Q_WORLD_CAM = _qmul(_qaxis((0, 0, 1), np.radians(10)), _qaxis((1, 0, 0), -np.pi / 2))
T_WORLD_CAM = np.array([0.05, -2.0, 0.5])


def _s(x: float) -> str:
    # Every value is a string; repr keeps full precision so the test tolerances stay tight.
    return repr(float(x))


def _pose_json(t: F64, q: F64) -> dict[str, Any]:
    return {
        "translation": {"x": _s(t[0]), "y": _s(t[1]), "z": _s(t[2])},
        "rotation": {"x": _s(q[0]), "y": _s(q[1]), "z": _s(q[2]), "w": _s(q[3])},
    }


def _world_links(index: int, rng: np.random.Generator) -> list[tuple[F64, F64]]:
    """(origin, quaternion) of the seven links in the world; frame 10 swings the tool out of view."""
    base = np.array([0.1, 0.2, 0.0])
    origins = [base + np.array([0.05 * i, 0.02 * i, 0.12 * i]) for i in range(7)]
    if index == 10:
        origins[6] = base + np.array([3.0, 0.0, 0.3])  # far right of the image
    quats = [q / np.linalg.norm(q) for q in rng.normal(size=(7, 4))]
    quats[0] = _qaxis((0, 0, 1), np.radians(30))  # a base that is not the world origin
    return list(zip(origins, quats, strict=True))


def _to_camera(origin: F64, quat: F64) -> tuple[F64, F64]:
    r_world_cam = quat_xyzw_to_matrix(Q_WORLD_CAM)
    return r_world_cam.T @ (origin - T_WORLD_CAM), _qmul(_qconj(Q_WORLD_CAM), quat)


def _transforms_json(links: list[tuple[F64, F64]], ros_time: str, redundant: bool) -> dict[str, Any]:
    out: dict[str, Any] = {"ros_time": ros_time}
    out.update({name: _pose_json(t, q) for name, (t, q) in zip(UR_KEYPOINT_LINKS, links, strict=True)})
    out[f"{CAMERA}_link"] = _pose_json(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))  # ignored extra
    out["redundant"] = "true" if redundant else "false"
    return out


def _write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data), encoding="utf-8")


def write_original_set(root: Path) -> dict[int, dict[str, F64]]:
    """A one-camera, two-frame set in the original layout; returns the joints written per frame."""
    _write_json(root / "metadata.json", {"simulated": "true", "greenscreened": False, "robotType": "UR10"})
    cam_dir = root / CAMERA
    flat_k = ", ".join(f"{v:.6f}" for v in K.ravel())
    flat_p = ", ".join(f"{v:.6f}" for v in np.hstack([K, np.zeros((3, 1))]).ravel())
    _write_json(
        cam_dir / "CameraInfo.json",
        {
            "CameraName": CAMERA,
            "D": "[0.000000, 0.000000, 0.000000, 0.000000, 0.000000]",
            "K": f"[{flat_k}]",
            "R": "[1.000000, 0.000000, 0.000000, 0.000000, 1.000000, 0.000000, 0.000000, 0.000000, 1.000000]",
            "P": f"[{flat_p}]",
            "width": str(WIDTH),
            "height": str(HEIGHT),
            "binning_x": "0",
            "binning_y": "0",
        },
    )
    rng = np.random.default_rng(7)
    written: dict[int, dict[str, F64]] = {}
    for index, redundant in FRAMES.items():
        world = _world_links(index, rng)
        camera = [_to_camera(t, q) for t, q in world]
        ros_time = f"15494590{index:02d}.658504559"
        _write_json(
            root / "world_transforms" / f"dataset_{index}.json", _transforms_json(world, ros_time, redundant)
        )
        _write_json(
            cam_dir / "transforms" / f"dataset_{index}.json", _transforms_json(camera, ros_time, redundant)
        )
        (cam_dir / "rgb").mkdir(parents=True, exist_ok=True)
        assert cv2.imwrite(
            str(cam_dir / "rgb" / f"{index}.png"), np.full((HEIGHT, WIDTH, 3), 20 * index, np.uint8)
        )
        written[index] = {
            "world": np.stack([t for t, _ in world]),
            "camera": np.stack([t for t, _ in camera]),
        }
    return written


def tiny_model_files(folder: Path, seed: int = 0) -> tuple[Path, Path]:
    """An untrained small detector (cut at score 0: it reports its top boxes) and robot pose network as the
    model files the application loads; real networks, real files, seconds to build."""
    import torch

    from ropose.detect.config import DetectorConfig
    from ropose.detect.model import KIND as DETECTOR_KIND
    from ropose.detect.model import build_detector
    from ropose.detect.thresholds import export_detector
    from ropose.pose.config import PoseModelConfig
    from ropose.pose.model import KIND as POSE_KIND
    from ropose.pose.model import PoseCard, build_pose_model, checkpoint_config
    from ropose.pose.train import export_pose_model
    from ropose.training import save_checkpoint

    folder.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    det_cfg = DetectorConfig(input_size=(96, 128), fpn_channels=64, max_detections=6, flip_test=False,
                             test_scales=[])
    detector = build_detector(det_cfg)
    with torch.no_grad():  # every location claims a robot box of a few strides around it, whatever the image
        detector.head.regression_head.bbox_reg.weight.zero_()
        detector.head.regression_head.bbox_reg.bias.fill_(2.0)
        detector.head.classification_head.cls_logits.weight.zero_()
        detector.head.classification_head.cls_logits.bias.copy_(torch.tensor([-9.0, 0.0, -3.0]))
    save_checkpoint(folder / "det_best.pt", detector, None, 0, DETECTOR_KIND, det_cfg.model_dump())
    export_detector(folder / "det_best.pt", folder / "detector.pt", {"robot": 0.0, "person": 0.0},
                    single_view={"robot": 0.0, "person": 0.0})
    pose_cfg = PoseModelConfig(input_size=(64, 64), deconv_channels=32)
    save_checkpoint(folder / "pose_best.pt", build_pose_model(pose_cfg), None, 0, POSE_KIND,
                    checkpoint_config(pose_cfg))
    export_pose_model(folder / "pose_best.pt", folder / "pose.pt", PoseCard())
    return folder / "detector.pt", folder / "pose.pt"


# --- a recording of a (simulated) real robot ------------------------------------------------------------
def write_simulated_recording(root: Path) -> Path:
    """seq_0 of a small simulation as a user would have it: images named by their time, the controller's
    joint log (its clock 4 ms off), the intrinsics, and the camera's true pose as a calibration file."""
    from ropose.dataset import open_split
    from ropose.sim.recorder import generate
    from ropose.structures import Category

    generate(small_sim_config(splits={}, sequences={"count": 1, "frames": 6}, humans={"count": [0, 0]}), root / "sim")
    seq = open_split(root / "sim/seq_0")
    (root / "images").mkdir()
    rows = []
    for f in seq:
        t = f.label.timestamp
        cv2.imwrite(str(root / "images" / f"{t:.3f}.png"), cv2.cvtColor(f.rgb(), cv2.COLOR_RGB2BGR))
        rows.append([t + 0.004, *f.label.instances_of(Category.ROBOT)[0].joint_positions])
    with (root / "joints.csv").open("w", newline="") as fh:
        csv.writer(fh).writerows([["time", *(f"q{i}" for i in range(6))], *rows])
    (root / "intrinsics.json").write_text(seq.metadata.cameras["cam0"].model_dump_json())
    pose = np.linalg.inv(next(iter(seq)).label.camera_pose.matrix())
    (root / "calibration.json").write_text(json.dumps({"camera_from_base": pose.tolist()}))
    return root
