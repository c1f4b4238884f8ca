"""The exported paths (ONNX Runtime, OpenVINO) give what eager torch gives, within their arithmetic's rounding,
and are never stale."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from ropose.detect.predict import Detector
from ropose.exported import SOURCE_KEY, OpenVinoSession, read_stamp
from ropose.pose.predict import PoseEstimator
from ropose.runtime import auto_threads, resolve_runtime
from tests.helpers import tiny_model_files

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return tiny_model_files(tmp_path_factory.mktemp("models"))


def _images() -> list[np.ndarray]:
    rng = np.random.default_rng(3)
    return [rng.integers(0, 255, (120, 160, 3), dtype=np.uint8), rng.integers(0, 255, (200, 90, 3), dtype=np.uint8)]


def test_pose_keypoints_match_eager_within_a_hundredth_of_a_pixel(files: tuple[Path, Path]) -> None:
    _, pose = files
    boxes = [np.array([[10, 10, 80, 90.0], [40, 20, 150, 110]]), np.array([[5, 30, 85, 190.0]])]
    eager = PoseEstimator.load(pose, "cpu", bf16=False).keypoints(_images(), boxes)
    onnx = PoseEstimator.load(pose, "cpu", runtime="onnx").keypoints(_images(), boxes)
    for a, b in zip(eager, onnx, strict=True):
        assert np.abs(a[..., :2] - b[..., :2]).max() < 0.01 and np.abs(a[..., 2] - b[..., 2]).max() < 1e-4


def test_detector_boxes_match_eager_at_every_view_and_size(files: tuple[Path, Path]) -> None:
    detector, _ = files
    for single in (True, False):
        eager = Detector.load(detector, "cpu", bf16=False, single_view=single).predict(_images())
        onnx = Detector.load(detector, "cpu", single_view=single, runtime="onnx").predict(_images())
        for a, b in zip(eager, onnx, strict=True):
            assert len(a) == len(b) > 0 and (a.categories == b.categories).all()
            assert np.abs(a.boxes - b.boxes).max() < 0.05 and np.abs(a.scores - b.scores).max() < 1e-4


@pytest.mark.parametrize("bf16", [False, True])
def test_openvino_gives_what_eager_gives(files: tuple[Path, Path], bf16: bool) -> None:
    detector, pose = files
    boxes = [np.array([[10, 10, 80, 90.0], [40, 20, 150, 110]]), np.array([[5, 30, 85, 190.0]])]
    eager = PoseEstimator.load(pose, "cpu", bf16=False).keypoints(_images(), boxes)
    ov = PoseEstimator.load(pose, "cpu", bf16=bf16, runtime="openvino").keypoints(_images(), boxes)
    errors = np.concatenate([np.linalg.norm(a[..., :2] - b[..., :2], axis=-1).ravel()
                             for a, b in zip(eager, ov, strict=True)])
    scores = max(np.abs(a[..., 2] - b[..., 2]).max() for a, b in zip(eager, ov, strict=True))
    if bf16:  # 8 bits of mantissa: an untrained network's flat heatmaps let a few peaks move a cell
        assert np.quantile(errors, 0.9) < 0.5 and scores < 0.05, (np.quantile(errors, [0.5, 0.9, 1]), scores)
    else:
        assert errors.max() < 0.01 and scores < 1e-4
    found = Detector.load(detector, "cpu", bf16=False, single_view=True).predict(_images())
    ov_found = Detector.load(detector, "cpu", bf16=bf16, single_view=True, runtime="openvino").predict(_images())
    for a, b in zip(found, ov_found, strict=True):
        assert len(a) == len(b) > 0
        if not bf16:
            assert (a.categories == b.categories).all() and np.abs(a.boxes - b.boxes).max() < 0.05
            continue
        # bf16 rounds an untrained detector's near-tied scores (0.530 vs 0.531) into another order: match as sets
        apart = np.abs(a.boxes[:, None] - b.boxes[None]).max(-1) + 1e9 * (a.categories[:, None] != b.categories[None])
        assert apart.min(axis=1).max() < 2.0, apart.min(axis=1)


def test_a_changed_checkpoint_is_exported_again(files: tuple[Path, Path], tmp_path: Path) -> None:
    pose = tmp_path / "pose.pt"
    shutil.copy(files[1], pose)
    first = PoseEstimator.load(pose, runtime="onnx").model.path  # type: ignore[union-attr]
    key = read_stamp(first, SOURCE_KEY)
    assert key and first.name == f"pose-{key}.onnx"
    state = torch.load(pose, weights_only=False)
    next(iter(state["model"].values())).add_(1.0)  # retrained
    torch.save(state, pose)
    onnx = PoseEstimator.load(pose, runtime="onnx").model.path  # type: ignore[union-attr]
    assert onnx != first and read_stamp(onnx, SOURCE_KEY) not in (None, key)
    onnx.write_bytes(b"not onnx")  # a broken file is replaced, not run
    assert PoseEstimator.load(pose, runtime="onnx").model.path == onnx  # type: ignore[union-attr]
    assert read_stamp(onnx, SOURCE_KEY) == onnx.stem.split("-")[-1]


def test_the_export_is_of_the_weights_loaded_not_of_a_file_replaced_since(files: tuple[Path, Path],
                                                                           tmp_path: Path) -> None:
    """A `dvc repro` that replaces model.pt while `ropose run` starts: the old weights were cached under the new
    file's hash, and every later run of the new checkpoint ran them."""
    from ropose.exported import onnx_pose_model
    from ropose.pose.model import load_pose_checkpoint, pose_model_from_state

    pose = tmp_path / "pose.pt"
    shutil.copy(files[1], pose)
    model, cfg = pose_model_from_state(load_pose_checkpoint(pose))
    state = torch.load(pose, weights_only=False)
    next(iter(state["model"].values())).add_(0.5)
    torch.save(state, pose)  # replaced after the weights were read, before the export
    net = onnx_pose_model(model.eval(), cfg.input_size, pose)
    x = torch.rand(2, 3, *cfg.input_size)
    with torch.no_grad():
        assert (net(x) - model(x)).abs().max() < 1e-4  # the export is of the weights in hand
        fresh = PoseEstimator.load(pose, runtime="onnx", bf16=False)
        eager = PoseEstimator.load(pose, runtime="torch", bf16=False, device="cpu")
        assert fresh.model.path != net.path  # type: ignore[union-attr]
        assert (fresh.model(x) - eager.model(x.contiguous(memory_format=torch.channels_last))).abs().max() < 1e-4


