"""The streaming application on real (small, untrained) networks: detection, pose, tracking, the
tracking-first schedule, and frames that break the stream's rules."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ropose.app.config import AppConfig
from ropose.app.source import SourceFrame
from ropose.app.stream import Models, StreamApp
from ropose.instances import Instances
from ropose.pose.crop import joints_boxes
from ropose.track.config import TrackerConfig
from tests.helpers import tiny_model_files


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> Models:
    detector, pose = tiny_model_files(tmp_path_factory.mktemp("models"))
    return Models.load(detector, [pose], AppConfig(bf16=False), "cpu")


def frames(n: int, size: tuple[int, int] = (160, 120), stream: str = "0") -> list[SourceFrame]:
    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    return [SourceFrame(i, f"f{i}", np.roll(base, i, axis=1), stream) for i in range(n)]


def test_every_detection_gets_keypoints_and_a_track(models: Models) -> None:
    # confirm_hits 1: the untrained detector's boxes come and go, and each shows its id from its first match
    app = StreamApp(models, AppConfig(bf16=False), TrackerConfig(confirm_hits=1))
    results = [app.process(f) for f in frames(4)]
    robots = results[-1].instances["robot"]
    assert len(robots) >= 1 and robots.keypoints is not None and robots.keypoints.shape[1:] == (7, 3)
    assert (robots.track_ids >= 1).all()  # type: ignore[operator]
    assert results[-1].instances["person"].keypoints.shape[1] == 0  # type: ignore[union-attr]  # no person network
    assert app.counts["detector_runs"] == 4 and set(results[0].seconds) == {"detect", "pose", "track"}


def test_tracking_off_gives_no_ids(models: Models) -> None:
    app = StreamApp(models, AppConfig(bf16=False, tracking=False), TrackerConfig())
    result = app.process(frames(1)[0])
    assert all(i.track_ids is None for i in result.instances.values())


@pytest.mark.parametrize(("confidence", "runs"), [(0.0, 3), (1.0, 12)])
def test_tracking_first_runs_the_detector_on_schedule_and_on_doubt(models: Models, confidence: float,
                                                                    runs: int) -> None:
    # track_confidence 0: every track confident, the detector every 5th frame; 1: never confident, every frame.
    # min_joints 1 and keypoint_score 0 keep every predicted box's pose (the networks are untrained)
    cfg = AppConfig(bf16=False, tracking_first=True, redetect_every=5, track_confidence=confidence, min_joints=1)
    app = StreamApp(models, cfg, TrackerConfig(keypoint_score=0.0))
    results = [app.process(f) for f in frames(12)]
    assert app.counts["detector_runs"] == runs
    skipped = [r for r in results if not r.detected]
    assert len(skipped) == 12 - runs
    assert all(r.from_tracker["robot"].all() and len(r.instances["robot"]) for r in skipped)


def test_a_new_image_size_or_stream_restarts_the_tracks_and_a_bad_frame_keeps_them(models: Models) -> None:
    app = StreamApp(models, AppConfig(bf16=False), TrackerConfig())
    for f in frames(2):
        app.process(f)
    ids = app.tracker.by_category["robot"].tracks.ids.copy()  # type: ignore[union-attr]
    broken = app.process(SourceFrame(2, "f2", None, error="cannot decode"))
    assert broken.instances == {} and app.counts["failed"] == 1
    assert np.array_equal(app.tracker.by_category["robot"].tracks.ids, ids)  # type: ignore[union-attr]
    app.process(frames(1, size=(200, 100))[0].__class__(3, "f3", frames(1, size=(200, 100))[0].image))
    assert app.resets == 1
    app.process(SourceFrame(4, "g0", frames(1, size=(200, 100))[0].image, stream="cam1"))
    assert app.resets == 2


def test_a_pose_found_in_a_tracker_box_takes_its_joints_box_where_asked(models: Models) -> None:
    # tracking-first with every track confident: the skipped frames' boxes are their poses' joints' boxes,
    # not the motion model's
    cfg = AppConfig(bf16=False, tracking_first=True, redetect_every=5, track_confidence=0.0, min_joints=1,
                    refit_enlarge=0.075)
    app = StreamApp(models, cfg, TrackerConfig(keypoint_score=0.0))
    skipped = [r for r in (app.process(f) for f in frames(5)) if not r.detected]
    assert skipped
    for r in skipped:
        robots = r.instances["robot"]
        seen = np.ones(robots.keypoints.shape[:2], bool)  # type: ignore[union-attr]
        assert np.allclose(robots.boxes, joints_boxes(robots.keypoints, seen, cfg.refit_enlarge, 160, 120))  # type: ignore[arg-type]


def test_a_track_is_confident_by_its_mean_score_over_all_joints(models: Models) -> None:
    # two joints found at 0.9 and five not (0.1): the mean over all seven is 0.33, under the cut of 0.5, though
    # the mean over the found ones alone (0.9) never could be under the keypoint cut
    app = StreamApp(models, AppConfig(bf16=False, track_confidence=0.5), TrackerConfig(keypoint_score=0.5))
    kp = np.concatenate([np.full((1, 7, 2), 20.0), np.array([[[0.9]] * 2 + [[0.1]] * 5])], axis=2)
    robot = Instances(np.array([[10.0, 10.0, 60.0, 60.0]]), np.array([0.9]), np.array(["robot"]), kp,
                      np.array([1]))
    assert not app._confident({"robot": robot}, {"robot": np.array([True])}, robot)
    sure = replace(robot, keypoints=np.concatenate([kp[..., :2], np.full((1, 7, 1), 0.8)], axis=2))
    assert app._confident({"robot": sure}, {"robot": np.array([True])}, sure)
    person = replace(sure, categories=np.array(["person"]))  # a box-only track: only the detector confirms it
    assert not app._confident({"robot": sure}, {"robot": np.array([True])}, Instances.cat([sure, person]))


def test_track_ids_go_on_counting_after_a_restart(models: Models) -> None:
    app = StreamApp(models, AppConfig(bf16=False), TrackerConfig())
    first = [app.process(f) for f in frames(2)]
    before = {int(i) for r in first for inst in r.instances.values() for i in inst.track_ids if i >= 1}
    later = app.process(SourceFrame(0, "g0", frames(1, size=(200, 100))[0].image, stream="cam1"))
    after = {int(i) for inst in later.instances.values() for i in inst.track_ids if i >= 1}
    assert before and after and min(after) > max(before)


def _same(a: Instances, b: Instances) -> bool:
    return (np.array_equal(a.boxes, b.boxes) and np.array_equal(a.keypoints, b.keypoints)  # type: ignore[arg-type]
            and np.array_equal(a.track_ids, b.track_ids))  # type: ignore[arg-type]


def test_the_pipeline_runs_the_detector_ahead_and_finds_what_the_sequential_loop_finds(models: Models) -> None:
    import threading

    shown = frames(6)
    app = StreamApp(models, AppConfig(bf16=False), TrackerConfig(confirm_hits=1))
    plain = [app.process(f) for f in shown]
    where: list[str] = []
    detector = models.detector
    predict = detector.predict

    def recorded(images: list[np.ndarray]) -> list[Instances]:
        where.append(threading.current_thread().name)
        return predict(images)

    app = StreamApp(models, AppConfig(bf16=False, pipeline=True), TrackerConfig(confirm_hits=1))
    object.__setattr__(detector, "predict", recorded)
    try:
        ahead = [app.process(f, shown[i + 1] if i + 1 < len(shown) else None) for i, f in enumerate(shown)]
    finally:
        object.__delattr__(detector, "predict")
        app.close()
    assert where[0] == threading.main_thread().name  # the first frame: nothing ran ahead of it
    assert all(w.startswith("ropose-detect") for w in where[1:]) and len(where) == 6
    assert all(_same(p.instances["robot"], a.instances["robot"]) for p, a in zip(plain, ahead, strict=True))
    assert all(len(p.instances["robot"]) for p in plain)


def test_a_frame_detected_ahead_counts_the_wait_not_the_detector_run(models: Models) -> None:
    import time

    shown = frames(2)
    detector = models.detector
    predict = detector.predict

    def slow(images: list[np.ndarray]) -> list[Instances]:
        time.sleep(0.5)
        return predict(images)

    app = StreamApp(models, AppConfig(bf16=False, pipeline=True), TrackerConfig(confirm_hits=1))
    object.__setattr__(detector, "predict", slow)
    try:
        first = app.process(shown[0], upcoming=shown[1])
        app._ahead[1].result()  # type: ignore[index]  # the second frame's detector has finished meanwhile
        second = app.process(shown[1])
    finally:
        object.__delattr__(detector, "predict")
        app.close()
    assert first.seconds["detect"] >= 0.5 > 0.25 > second.seconds["detect"]  # it ran for 0.5 s, off this frame's path


def test_a_frame_announced_but_not_processed_leaves_no_detections_behind(models: Models) -> None:
    shown = frames(3)
    app = StreamApp(models, AppConfig(bf16=False, pipeline=True), TrackerConfig(confirm_hits=1))
    app.process(shown[0], upcoming=shown[1])
    skipped = app.process(shown[2])  # not the frame it announced: detected afresh
    app.close()
    alone = StreamApp(models, AppConfig(bf16=False), TrackerConfig(confirm_hits=1))
    alone.process(shown[0])
    expected = alone.process(shown[2])
    assert _same(skipped.instances["robot"], expected.instances["robot"])


def test_the_pipeline_and_tracking_first_are_refused_together() -> None:
    with pytest.raises(ValueError, match="choose one"):
        AppConfig(pipeline=True, tracking_first=True)


def test_a_tracker_box_is_kept_only_for_a_pose_scoring_min_pose_score(models: Models) -> None:
    # tracking-first with every track confident (the 0.0 case above: the detector on 3 of 12 frames), but no
    # tracker box's pose reaches a mean score of 1: none is kept, so none is trusted, and the detector runs on all
    cfg = AppConfig(bf16=False, tracking_first=True, redetect_every=5, track_confidence=0.0, min_joints=1,
                    min_pose_score=1.0)
    app = StreamApp(models, cfg, TrackerConfig(keypoint_score=0.0))
    results = [app.process(f) for f in frames(12)]
    assert app.counts["detector_runs"] == 12
    assert not any(r.from_tracker["robot"].any() for r in results)
