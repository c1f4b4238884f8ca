"""The tracking benchmark's measures on synthetic ground truth whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from ropose.evaluate import tracking as T
from ropose.instances import Instances
from ropose.track.config import Method, SimilarityWeights, TrackerConfig
from tests.ropose.track.test_tracker import ARM_A, ARM_B, box_of, chain

SIZE = (640, 480)


def stream(frames: int = 12, cross: bool = False) -> T.GroundTruth:
    """Two robots moving at constant velocity (+4 px/frame right and left), ids 1 and 2."""
    out = []
    for f in range(frames):
        a = chain((150 + 4 * f, 240), ARM_A)
        b = chain((450 - 4 * f, 240 if not cross else 250), ARM_B)
        out.append(Instances(np.stack([box_of(a), box_of(b)]), np.ones(2), np.array(["robot"] * 2),
                             np.stack([a, b]), np.array([1, 2])))
    return T.GroundTruth("s", SIZE, list(range(frames)), out)


def test_displacement_follows_the_thesis_noise_model() -> None:
    kp = np.zeros((2000, 7, 3))
    kp[..., 2] = 1
    out = T.displace(kp, np.random.default_rng(0), SIZE, p_invisible=0.1)
    shift = out[..., :2]
    assert np.abs(shift).max() <= 40.0 + 1e-9 and 0.35 < shift.std() / 40.0 < 0.5  # clip(N(0, .5), -1, 1)
    assert abs((out[..., 2] == 0).mean() - 0.1) < 0.02


def test_consecutive_similarity_is_high_and_drops_with_noise() -> None:
    clean = T.consecutive_similarities([stream()], SimilarityWeights())
    rng = np.random.default_rng(0)
    noisy = T.consecutive_similarities([stream()], SimilarityWeights(), lambda k, s: T.displace(k, rng, s))
    assert len(clean) == 2 * 11 and clean.min() > 0.99 and noisy.mean() < clean.mean()
    other, source = T.other_instance_similarities([stream(), stream()], SimilarityWeights(), 50, rng)
    assert np.isfinite(other).any() and source == "same frame, another track" and len(other) == 24  # 2 x 12
    # one robot per stream: pairs across streams, never the same frame (another camera may show that robot)
    lone = [T.GroundTruth("s", SIZE, g.frames, [i[np.array([0])] for i in g.instances]) for g in (stream(), stream())]
    other, source = T.other_instance_similarities(lone, SimilarityWeights(), 50, rng)
    assert source == "another stream, another frame" and 0 < len(other) <= 50


def test_constant_motion_is_predicted_exactly_by_both_methods_and_k_matters_not() -> None:
    w = T.history_windows([stream()], history=10)
    assert len(w.at) == 2 * 11
    moving = (w.frames >= 0).sum(axis=1) >= 2  # seen once: no motion known yet, it stays (4 px behind)
    for k in (0.0, 0.3, 1.0):
        errors = T.joint_errors(w, k)
        assert np.nanmax(errors[moving]) < 1e-6 and np.allclose(errors[~moving], 4.0)
    boxes_b, _ = T.predict_windows(w, Method.CORNERS, 0.3)
    assert np.allclose(boxes_b[moving], w.truth_boxes[moving])
    boxes_c, _ = T.predict_windows(w, Method.KALMAN, 0.3)  # a filter converges on constant motion, not at once
    late = (w.frames >= 0).sum(axis=1) >= 8
    assert np.abs(boxes_c[late] - w.truth_boxes[late]).max() < 1.0
    assert np.abs(boxes_c[late] - w.truth_boxes[late]).mean() < np.abs(boxes_c[~late] - w.truth_boxes[~late]).mean()
    boxes_a, _ = T.predict_windows(w, Method.JOINTS, 0.3, enlarge=0.0)
    ious = T.box_ious(boxes_a, w.truth_boxes)
    assert T.box_f1(ious, 0.5) == 1.0 and ious.max() < 1  # the joints' box is inside the labelled box


def test_f1_of_one_box_per_truth_is_its_hit_rate() -> None:
    assert T.box_f1(np.array([0.9, 0.6, 0.3, 0.1]), 0.5) == pytest.approx(0.5)
    assert np.isnan(T.box_f1(np.zeros(0), 0.5))


def test_mot_metrics_count_an_id_swap() -> None:
    gt = stream(10)
    perfect = [g.with_track_ids(g.track_ids + 10) for g in gt.instances]  # type: ignore[operator]
    m = T.mot_metrics(gt.instances, perfect)
    assert m["hota"] == pytest.approx(1) and m["idf1"] == pytest.approx(1) and m["id_switches"] == 0
    swapped = perfect[:5] + [g.with_track_ids(g.track_ids[::-1]) for g in perfect[5:]]  # type: ignore[index]
    s = T.mot_metrics(gt.instances, swapped)
    assert s["id_switches"] == 2 and s["idf1"] < 0.6 and s["mota"] < 1


@pytest.mark.parametrize("name", ["kinematic", "iou", "bytetrack"])
def test_every_tracker_follows_two_clean_robots(name: str) -> None:
    gt = stream(15)
    fn = {"kinematic": lambda: T.kinematic_tracker(TrackerConfig(), 7, "robot"),
          "iou": lambda: T.iou_tracker(TrackerConfig(), "robot"), "bytetrack": lambda: T.bytetrack(10)}[name]()
    tracked = T.run_tracker(fn, gt.instances, gt.frames, gt.image_size)
    m = T.mot_metrics(gt.instances, tracked)
    assert m["idf1"] > 0.9 and m["id_switches"] == 0, m


def test_a_stream_without_ground_truth_still_brings_its_false_tracks() -> None:
    gt = stream(10)
    perfect = [g.with_track_ids(g.track_ids + 10) for g in gt.instances]  # type: ignore[operator]
    alone = T.mot_over_streams([(gt.instances, perfect)])
    empty = [g[:0] for g in gt.instances]
    ghosts = [g.with_track_ids(g.track_ids + 50) for g in gt.instances]  # type: ignore[operator]
    pooled = T.mot_over_streams([(gt.instances, perfect), (empty, ghosts)])
    assert alone["mota"] == pytest.approx(1) and pooled["mota"] == pytest.approx(0)  # as many false as true
    assert pooled["idf1"] < alone["idf1"] and pooled["hota"] < alone["hota"]
    assert T.mot_over_streams([(empty, ghosts)]) == {}  # no ground truth anywhere: nothing to score


def test_ground_truth_joints_count_as_found_only_where_the_camera_sees_them() -> None:
    from types import SimpleNamespace

    from ropose.structures import Box, Category, InstanceLabel, KeypointLabel, Visibility

    kps = [KeypointLabel(name=f"j{j}", u=10.0 * j, v=5.0, visibility=v) for j, v in
           enumerate([Visibility.VISIBLE, Visibility.OCCLUDED, Visibility.OUTSIDE, Visibility.VISIBLE])]
    box = Box(x0=0.0, y0=0.0, x1=40.0, y1=20.0)
    labels = [InstanceLabel(instance_id=i, category=Category.ROBOT, model="ur10", skeleton="arm", box=b, keypoints=kps)
              for i, b in ((1, box), (2, None), (3, box))]
    label = SimpleNamespace(instances_of=lambda c: labels if c == Category.ROBOT else [])
    reader = SimpleNamespace(cameras=["cam0"], metadata=SimpleNamespace(cameras={"cam0": SimpleNamespace(
        width=640, height=480)}), indices=lambda c: [0, 1], frame=lambda c, i: SimpleNamespace(label=label))
    (gt,) = T.ground_truth(reader, Category.ROBOT, "seq_0")  # type: ignore[arg-type]
    found = gt.instances[0]
    assert found.track_ids.tolist() == [1, 3] and found.keypoints[:, :, 2].tolist() == [[1, 0, 0, 1]] * 2
    assert T.camera_seen([]).keypoints is None


def test_bytetracks_lost_buffer_is_read_from_its_instance() -> None:
    assert T.bytetrack_lost_frames(30) == 30 and T.bytetrack_lost_frames(10) == 10


@pytest.mark.parametrize("method", list(Method))
def test_the_benchmark_predicts_each_window_as_the_tracker_does(method: Method) -> None:
    # one robot accelerating right until the image's border cuts its box: H + 1 slots, clipping, filter restarts
    from ropose.track.tracker import Tracker

    frames = 18
    poses = [chain((200 + 3 * f + 1.0 * f * f, 240 - 2 * f), ARM_A + 0.02 * f) for f in range(frames)]
    found = [Instances(box_of(p)[None], np.ones(1), np.array(["robot"]), p[None], np.array([1])) for p in poses]
    gt = T.GroundTruth("s", SIZE, list(range(frames)), found)
    cfg = TrackerConfig(method=method, confirm_hits=1)
    w = T.history_windows([gt], cfg.history)
    assert w.frames.shape[1] == cfg.history + 1
    boxes, _ = T.predict_windows(w, method, cfg.decay, cfg.box_enlarge)
    tracker = Tracker(cfg, {"robot": 7})
    for f in range(frames - 1):
        tracker.update(f, found[f].with_track_ids(np.array([-1])), SIZE)  # the truth's id is no claim
        whole = f < cfg.history + 1 or method != Method.KALMAN  # a filter remembers past H + 1 slots (2.5 px here)
        assert tracker.predict(f + 1, SIZE).boxes[0] == pytest.approx(boxes[f], abs=1e-9 if whole else 5.0), f
    assert boxes[-1, 2] == SIZE[0]  # clipped, as the tracker shows it
