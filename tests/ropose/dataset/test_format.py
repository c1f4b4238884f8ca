"""The project's dataset format: round trip, and errors that name the file and field."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ropose.dataset import DatasetMetadata, SplitWriter, open_split
from ropose.errors import DataError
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

K = CameraIntrinsics(width=8, height=6, fx=10.0, fy=10.0, cx=3.5, cy=2.5)


def _label(index: int) -> FrameLabel:
    kp = [KeypointLabel(name=f"J{i}", u=1.0 + i * 0.5, v=2.0, visibility=Visibility.VISIBLE, world=[0, 0, i],
                        camera=[0.1, 0, 2]) for i in range(7)]
    inst = InstanceLabel(instance_id=1, category=Category.ROBOT, model="ur10", skeleton="arm7",
                         box=Box(x0=1, y0=1, x1=5, y1=4), keypoints=kp, joint_positions=[0.0] * 6)
    return FrameLabel(frame=index, camera="cam0", image=f"rgb/{index:06d}.png", mask=f"mask/{index:06d}.png",
                      camera_pose=Pose.from_matrix(np.eye(4)), instances=[inst])


def _write(root: Path, n: int = 2) -> None:
    meta = DatasetMetadata(robot_type="ur10", simulated=True, greenscreened=True, generator="test",
                           generator_version="0", cameras={"cam0": K}, skeletons={"robot": "arm7"})
    writer = SplitWriter(root, meta)
    writer.write_metadata()
    labels = [_label(i) for i in range(n)]
    for lab in labels:
        writer.write_frame(lab, np.full((6, 8, 3), 7, np.uint8), np.ones((6, 8), np.uint8))
    writer.write_manifest(labels)


def test_round_trip(tmp_path: Path) -> None:
    _write(tmp_path)
    reader = open_split(tmp_path)
    frames = list(reader)
    assert len(reader) == 2 and [f.label for f in frames] == [_label(0), _label(1)]
    assert frames[0].rgb().shape == (6, 8, 3) and int(frames[0].rgb()[0, 0, 0]) == 7
    assert frames[0].mask() is not None
    raw = json.loads((tmp_path / "cam0/labels/000000.json").read_text())
    assert isinstance(raw["instances"][0]["keypoints"][0]["u"], float)  # numbers as numbers
    assert raw["instances"][0]["keypoints"][0]["visibility"] == 2


def test_corrupt_label_names_file_and_field(tmp_path: Path) -> None:
    _write(tmp_path)
    path = tmp_path / "cam0/labels/000001.json"
    data = json.loads(path.read_text())
    data["instances"][0]["keypoints"][3]["u"] = "left"
    path.write_text(json.dumps(data))
    with pytest.raises(DataError) as err:
        open_split(tmp_path).frame("cam0", 1)
    assert "000001.json" in str(err.value) and "instances.0.keypoints.3.u" in str(err.value)


@pytest.mark.parametrize("bad", ["NaN", "Infinity", "-Infinity"])
def test_a_non_finite_number_in_a_label_names_file_and_field(tmp_path: Path, bad: str) -> None:
    _write(tmp_path)
    path = tmp_path / "cam0/labels/000001.json"
    text = json.dumps(json.loads(path.read_text()), indent=1)
    data = json.loads(text)
    data["instances"][0]["keypoints"][2]["v"] = "@@"
    path.write_text(json.dumps(data).replace('"@@"', bad))  # as Python's json writes a NaN
    with pytest.raises(DataError) as err:
        open_split(tmp_path).frame("cam0", 1)
    assert "000001.json" in str(err.value) and "instances.0.keypoints.2.v" in str(err.value)
    assert "finite" in str(err.value)


def test_unknown_label_key_is_an_error(tmp_path: Path) -> None:
    _write(tmp_path)
    path = tmp_path / "cam0/labels/000000.json"
    data = json.loads(path.read_text())
    data["colour"] = "red"
    path.write_text(json.dumps(data))
    with pytest.raises(DataError, match="colour"):
        open_split(tmp_path).frame("cam0", 0)


def test_truncated_json_and_bad_image(tmp_path: Path) -> None:
    _write(tmp_path)
    (tmp_path / "cam0/labels/000000.json").write_text('{"frame": 0,')
    with pytest.raises(DataError, match="not valid JSON"):
        open_split(tmp_path).frame("cam0", 0)
    (tmp_path / "cam0/rgb/000001.png").write_bytes(b"not a png")
    with pytest.raises(DataError, match=r"000001\.png: not a readable image"):
        open_split(tmp_path).frame("cam0", 1).rgb()


def test_unfinished_split_is_refused(tmp_path: Path) -> None:
    _write(tmp_path)
    (tmp_path / "manifest.json").unlink()
    with pytest.raises(DataError, match="never finished"):
        open_split(tmp_path)
    assert len(open_split(tmp_path, require_complete=False)) == 2


def test_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(DataError, match="does not exist"):
        open_split(tmp_path / "nope")
