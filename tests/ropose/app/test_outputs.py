"""What `ropose run` writes: valid JSON lines read back as the same instances, a playable video, a
Rerun recording that `rerun rrd verify` accepts; all of it kept and closed when the stream is cut."""

from __future__ import annotations

import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from ropose.app.config import AppConfig
from ropose.app.outputs import ImagesSink, JsonLinesSink, RerunSink, VideoSink, read_records, records_to_instances
from ropose.app.runner import run_stream
from ropose.app.source import Source, SourceError, SourceFrame
from ropose.app.stream import FrameResult, Models, StreamApp
from ropose.instances import Instances
from ropose.track.config import TrackerConfig
from tests.helpers import tiny_model_files


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> Models:
    detector, pose = tiny_model_files(tmp_path_factory.mktemp("models"))
    return Models.load(detector, [pose], AppConfig(bf16=False), "cpu")


def stream(n: int, then: BaseException | None = None, size: tuple[int, int] = (160, 120)) -> Source:
    rng = np.random.default_rng(1)

    def frames() -> Iterator[SourceFrame]:
        for i in range(n):
            w, h = size if i != 2 else (size[0] // 2, size[1])  # one frame of another size
            yield SourceFrame(i, f"f{i}", rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
        yield SourceFrame(n, f"f{n}", None, error="frame could not be decoded")
        if then is not None:
            raise then

    return Source("test", frames(), None, 10.0)


def sinks(out: Path) -> list:
    skeletons = {"robot": "arm7"}
    return [JsonLinesSink(out / "frames.jsonl"), VideoSink(out / "annotated.mp4", 10.0, skeletons, 0.5),
            RerunSink(out / "recording.rrd", skeletons, 0.5)]


def _verify_rrd(path: Path) -> None:
    rerun = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    proc = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.parametrize("pipeline", [False, True])  # True: each frame read before the one before is processed
@pytest.mark.parametrize("end", [None, KeyboardInterrupt(), SourceError("camera 0: stopped delivering frames")])
def test_outputs_survive_the_end_ctrl_c_and_a_lost_camera(models: Models, tmp_path: Path,
                                                          end: BaseException | None, pipeline: bool) -> None:
    app = StreamApp(models, AppConfig(bf16=False, pipeline=pipeline), TrackerConfig())
    summary = run_stream(stream(4, end), app, sinks(tmp_path), progress=False)
    assert summary.frames == 5 and summary.failed == 1
    lost = "camera 0: stopped delivering frames"
    expected = {type(None): "end", KeyboardInterrupt: "interrupted"}.get(type(end), lost)
    assert summary.stopped == expected
    records = list(read_records(tmp_path / "frames.jsonl"))
    assert [r["frame"] for r in records] == [0, 1, 2, 3, 4] and records[4]["error"]
    robots = records_to_instances(records[3], "robot")
    assert len(robots) and robots.keypoints.shape[1:] == (7, 3) and (robots.track_ids > 0).all()  # type: ignore
    assert {i["source"] for i in records[3]["instances"]} <= {"detector", "tracker"}
    assert set(records[0]["ms"]) == {"detect", "pose", "track"}
    video = cv2.VideoCapture(str(tmp_path / "annotated.mp4"))
    count = 0
    while video.read()[0]:
        count += 1
    assert count == 4  # the unreadable frame is not drawn; the narrow one is letterboxed
    _verify_rrd(tmp_path / "recording.rrd")


@pytest.mark.parametrize("pipeline", [False, True])
def test_an_error_inside_the_app_still_closes_the_outputs(models: Models, tmp_path: Path, pipeline: bool) -> None:
    app = StreamApp(models, AppConfig(bf16=False, pipeline=pipeline), TrackerConfig())
    with pytest.raises(ZeroDivisionError):
        run_stream(stream(2, ZeroDivisionError()), app, sinks(tmp_path), progress=False)
    assert len(list(read_records(tmp_path / "frames.jsonl"))) == 3
    _verify_rrd(tmp_path / "recording.rrd")


class _BrokenSink:
    def write(self, result: FrameResult) -> None:
        pass

    def close(self) -> None:
        raise OSError("disk gone")


def test_a_sink_that_fails_to_close_does_not_leave_the_others_open(models: Models, tmp_path: Path) -> None:
    app = StreamApp(models, AppConfig(bf16=False), TrackerConfig())
    jsonl = JsonLinesSink(tmp_path / "frames.jsonl")
    with pytest.raises(OSError, match="disk gone"):
        run_stream(stream(2), app, [jsonl, _BrokenSink()], progress=False)
    assert jsonl.handle.closed and len(list(read_records(tmp_path / "frames.jsonl"))) == 3


class _BackgroundSink:
    """A sink with work in the background: told when the user stops the stream."""

    def __init__(self) -> None:
        self.interrupted = self.closed = False

    def write(self, result: FrameResult) -> None:
        pass

    def interrupt(self) -> None:
        self.interrupted = not self.closed  # before it is closed

    def close(self) -> None:
        self.closed = True


@pytest.mark.parametrize("end", [None, KeyboardInterrupt()])
def test_ctrl_c_tells_a_background_sink_before_closing_it(models: Models, end: BaseException | None) -> None:
    app = StreamApp(models, AppConfig(bf16=False), TrackerConfig())
    sink = _BackgroundSink()
    run_stream(stream(2, end), app, [sink], progress=False)
    assert sink.closed and sink.interrupted == (end is not None)


def test_a_nan_keypoint_is_written_as_null_and_images_do_not_overwrite_each_other(tmp_path: Path) -> None:
    kp = np.full((1, 7, 3), 0.9)
    kp[0, 3, 0] = np.nan
    robots = Instances(np.array([[10.0, 10.0, 60.0, 60.0]]), np.array([0.9]), np.array(["robot"]), kp, np.array([1]))
    image = np.zeros((120, 160, 3), np.uint8)
    results = [FrameResult(SourceFrame(i, name, image), {"robot": robots}, {"robot": np.array([False])}, True, {})
               for i, name in enumerate(["a/x.png", "b/x.png", "x.jpg"])]
    jsonl, images = JsonLinesSink(tmp_path / "frames.jsonl"), ImagesSink(tmp_path / "annotated", {"robot": "arm7"}, 0.5)
    for r in results:
        jsonl.write(r)
        images.write(r)
    jsonl.close()
    record = next(read_records(tmp_path / "frames.jsonl"))
    assert record["instances"][0]["keypoints"][3][0] is None
    assert len(list((tmp_path / "annotated").glob("*.jpg"))) == 3


def test_the_base_frame_shows_only_on_images_of_its_camera() -> None:
    from types import SimpleNamespace

    from ropose.app.overlay import BaseFrame
    from ropose.structures import CameraIntrinsics

    k = CameraIntrinsics(width=160, height=120, fx=131.25, fy=131.25, cx=79.5, cy=59.5)
    camera_from_base = np.eye(4)
    camera_from_base[:3, 3] = [-0.1, 0.0, 1.5]
    sink = RerunSink(None, {"robot": "arm7"}, 0.5, overlay=BaseFrame(camera_from_base, k))
    logged: list[tuple[str, str]] = []
    sink.recording = SimpleNamespace(log=lambda entity, value, **_: logged.append((entity, type(value).__name__)),
                                     set_time=lambda *_, **__: None)
    for i, (h, w) in enumerate([(120, 160), (120, 160), (60, 80), (120, 160)]):  # its camera, another, its again
        sink.write(FrameResult(SourceFrame(i, f"f{i}", np.zeros((h, w, 3), np.uint8)), {}, {}, True, {}))
    assert [v for e, v in logged if e == "camera/base_frame"] == ["LineStrips2D", "Clear", "LineStrips2D"]
