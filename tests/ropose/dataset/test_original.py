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
from ropose.geometry import F64, transform_points
from ropose.structures import Box, Category, Visibility
from tests.helpers import CAMERA, FRAMES, HEIGHT, T_WORLD_CAM, WIDTH, K, write_original_set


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


def test_a_missing_camera_info_names_both_places_looked_in(original_set: tuple[Path, dict[int, dict[str, F64]]]
                                                            ) -> None:
    root, _ = original_set
    (root / CAMERA / "CameraInfo.json").rename(root / CAMERA / "rgb" / "CameraInfo.json")
    OriginalSplitReader(root)  # the place beside the images is accepted
    (root / CAMERA / "rgb" / "CameraInfo.json").unlink()
    with pytest.raises(DataError, match=rf"{CAMERA}/CameraInfo\.json: camera info is missing \(looked here and at "
                       rf".*{CAMERA}/rgb/CameraInfo\.json\)"):
        OriginalSplitReader(root)