def test_the_models_folder_is_never_written(files: tuple[Path, Path], tmp_path: Path) -> None:
    # a DVC out (a new file there makes `dvc repro` retrain it), or shipped read-only
    folder = tmp_path / "models"
    folder.mkdir()
    for f in files:
        shutil.copy(f, folder / f.name)
    folder.chmod(0o555)
    try:
        Detector.load(folder / files[0].name, runtime="openvino")
        PoseEstimator.load(folder / files[1].name, runtime="auto", device="cpu")
        assert sorted(p.name for p in folder.iterdir()) == sorted(f.name for f in files)
    finally:
        folder.chmod(0o755)


def test_auto_is_an_exported_runtime_on_the_cpu_and_torch_on_cuda(monkeypatch: pytest.MonkeyPatch) -> None:
    assert resolve_runtime("auto", "cpu") == "openvino"  # installed with ropose
    assert resolve_runtime("onnx", "cpu") == "onnx"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_runtime("auto", "auto") == "torch"


@pytest.mark.skipif(auto_threads() < 2, reason="one core: every session takes them all")
def test_an_openvino_session_on_fewer_threads_than_the_cores_is_not_pinned(files: tuple[Path, Path]) -> None:
    # the app's pipeline runs two sessions at once on half the threads each: pinned, both sat on one core
    _, pose = files
    onnx = PoseEstimator.load(pose, runtime="onnx").model.path  # type: ignore[union-attr]  # the exported file
    threads = torch.get_num_threads()
    try:
        pinned = {}
        for count in (auto_threads(), 1):
            torch.set_num_threads(count)
            pinned[count] = OpenVinoSession(onnx, False).compiled.get_property("ENABLE_CPU_PINNING")
    finally:
        torch.set_num_threads(threads)
    assert pinned == {auto_threads(): True, 1: False}


def test_the_cache_drops_files_unused_for_a_month_when_it_writes_one(files: tuple[Path, Path], tmp_path: Path) -> None:
    import os
    import time

    pose = tmp_path / "pose.pt"
    shutil.copy(files[1], pose)
    used = PoseEstimator.load(pose, runtime="onnx").model.path  # type: ignore[union-attr]
    folder, month = used.parent, 31 * 86400
    stale, recent = folder / "old-model-0.onnx", folder / "other-model-1.onnx"
    for path in (stale, recent):
        path.write_bytes(b"an export of an earlier model")
    os.utime(stale, (time.time() - month, time.time() - month))
    os.utime(recent, (time.time() - 3600, time.time() - month))  # written a month ago, used an hour ago
    os.utime(used, (time.time() - month, time.time() - month))
    assert PoseEstimator.load(pose, runtime="onnx").model.path == used  # type: ignore[union-attr]
    assert used.stat().st_atime > time.time() - 60  # its use recorded, its write time kept
    assert used.stat().st_mtime < time.time() - month + 60
    state = torch.load(pose, weights_only=False)
    next(iter(state["model"].values())).add_(0.25)  # retrained (unlike elsewhere here): a new export, the cache pruned
    torch.save(state, pose)
    PoseEstimator.load(pose, runtime="onnx")
    assert not stale.exists() and recent.exists() and used.exists()
