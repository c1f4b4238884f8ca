"""OriginalSplitReader against a small set written the way the original RoPose tools wrote it."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from ropose.dataset.original import OriginalSplitReader
from ropose.dataset.reader import open_split
from ropose.errors import DataError
from ropose.geometry import F64, quat_xyzw_to_matrix, transform_points
from ropose.skeleton import UR_KEYPOINT_LINKS
from ropose.structures import Box, Category, Visibility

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


@pytest.fixture
def original_set(tmp_path: Path) -> tuple[Path, dict[int, dict[str, F64]]]:
    root = tmp_path / "set"
    return root, write_original_set(root)


def _edit_json(path: Path, edit: Any) -> None:
    data = json.loads(path.read_text(encoding="utf-8"))
    edit(data)
    path.write_text(json.dumps(data), encoding="utf-8")


def test_reader_layout_and_metadata(original_set: tuple[Path, dict[int, dict[str, F64]]]) -> None:
    root, _ = original_set
    reader = OriginalSplitReader(root)
    assert reader.cameras == [CAMERA]
    assert reader.indices(CAMERA) == [3, 10]
    assert len(reader) == 2 and len(list(reader)) == 2
    meta = reader.metadata
    assert (meta.robot_type, meta.simulated, meta.greenscreened) == ("ur10", True, False)
    assert meta.generator == "ropose-original" and meta.occlusion_labelled is False
    assert meta.skeletons == {"robot": "arm7"}
    intr = meta.cameras[CAMERA]
    assert (intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy) == (
        WIDTH,
        HEIGHT,
        60.0,
        61.0,
        40.5,
        29.5,
    )
    assert intr.distortion == [0.0] * 5

    frame = reader.frame(CAMERA, 10)
    assert frame.image_path == root / CAMERA / "rgb" / "10.png" and frame.mask_path is None
    assert frame.rgb().shape == (HEIGHT, WIDTH, 3) and frame.mask() is None
    label = frame.label
    assert (label.frame, label.camera, label.image, label.sequence) == (10, CAMERA, "rgb/10.png", None)
    assert label.timestamp == pytest.approx(1549459010.658504559)
    (robot,) = label.instances
    assert (robot.instance_id, robot.category, robot.model, robot.skeleton) == (
        1,
        Category.ROBOT,
        "ur10",
        "arm7",
    )
    assert [k.name for k in robot.keypoints] == [f"J{i}" for i in range(7)]


def test_keypoints_equal_cv2_projection(original_set: tuple[Path, dict[int, dict[str, F64]]]) -> None:
    root, written = original_set
    for frame in OriginalSplitReader(root):
        points = written[frame.label.frame]["camera"]
        expected, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, None)
        np.testing.assert_allclose(frame.label.instances[0].uv(), expected.reshape(-1, 2), atol=1e-9)


def test_joints_equal_the_transforms_files(original_set: tuple[Path, dict[int, dict[str, F64]]]) -> None:
    root, written = original_set
    for frame in OriginalSplitReader(root):
        robot = frame.label.instances[0]
        np.testing.assert_array_equal(robot.joints_world(), written[frame.label.frame]["world"])
        np.testing.assert_array_equal(robot.joints_camera(), written[frame.label.frame]["camera"])


def test_camera_pose_maps_camera_joints_onto_world(
    original_set: tuple[Path, dict[int, dict[str, F64]]],
) -> None:
    root, _ = original_set
    for frame in OriginalSplitReader(root):
        robot = frame.label.instances[0]
        world_from_camera = frame.label.camera_pose.matrix()
        np.testing.assert_allclose(
            transform_points(world_from_camera, robot.joints_camera()), robot.joints_world(), atol=1e-6
        )
        np.testing.assert_allclose(world_from_camera[:3, 3], T_WORLD_CAM, atol=1e-6)


def test_redundant_is_parsed(original_set: tuple[Path, dict[int, dict[str, F64]]]) -> None:
    root, _ = original_set
    reader = OriginalSplitReader(root)
    assert {i: reader.frame(CAMERA, i).label.redundant for i in reader.indices(CAMERA)} == FRAMES


def test_real_booleans_are_accepted(original_set: tuple[Path, dict[int, dict[str, F64]]]) -> None:
    root, _ = original_set
    _edit_json(root / CAMERA / "transforms" / "dataset_3.json", lambda d: d.update(redundant=True))
    assert OriginalSplitReader(root).frame(CAMERA, 3).label.redundant is True


def test_visibility_and_box(original_set: tuple[Path, dict[int, dict[str, F64]]]) -> None:
    root, _ = original_set
    reader = OriginalSplitReader(root)
    assert (reader.frame(CAMERA, 3).label.instances[0].visibility() == Visibility.VISIBLE).all()
    robot = reader.frame(CAMERA, 10).label.instances[0]
    assert robot.visibility().tolist() == [Visibility.VISIBLE] * 6 + [Visibility.OUTSIDE]
    assert robot.keypoints[6].u >= WIDTH
    assert robot.box == Box.from_points(robot.uv()[:6])


def test_open_split_detects_the_original_format(original_set: tuple[Path, dict[int, dict[str, F64]]]) -> None:
    root, _ = original_set
    reader = open_split(root)
    assert isinstance(reader, OriginalSplitReader)
    assert len(reader) == 2


def test_corrupt_value_names_file_and_field(original_set: tuple[Path, dict[int, dict[str, F64]]]) -> None:
    root, _ = original_set
    path = root / CAMERA / "transforms" / "dataset_10.json"
    _edit_json(path, lambda d: d["wrist_2_link"]["translation"].update(y="abc"))
    reader = OriginalSplitReader(root)
    reader.frame(CAMERA, 3)  # the other frame is fine
    with pytest.raises(DataError) as err:
        reader.frame(CAMERA, 10)
    assert err.value.path == path and err.value.field == "wrist_2_link.translation.y"
    assert str(path) in str(err.value) and "wrist_2_link.translation.y" in str(err.value)
    assert "abc" in str(err.value)


def test_missing_link_names_file_and_link(original_set: tuple[Path, dict[int, dict[str, F64]]]) -> None:
    root, _ = original_set
    path = root / "world_transforms" / "dataset_3.json"
    _edit_json(path, lambda d: d.pop("forearm_link"))
    with pytest.raises(DataError) as err:
        OriginalSplitReader(root).frame(CAMERA, 3)
    assert err.value.path == path and err.value.field == "forearm_link"


def test_missing_transforms_file_is_named(original_set: tuple[Path, dict[int, dict[str, F64]]]) -> None:
    root, _ = original_set
    path = root / CAMERA / "transforms" / "dataset_10.json"
    path.unlink()
    with pytest.raises(DataError) as err:
        OriginalSplitReader(root)
    assert err.value.path == path and str(path) in str(err.value)


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (lambda d: d.pop("K"), "K"),
        (lambda d: d.update(K="[1.0, 2.0]"), "K"),
        (lambda d: d.update(width="wide"), "width"),
    ],
)
def test_bad_camera_info_names_the_field(
    original_set: tuple[Path, dict[int, dict[str, F64]]], edit: Any, field: str
) -> None:
    root, _ = original_set
    path = root / CAMERA / "CameraInfo.json"
    _edit_json(path, edit)
    with pytest.raises(DataError) as err:
        OriginalSplitReader(root)
    assert err.value.path == path and err.value.field == field
