"""The streaming loop's summary: the warm-up frames (the first; int8's calibration) apart from the steady ones."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from ropose.app.config import AppConfig
from ropose.app.runner import run_stream
from ropose.app.source import Source, SourceFrame
from ropose.app.stream import Models, StreamApp
from ropose.track.config import TrackerConfig
from stages.run_app import summary_text
from tests.helpers import tiny_model_files

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return tiny_model_files(tmp_path_factory.mktemp("models"))


def stream(n: int) -> Source:
    rng = np.random.default_rng(3)

    def frames() -> Iterator[SourceFrame]:
        for i in range(n):
            yield SourceFrame(i, f"f{i}", rng.integers(0, 255, (120, 160, 3), dtype=np.uint8))

    return Source("test", frames(), n, 10.0)


def _summary(files: tuple[Path, Path], cfg: AppConfig, n: int):  # type: ignore[no-untyped-def]
    app = StreamApp(Models.load(files[0], [files[1]], cfg, "cpu"), cfg, TrackerConfig(confirm_hits=1))
    return run_stream(stream(n), app, [], progress=False)


def test_the_first_frame_is_the_warm_up_and_the_rest_are_steady(files: tuple[Path, Path]) -> None:
    summary = _summary(files, AppConfig(bf16=False, runtime="onnx"), 4)
    assert summary.frames == 4 and summary.warmup == 1
    assert set(summary.steady) == set(summary.seconds)  # the steady sums are the last 3 frames' of the 4 summed
    assert all(4 * summary.seconds[k] >= 3 * summary.steady[k] - 1e-12 for k in summary.seconds)
    assert summary.steady_fps == pytest.approx(1 / summary.steady["total"])
    text = summary_text(summary, Path("out"))
    assert f"({summary.steady_fps:.1f} after the first 1, which warm up)" in text and "ms per frame after it" in text


def test_int8_calibration_frames_count_as_warm_up(files: tuple[Path, Path]) -> None:
    cfg = AppConfig(bf16=False, runtime="onnx", int8=True, calibration_frames=2)
    summary = _summary(files, cfg, 4)  # both networks quantised after the second frame
    assert summary.warmup == 2 and set(summary.steady) == set(summary.seconds)


@pytest.mark.parametrize("pipeline", [False, True])
def test_a_network_whose_category_never_shows_up_holds_neither_warm_up_nor_pipeline(files: tuple[Path, Path],
                                                                                     pipeline: bool) -> None:
    cfg = AppConfig(bf16=False, runtime="onnx", int8=True, calibration_frames=2, min_scores={"robot": 1.0},
                    pipeline=pipeline)  # no robot is ever detected: the robot pose network never gets an input
    app = StreamApp(Models.load(files[0], [files[1]], cfg, "cpu"), cfg, TrackerConfig(confirm_hits=1))
    summary = run_stream(stream(5), app, [], progress=False)
    assert summary.warmup == 2 and set(summary.steady) == set(summary.seconds)  # the detector's two frames
    assert len(app.int8_files) == 1 and len(app.calibrating or []) == 1  # the pose network stays fp32
    assert app._looks_ahead == pipeline


def test_a_run_of_warm_up_frames_only_reports_no_steady_rate(files: tuple[Path, Path]) -> None:
    summary = _summary(files, AppConfig(bf16=False, runtime="onnx"), 1)
    assert summary.warmup == 1 and summary.steady == {} and summary.steady_fps == 0.0
    text = summary_text(summary, Path("out"))
    assert "warm up" not in text and f"at {summary.fps:.1f} frames/s, detector on" in text
