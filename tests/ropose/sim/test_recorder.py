"""Determinism, resume, sequences, and bad input of the simulated data generator."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from ropose.dataset import open_split
from ropose.errors import RoposeError
from ropose.sim import recorder
from ropose.sim.recorder import generate
from ropose.sim.robots import ROBOTS, RobotSpec
from tests.helpers import small_sim_config


def _labels(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): p.read_text() for p in sorted(root.rglob("labels/*.json"))}


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_same_seed_same_dataset_any_worker_count(tmp_path: Path) -> None:
    appearance = {"random_colors": 0.5, "textures": 3, "texture_probability": 0.5, "random_light": True}
    cfg = small_sim_config(humans={"count": [1, 1]}, appearance=appearance, splits={"train": 6})
    generate(cfg, tmp_path / "a")
    generate(cfg.model_copy(update={"workers": 2}), tmp_path / "b")
    a, b = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert a.keys() == b.keys()
    assert a == b  # labels, masks and images alike
    generate(cfg.model_copy(update={"seed": 1}), tmp_path / "c")
    assert _labels(tmp_path / "c") != _labels(tmp_path / "a")


def test_interrupted_run_resumes_to_the_same_result(tmp_path: Path) -> None:
    cfg = small_sim_config(splits={"train": 6})
    generate(cfg, tmp_path / "ref")

    seen = 0

    def interrupt_after_three(it, total, desc):  # type: ignore[no-untyped-def]
        nonlocal seen
        for item in it:
            yield item
            seen += 1
            if seen == 3:
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        generate(cfg, tmp_path / "run", progress=interrupt_after_three)
    assert not (tmp_path / "run/train/manifest.json").exists()
    with pytest.raises(RoposeError, match="manifest"):
        open_split(tmp_path / "run/train")
    # a damaged label is redone rather than trusted
    (tmp_path / "run/train/cam0/labels/000000.json").write_text("{broken")
    results = generate(cfg, tmp_path / "run")
    train = next(r for r in results if r.name == "train")
    assert train.reused == 2 and train.rendered == 4
    assert _files(tmp_path / "run") == _files(tmp_path / "ref")
    assert not list((tmp_path / "run").rglob("*.tmp"))


def test_changed_settings_clear_the_split(tmp_path: Path) -> None:
    cfg = small_sim_config()
    generate(cfg, tmp_path)
    results = generate(cfg.model_copy(update={"seed": 5}), tmp_path)
    assert all(r.reused == 0 for r in results)
    results = generate(cfg.model_copy(update={"seed": 5}), tmp_path)
    assert all(r.rendered == 0 for r in results)


def test_sequence_moves_smoothly_with_a_static_camera(tmp_path: Path) -> None:
    cfg = small_sim_config(splits={}, sequences={"count": 1, "frames": 60, "dwell_frames": [3, 5]})
    generate(cfg, tmp_path)
    reader = open_split(tmp_path / "seq_0")
    frames = list(reader)
    assert len(frames) == 60
    poses = {json.dumps(f.label.camera_pose.model_dump()) for f in frames}
    assert len(poses) == 1
    q = np.array([f.label.instances[0].joint_positions for f in frames])
    assert np.abs(np.diff(q, axis=0)).max() <= cfg.sequences.max_joint_step + 1e-9
    redundant = [f.label.redundant for f in frames]
    assert any(redundant) and not redundant[0]
    for prev, cur in itertools.pairwise(frames):
        # the plan's rule: the joints the same to the millimetre (a slow smoothstep end moves less than that)
        same = np.array_equal(np.round(prev.label.instances[0].joints_world(), 3),
                              np.round(cur.label.instances[0].joints_world(), 3))
        assert cur.label.redundant == same
    assert reader.manifest is not None and reader.manifest.redundant_frames == sum(redundant)
    assert [f.label.timestamp for f in frames[:2]] == [0.0, 1 / cfg.sequences.fps]


def test_several_cameras_share_frame_indices(tmp_path: Path) -> None:
    cfg = small_sim_config(cameras_per_scene=2, splits={"train": 2}, sequences={"count": 0})
    generate(cfg, tmp_path)
    reader = open_split(tmp_path / "train")
    assert reader.cameras == ["cam0", "cam1"]
    assert reader.indices("cam0") == reader.indices("cam1") == [0, 1]
    a, b = reader.frame("cam0", 1).label, reader.frame("cam1", 1).label
    assert a.instances[0].joint_positions == b.instances[0].joint_positions
    assert a.camera_pose != b.camera_pose


def test_unwritable_output_folder_is_one_clear_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(RoposeError, match="not writable"):
        generate(small_sim_config(), blocker / "out")


def test_missing_urdf_is_one_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(ROBOTS, "ghost", RobotSpec("ghost", "nowhere/ghost.urdf", ROBOTS["ur10"].keypoint_links))
    cfg = small_sim_config(robot="ghost")
    with pytest.raises(RoposeError, match="URDF of robot 'ghost' not found"):
        generate(cfg, tmp_path / "out")
    assert not list(tmp_path.rglob("*.json"))


def test_split_metadata_records_renderer_and_seed(tmp_path: Path) -> None:
    generate(small_sim_config(seed=7), tmp_path)
    meta = open_split(tmp_path / "train").metadata
    assert meta.renderer == "tiny" and meta.seed == 7 and meta.simulated and meta.greenscreened
    assert meta.robot_type == "ur10" and meta.cameras["cam0"].width == 160
    assert meta.generator == recorder.GENERATOR
