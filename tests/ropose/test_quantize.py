"""The int8 networks: calibrated on recorded inputs, close to fp32, cached by calibration, never stale."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnxruntime
import pytest
import torch

import ropose.quantize as quantize_module
from ropose.app.config import AppConfig
from ropose.app.source import SourceFrame
from ropose.app.stream import Models, StreamApp
from ropose.errors import RoposeError
from ropose.exported import box_shift, exported_nets, peak_shift, read_stamp
from ropose.pose.predict import PoseEstimator
from ropose.quantize import CALIBRATION_KEY, CheckedSession, calibration_digest, int8_path, quantize, to_int8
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


def _maps(peaks: list[tuple[int, int]], background: tuple[int, int] = (0, 0)) -> np.ndarray:
    """(1, len(peaks) + 1, 16, 12) maps: one peak per joint map, then a background map peaking elsewhere."""
    maps = np.zeros((1, len(peaks) + 1, 16, 12), np.float32)
    for c, (y, x) in enumerate([*peaks, background]):
        maps[0, c, y, x] = 1.0
    return maps


def test_the_pose_check_measures_how_far_the_joint_peaks_move_in_box_diagonals() -> None:
    reference = _maps([(2, 2), (8, 6), (12, 3)])
    diagonal = float(np.hypot(16, 12))
    assert peak_shift(reference, reference, 3) == 0
    assert peak_shift(_maps([(2, 2), (8, 6), (12, 7)]), reference, 3) == 0  # one of three moved: the median is 0
    assert peak_shift(_maps([(2, 6), (12, 6), (12, 3)]), reference, 3) == pytest.approx(4 / diagonal)
    # the background map (after the joints) is not compared, nor a map without a peak (below PEAK_MIN)
    assert peak_shift(_maps([(2, 2), (8, 6), (12, 3)], background=(15, 11)), reference, 3) == 0
    flat = reference.copy()
    flat[0, :2] *= 0.05
    assert peak_shift(_maps([(9, 9), (0, 0), (12, 3)]), flat, 3) == 0
    assert peak_shift(reference, flat * 0, 3) == 0
    # two modes of one height (a symmetric part): int8 taking the other is a tie, not a drift; a lower one is
    twin = reference.copy()
    twin[0, :3, 14, 10] = 0.95
    assert peak_shift(_maps([(14, 10)] * 3), twin, 3) == 0
    twin[0, :3, 14, 10] = 0.6
    assert peak_shift(_maps([(14, 10)] * 3), twin, 3) == pytest.approx(np.hypot(2, 7) / diagonal)  # the median


def test_the_detector_check_measures_how_far_the_confident_boxes_edges_move() -> None:
    logits = np.full((1, 50, 3), -9.0, np.float32)
    logits[0, :5, 1] = 4.0  # five anchors found a robot
    centred = np.full((1, 50, 1), 4.0, np.float32)
    edges = np.full((1, 50, 4), 2.0, np.float32)  # each edge two anchor sizes from the anchor
    reference = [logits, edges, centred]
    assert box_shift(reference, reference) == 0
    moved = edges.copy()
    moved[0, :5] *= 1.1  # the found boxes 10 % larger
    assert box_shift([logits, moved, centred], reference) == pytest.approx(0.1)
    moved = edges.copy()
    moved[0, 5:] *= 3  # anchors that found nothing: not compared
    assert box_shift([logits, moved, centred], reference) == 0
    nothing = [np.full_like(logits, -9.0), edges, centred]  # no anchor confident: its best twenty are compared
    assert box_shift([logits, moved, centred], nothing) == pytest.approx(2.0)


class _Session:
    def __init__(self, out: list[float]) -> None:
        self.out = iter(out)

    def run(self, names: list[str] | None, feeds: dict) -> list[float]:
        return [next(self.out)]


def test_the_check_compares_often_after_the_calibration_then_every_nth_and_drifts_on_two_in_a_row() -> None:
    outputs = [0.0] * 20
    for i, error in ((2, 5), (8, 5), (12, 5), (16, 5)):  # inputs 2, 8, 12 and 16 (counted from 1) off by 5
        outputs[i - 1] = error
    int8, fp32 = _Session(outputs), _Session([0.0] * 20)
    checked = CheckedSession(int8, fp32, lambda a, b: abs(a[0] - b[0]), every=4, tolerance=1.0)
    drifted = []
    for _ in range(20):
        checked.run(None, {"x": None})
        drifted.append(checked.drifted)
    assert checked.errors == [0, 5, 0, 5, 5, 5, 0]  # inputs 1, 2, 4 (doubling up to every), then 8, 12, 16, 20
    assert drifted.index(True) == 11  # one check over the limit is not yet a drift; the second in a row is
    assert not drifted[19]  # and a check under it ends it


def _raw_difference(int8: list[np.ndarray], fp32: list[np.ndarray]) -> float:
    return float(np.abs(int8[0] - fp32[0]).mean() / np.abs(fp32[0]).mean())


def test_a_drifting_network_is_recalibrated_then_run_in_fp32(pose_file: Path, files: tuple[Path, Path],
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """The pose network compared by its raw maps with a limit below int8's rounding (and no allowance for its
    error on its own calibration inputs): every check is over it (the untrained network's maps are too flat for
    its own check, whose maxima tie). The detector's boxes are constant (its regression is fixed): its own check
    reads 0 and it stays int8."""
    monkeypatch.setattr(quantize_module, "OWN_RATIO", 0.0)
    cfg = AppConfig(bf16=False, runtime="onnx", int8=True, calibration_frames=2, int8_check_every=1,
                    int8_drift=1e-4, int8_recalibrations=2)
    app = StreamApp(Models.load(files[0], [pose_file], cfg, "cpu"), cfg, TrackerConfig(confirm_hits=1))
    (detector,), (pose,) = (exported_nets(m.model) for m in (app.models.detector, app.models.poses["robot"]))
    pose.int8_error = _raw_difference  # type: ignore[method-assign]
    for i, image in enumerate(_crops(12)):
        app.process(SourceFrame(i, f"f{i}", image, "0"))
    said = [e for e in app.int8_events if "pose" in e]
    assert "calibrated on 2 inputs" in said[0] and "drifted" in said[1] and "the next 2" in said[1]
    assert "calibrated on 4 inputs" in said[2] and "calibrated on 6 inputs" in said[4]
    assert "after 2 recalibrations: fp32 from now on" in said[-1] and len(said) == 6
    assert not pose.int8 and pose.session is pose.fp32 and pose.path == pose.fp32_path
    assert detector.int8 and isinstance(detector.session, CheckedSession) and max(detector.session.errors) == 0
    # the check off: the same network stays int8, as it did before the check came
    off = cfg.model_copy(update={"int8_check_every": 0})
    app = StreamApp(Models.load(files[0], [pose_file], off, "cpu"), off, TrackerConfig(confirm_hits=1))
    (pose,) = exported_nets(app.models.poses["robot"].model)
    pose.int8_error = _raw_difference  # type: ignore[method-assign]
    for i, image in enumerate(_crops(12)):
        app.process(SourceFrame(i, f"f{i}", image, "0"))
    assert pose.int8 and not any("drift" in e for e in app.int8_events)


def test_a_network_off_fp32_as_much_as_where_it_was_calibrated_is_not_drifting(pose_file: Path,
                                                                               files: tuple[Path, Path]) -> None:
    """The same raw-map comparison and limit as above, with the allowance for the network's int8 error on its
    own calibration inputs: the untrained network is as far off fp32 on new crops as on those, and stays int8."""
    cfg = AppConfig(bf16=False, runtime="onnx", int8=True, calibration_frames=2, int8_check_every=1,
                    int8_drift=1e-4)
    app = StreamApp(Models.load(files[0], [pose_file], cfg, "cpu"), cfg, TrackerConfig(confirm_hits=1))
    (pose,) = exported_nets(app.models.poses["robot"].model)
    pose.int8_error = _raw_difference  # type: ignore[method-assign]
    for i, image in enumerate(_crops(12)):
        app.process(SourceFrame(i, f"f{i}", image, "0"))
    assert pose.int8 and isinstance(pose.session, CheckedSession) and len(pose.session.errors) >= 8
    assert pose.session.tolerance > 1e-4 and not any("drift" in e for e in app.int8_events)
