"""The int8 networks: calibrated on recorded inputs, close to fp32, cached by calibration, never stale."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime
import pytest
import torch

from ropose.app.config import AppConfig
from ropose.app.source import SourceFrame
from ropose.app.stream import Models, StreamApp
from ropose.errors import RoposeError
from ropose.exported import exported_nets, read_stamp
from ropose.pose.predict import PoseEstimator
from ropose.quantize import CALIBRATION_KEY, calibration_digest, int8_path, quantize, to_int8
from ropose.track.config import TrackerConfig
from tests.helpers import tiny_model_files

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return tiny_model_files(tmp_path_factory.mktemp("models"))


def _crops(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, (120, 160, 3), dtype=np.uint8) for _ in range(n)]


BOXES = [np.array([[10, 10, 80, 90.0], [40, 20, 150, 110]])]


@pytest.fixture(scope="module")
def pose_file(files: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The tiny pose network with its last layer scaled up: an untrained one's maps are ~1e-8, all rounding."""
    import torch

    state = torch.load(files[1], weights_only=False)
    for name in ("final.weight", "final.bias"):
        state["model"][name] = torch.randn_like(state["model"][name]) * 0.5
    path = tmp_path_factory.mktemp("scaled") / "pose.pt"
    torch.save(state, path)
    return path


def _inputs(pose: PoseEstimator, n: int, seed: int = 9) -> list[torch.Tensor]:
    rng = np.random.default_rng(seed)
    return [torch.from_numpy(rng.normal(0, 1, (2, 3, *pose.cfg.input_size)).astype(np.float32)) for _ in range(n)]


@pytest.mark.parametrize("runtime", ["onnx", "openvino"])
def test_the_int8_pose_network_gives_what_fp32_gives_within_its_steps(pose_file: Path, runtime: str) -> None:
    pose = PoseEstimator.load(pose_file, "cpu", bf16=False, runtime=runtime)
    (net,) = exported_nets(pose.model)
    fp32_maps = [pose.model(x) for x in _inputs(pose, 3)]
    net.record(6)
    for x in _inputs(pose, 8, seed=1):  # recorded as the pose network runs: the first 6
        pose.model(x)
    recorded = list(net.session.inputs)
    path = to_int8(net)
    assert len(recorded) == 6 and "int8" in path.name
    assert read_stamp(path, CALIBRATION_KEY) == calibration_digest(recorded)
    assert isinstance(net.session, onnxruntime.InferenceSession)  # int8 on ONNX Runtime, whatever ran fp32
    for a, b in zip(fp32_maps, [pose.model(x) for x in _inputs(pose, 3)], strict=True):
        error, spread = float((a - b).abs().max()), float(a.abs().max())
        assert 0 < error < 0.05 * spread, (error, spread)  # another arithmetic, a few of its 255 steps off


def test_the_same_inputs_give_the_cached_file_and_other_inputs_another(files: tuple[Path, Path]) -> None:
    pose = PoseEstimator.load(files[1], "cpu", runtime="onnx")
    (net,) = exported_nets(pose.model)
    inputs = [x.numpy() for x in _inputs(pose, 4)]
    first = quantize(net.path, inputs)
    stamp = first.stat().st_mtime_ns
    assert quantize(net.path, inputs) == first and first.stat().st_mtime_ns == stamp  # found, not rewritten
    assert int8_path(net.path, inputs[:2]) != first  # other frames, another calibration: another file
    first.write_bytes(b"truncated")  # a broken file is quantised again, not run
    assert quantize(net.path, inputs) == first and read_stamp(first, CALIBRATION_KEY) == calibration_digest(inputs)


def test_bad_calibration_inputs_are_refused_by_name(files: tuple[Path, Path]) -> None:
    pose = PoseEstimator.load(files[1], "cpu", runtime="onnx")
    (net,) = exported_nets(pose.model)
    with pytest.raises(RoposeError, match="no inputs recorded"):
        quantize(net.path, [])
    bad = np.full((1, 3, *pose.cfg.input_size), np.nan, np.float32)
    with pytest.raises(RoposeError, match=f"{net.path.name}.*NaN"):
        quantize(net.path, [bad])
    with pytest.raises(RoposeError, match="nothing recorded"):
        to_int8(net)


def test_the_app_quantises_each_network_after_its_calibration_inputs(files: tuple[Path, Path]) -> None:
    detector, pose = files
    cfg = AppConfig(bf16=False, runtime="onnx", int8=True, calibration_frames=2)
    app = StreamApp(Models.load(detector, [pose], cfg, "cpu"), cfg, TrackerConfig(confirm_hits=1))
    results = []
    for i, image in enumerate(_crops(3)):
        results.append(app.process(SourceFrame(i, f"f{i}", image, "0")))
        assert len(app.int8_files) == (2 if i >= 1 else 0)  # one input a frame each: the detector's, the pose's
    assert app.calibrating == [] and all(len(r.instances["robot"]) for r in results)
    assert all(r.instances["robot"].keypoints.shape[1:] == (7, 3) for r in results)  # type: ignore[union-attr]
    with pytest.raises(ValueError, match=r"app\.int8 needs an exported runtime"):
        Models.load(detector, [pose], AppConfig(bf16=False, runtime="torch", int8=True), "cpu")
