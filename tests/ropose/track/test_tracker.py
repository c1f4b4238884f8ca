from __future__ import annotations

import numpy as np
import pytest

from ropose.instances import NO_TRACK, Instances
from ropose.track.config import Assignment, Method, SimilarityWeights, TrackerConfig
from ropose.track.descriptor import describe, joint_pairs, pose_similarity, similarity
from ropose.track.motion import history_weights, kalman_start, kalman_step, predict_boxes, predict_points
from ropose.track.tracker import Tracker, assign, border_overlap, uncovered

SIZE = (640, 480)


def chain(origin: tuple[float, float], angles: np.ndarray, link: float = 40.0) -> np.ndarray:
    """(7, 3) joints of a planar 7-joint chain from ``origin``, link directions ``angles`` (6,), score 1."""
    steps = link * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    xy = np.concatenate([[origin], origin + np.cumsum(steps, axis=0)])
    return np.concatenate([xy, np.ones((7, 1))], axis=1)


def box_of(kp: np.ndarray) -> np.ndarray:
    return np.concatenate([kp[:, :2].min(axis=0) - 10, kp[:, :2].max(axis=0) + 10])


def frame_of(poses: list[np.ndarray], category: str = "robot") -> Instances:
    kp = np.stack(poses) if poses else np.zeros((0, 7, 3))
    return Instances(np.array([box_of(p) for p in poses]).reshape(-1, 4), np.ones(len(poses)),
                     np.full(len(poses), category), kp)


def tracker(**kw: object) -> Tracker:
    """Ids shown from a track's first match unless a test asks otherwise (most tests follow one chain)."""
    return Tracker(TrackerConfig(**{"confirm_hits": 1, **kw}), {"robot": 7, "person": 15})


ARM_A = np.array([-1.2, -0.6, 0.0, 0.4, 0.9, 1.4])
ARM_B = np.array([1.6, 2.2, 2.9, -2.7, -2.0, -1.5])  # another chain shape


def test_descriptor_has_the_thesis_pair_count_and_its_own_similarity_is_one() -> None:
    base, target = joint_pairs(7)
    assert len(base) == 42 and not np.any(base == target)
    kp = chain((300, 200), ARM_A)[None]
    d = describe(kp, box_of(kp[0])[None], SIZE, 0.5)
    assert similarity(d, box_of(kp[0])[None], d, box_of(kp[0])[None], SimilarityWeights())[0, 0] == pytest.approx(1)


def test_similarity_ranks_the_same_chain_above_another_and_stays_in_unit_range() -> None:
    a, b = chain((300, 200), ARM_A), chain((300, 200), ARM_B)
    moved = chain((306, 203), ARM_A + 0.05)
    kps = np.stack([a, b])
    boxes = np.array([box_of(a), box_of(b)])
    d = describe(kps, boxes, SIZE, 0.5)
    dm = describe(moved[None], box_of(moved)[None], SIZE, 0.5)
    sim = similarity(dm, box_of(moved)[None], d, boxes, SimilarityWeights())
    assert sim[0, 0] > 0.9 > sim[0, 1] >= 0
    mirrored = a.copy()
    mirrored[:, 1] = 400 - mirrored[:, 1]  # the mirror about the x-axis: |atan2| called it the same
    dmir = describe(mirrored[None], box_of(mirrored)[None], SIZE, 0.5)
    da = describe(a[None], box_of(a)[None], SIZE, 0.5)
    mirror_sim = similarity(dmir, box_of(a)[None], da, box_of(a)[None], SimilarityWeights(iou=0.0))[0, 0]
    assert mirror_sim < 0.9  # |atan2| of eq. 4.3 would say 1.0


def test_invisible_and_nan_joints_leave_the_comparison() -> None:
    a = chain((300, 200), ARM_A)
    b = a.copy()
    b[3, :2] = [np.nan, np.inf]  # a decoder gone wrong
    b[5, 2] = 0.0
    da = describe(a[None], box_of(a)[None], SIZE, 0.5)
    db = describe(b[None], box_of(a)[None], SIZE, 0.5)
    assert db.valid.sum() == 5 * 4  # 5 joints left: 20 ordered pairs
    assert similarity(da, box_of(a)[None], db, box_of(a)[None], SimilarityWeights())[0, 0] == pytest.approx(1)


def test_too_few_pairs_fall_back_to_the_boxes_iou() -> None:
    a = chain((300, 200), ARM_A)
    b = a.copy()
    b[2:, 2] = 0.0  # two joints: 2 pairs < 3
    da, db = (describe(x[None], box_of(a)[None], SIZE, 0.5) for x in (a, b))
    shifted = box_of(a) + np.array([20, 0, 20, 0])
    sim = similarity(da, box_of(a)[None], db, shifted[None], SimilarityWeights())
    w = shifted[2] - shifted[0]
    assert sim[0, 0] == pytest.approx((w - 20) / (w + 20))


def test_greedy_and_hungarian_assignment_differ_where_they_should() -> None:
    sim = np.array([[0.9, 0.8], [0.85, 0.1]])
    r, c = assign(sim, 0.5, Assignment.GREEDY)
    assert list(zip(r, c, strict=True)) == [(0, 0)]  # greedy takes 0.9 and leaves row 1 only 0.1
    r, c = assign(sim, 0.5, Assignment.HUNGARIAN)
    assert sorted(zip(r.tolist(), c.tolist(), strict=True)) == [(0, 1), (1, 0)]
    assert assign(np.zeros((0, 3)), 0.5, Assignment.GREEDY)[0].size == 0


def test_history_weights_are_normalised_newest_heaviest() -> None:
    w = history_weights(10, 0.3)
    assert w.sum() == pytest.approx(1) and np.all(np.diff(w) < 0)
    assert history_weights(10, -0.3).sum() == pytest.approx(1)
    assert np.allclose(history_weights(4, 0.0), 0.25)


def test_motion_extrapolates_forward_across_gaps() -> None:
    # one point moving +3 px/frame in x, seen at frames 10, 8, 6 (newest first), predicted at 13
    pts = np.array([[[[30.0, 5.0]], [[24.0, 5.0]], [[18.0, 5.0]]]])
    valid = np.ones((1, 3, 1), bool)
    frames = np.array([[10, 8, 6]])
    out, seen = predict_points(pts, valid, frames, 13, 0.3)
    assert seen.all() and out[0, 0] == pytest.approx([39.0, 5.0])  # new - old, per frame, not per slot


def test_method_a_box_is_the_joints_box_grown_by_twenty_percent() -> None:
    kp = chain((300, 200), ARM_A)
    hist_kp = np.stack([kp[:, :2] + [4, 0], kp[:, :2]])[None]  # moving +4 px/frame
    vis = np.ones((1, 2, 7), bool)
    boxes = np.stack([box_of(kp) + np.array([4, 0, 4, 0]), box_of(kp)])[None]
    frames = np.array([[1, 0]])
    box_a, _ = predict_boxes(Method.JOINTS, hist_kp, vis, boxes, frames, 2, 0.3, 0.2)
    lo, hi = kp[:, :2].min(axis=0) + np.array([8, 0]), kp[:, :2].max(axis=0) + np.array([8, 0])
    assert box_a[0] == pytest.approx(np.concatenate([lo - 0.1 * (hi - lo), hi + 0.1 * (hi - lo)]))
    box_b, _ = predict_boxes(Method.CORNERS, hist_kp, vis, boxes, frames, 2, 0.3, 0.2)
    assert box_b[0] == pytest.approx(box_of(kp) + np.array([8, 0, 8, 0]))


def moving_pair(frames: int, cross: bool) -> list[list[np.ndarray]]:
    """Two chains of different shapes; with ``cross`` they swap sides through each other."""
    out = []
    for f in range(frames):
        x = 150 + 300 * f / (frames - 1) if cross else 150
        out.append([chain((x, 240), ARM_A + 0.01 * f), chain((450 - (x - 150), 240), ARM_B - 0.01 * f)])
    return out


@pytest.mark.parametrize("assignment", list(Assignment))
def test_two_crossing_chains_keep_their_ids(assignment: Assignment) -> None:
    t = tracker(assignment=assignment)
    seen = []
    for f, poses in enumerate(moving_pair(30, cross=True)):
        seen.append(t.update(f, frame_of(poses), SIZE).track_ids.tolist())
    assert all(ids == seen[0] for ids in seen) and len(set(seen[0])) == 2


def test_lost_track_is_reidentified_by_its_shape() -> None:
    t = tracker(max_missed=2, reid_frames=50)
    first = t.update(0, frame_of([chain((200, 240), ARM_A)]), SIZE).track_ids[0]
    t.update(1, frame_of([chain((202, 240), ARM_A)]), SIZE)
    for f in range(2, 12):  # hidden for ten frames: lost after two
        t.update(f, frame_of([]), SIZE)
    back = t.update(12, frame_of([chain((420, 100), ARM_A), chain((100, 300), ARM_B)]), SIZE).track_ids
    assert back[0] == first and back[1] not in (first, NO_TRACK)


def test_tracks_are_dropped_after_the_reid_window() -> None:
    t = tracker(max_missed=1, reid_frames=3)
    t.update(0, frame_of([chain((200, 240), ARM_A)]), SIZE)
    for f in range(1, 6):
        t.update(f, frame_of([]), SIZE)
    assert len(t.by_category["robot"].tracks) == 0


def test_unconfirmed_tracks_report_no_id_and_vanish_when_missed() -> None:
    t = tracker(confirm_hits=2)
    t.update(0, frame_of([]), SIZE)  # the stream's first frame, which would confirm at once
    assert t.update(1, frame_of([chain((200, 240), ARM_A)]), SIZE).track_ids[0] == NO_TRACK
    assert t.update(2, frame_of([chain((201, 240), ARM_A)]), SIZE).track_ids[0] != NO_TRACK
    t.update(3, frame_of([chain((201, 240), ARM_A), chain((500, 100), ARM_B)]), SIZE)
    t.update(4, frame_of([chain((202, 240), ARM_A)]), SIZE)
    assert len(t.by_category["robot"].tracks) == 1


def test_out_of_order_frames_change_nothing() -> None:
    t = tracker()
    t.update(5, frame_of([chain((200, 240), ARM_A)]), SIZE)
    before = t.by_category["robot"].tracks.frames.copy()
    out = t.update(3, frame_of([chain((500, 100), ARM_B)]), SIZE)
    assert out.track_ids.tolist() == [NO_TRACK] and t.refused_frames == 1
    assert np.array_equal(t.by_category["robot"].tracks.frames, before)


def test_categories_never_share_tracks_and_ids_are_unique() -> None:
    t = tracker()
    robot = frame_of([chain((200, 240), ARM_A)])
    person = Instances(robot.boxes, robot.scores, np.array(["person"]), np.zeros((1, 15, 3)))  # the same box
    first = t.update(0, robot, SIZE).track_ids[0]
    out = t.update(1, robot, SIZE)
    assert out.track_ids[0] == first
    p = t.update(2, person, SIZE).track_ids[0]
    assert p not in (first, NO_TRACK)


def test_bad_instances_do_not_crash_the_tracker() -> None:
    t = tracker()
    good = chain((200, 240), ARM_A)
    first = t.update(0, frame_of([good]), SIZE).track_ids[0]
    blind = good.copy()
    blind[:, 2] = 0.0  # no visible joint
    nan = good.copy()
    nan[:, :2] = np.nan
    flat = Instances(np.array([[50, 50, 50, 80.0]]), np.ones(1), np.array(["robot"]), nan[None])  # zero area
    out = t.update(1, Instances.cat([frame_of([blind]), flat]), SIZE).track_ids
    assert out[0] == first  # by its box alone
    assert t.update(2, frame_of([good]), SIZE).track_ids[0] == first
    with pytest.raises(ValueError, match="robot instances have 15 keypoints"):
        t.update(3, Instances(np.array([[0, 0, 10, 10.0]]), np.ones(1), np.array(["robot"]), np.zeros((1, 15, 3))),
                 SIZE)


def test_predicted_boxes_cover_a_missed_detection_and_uncovered_keeps_only_those() -> None:
    t = tracker()
    poses = [chain((100 + 5 * f, 240), ARM_A) for f in range(6)]
    for f in range(5):
        t.update(f, frame_of([poses[f]]), SIZE)
    pred = t.predict(5, SIZE)
    assert len(pred) == 1 and pred.track_ids[0] != NO_TRACK
    truth = box_of(poses[5])
    from ropose.metrics.boxes import iou_matrix

    assert iou_matrix(pred.boxes, truth[None])[0, 0] > 0.7
    assert len(uncovered(pred, Instances.empty())) == 1
    assert len(uncovered(pred, frame_of([poses[5]]))) == 0


def test_a_category_without_keypoints_follows_by_its_boxes() -> None:
    t = Tracker(TrackerConfig(method="corners"), {"person": 0})
    boxes = [np.array([[100.0 + 4 * f, 100, 160 + 4 * f, 220]]) for f in range(4)]
    ids = [t.update(f, Instances(b, np.ones(1), np.array(["person"]), np.zeros((1, 0, 3))), SIZE).track_ids[0]
           for f, b in enumerate(boxes)]
    assert len(set(ids)) == 1 and ids[0] != NO_TRACK
    assert t.predict(4, SIZE).boxes[0] == pytest.approx([116.0, 100, 176, 220])


def test_an_instance_found_in_a_predicted_box_updates_its_own_track_and_never_starts_one() -> None:
    t = tracker()
    a, b = chain((150, 240), ARM_A), chain((450, 240), ARM_B)
    ids = t.update(0, frame_of([a, b]), SIZE).track_ids
    # the tracker's box for track 0, posed: its own chain, beside b (and fitting b's box); it still updates track 0
    roi = frame_of([chain((440, 240), ARM_A)]).with_track_ids(ids[:1])
    out = t.update(1, Instances.cat([roi, frame_of([b]).with_track_ids([NO_TRACK])]), SIZE)
    assert out.track_ids.tolist() == ids.tolist()
    gone = frame_of([a]).with_track_ids([999])  # a track that does not exist
    assert t.update(2, gone, SIZE).track_ids.tolist() == [NO_TRACK] and len(t.by_category["robot"].tracks) == 2


def test_a_track_fed_only_by_its_own_predictions_dies() -> None:
    t = tracker(max_predicted=3)
    tid = t.update(0, frame_of([chain((150, 240), ARM_A)]), SIZE).track_ids[0]
    for f in range(1, 5):
        pred = t.predict(f, SIZE)
        assert len(pred) == (1 if f <= 3 else 0)
        if len(pred):
            t.update(f, frame_of([chain((150, 240), ARM_A)]).with_track_ids(pred.track_ids), SIZE)
    t.update(5, frame_of([]), SIZE)
    assert t.by_category["robot"].tracks.lost.tolist() == [True] and tid >= 1


def test_the_kalman_box_filter_follows_constant_motion_and_across_a_gap() -> None:
    t = tracker(method="kalman")
    poses = [chain((100 + 6 * f, 240 - 2 * f), ARM_A) for f in range(20)]
    for f in range(15):
        t.update(f, frame_of([poses[f]]), SIZE)
    assert np.abs(t.predict(15, SIZE).boxes[0] - box_of(poses[15])).max() < 1.0
    assert np.abs(t.predict(19, SIZE).boxes[0] - box_of(poses[19])).max() < 2.0  # four frames on


def test_an_arm_entering_at_a_border_keeps_its_id_as_its_visible_part_grows() -> None:
    # measured on the default crossings: the arm's box grows from a 4 px sliver to 12 px within a frame, IoU 0.03
    frames = [np.array([[0.0, 91.0, 4.0, 106.0]]), np.array([[0.0, 74.0, 12.0, 235.0]]),
              np.array([[0.0, 70.0, 22.0, 240.0]])]
    tracker = Tracker(TrackerConfig(), {"robot": 7})
    ids = []
    for f, box in enumerate(frames):
        inst = Instances(box, np.ones(1), np.array(["robot"]), np.zeros((1, 7, 3)))  # no joint found yet
        ids.append(int(tracker.update(f, inst, (640, 480)).track_ids[0]))  # type: ignore[index]
    assert ids[0] >= 1 and ids == [ids[0]] * 3
    assert border_overlap(frames[0], frames[1], (640, 480))[0, 0] == 1.0  # the sliver lies inside the larger part
    away = frames[0] + [100.0, 0.0, 100.0, 0.0]  # the same boxes off the border: plain IoU
    assert border_overlap(away, frames[1] + [100.0, 0.0, 100.0, 0.0], (640, 480))[0, 0] < 0.05


def test_a_track_leaving_the_image_is_predicted_inside_it_for_matching_too() -> None:
    t = tracker(method=Method.CORNERS)
    for f in range(4):  # moving right by 60 px a frame towards the right border
        t.update(f, frame_of([chain((SIZE[0] - 260 + 60 * f, 200), ARM_A)]), SIZE)
    boxes = t.by_category["robot"].predicted(6, SIZE)
    assert len(boxes) and (boxes[:, [0, 2]] <= SIZE[0]).all() and (boxes >= 0).all()
    assert np.array_equal(boxes, t.predict(6, SIZE).boxes)  # the boxes matched are the boxes shown


def test_the_first_frame_confirms_its_instances_at_once() -> None:
    t = tracker(confirm_hits=3)
    first = t.update(0, frame_of([chain((200, 240), ARM_A), chain((450, 240), ARM_B)]), SIZE)
    assert (first.track_ids >= 1).all()
    later = t.update(1, frame_of([chain((201, 240), ARM_A), chain((450, 240), ARM_B), chain((330, 60), ARM_A)]), SIZE)
    assert later.track_ids[:2].tolist() == first.track_ids.tolist() and later.track_ids[2] == NO_TRACK


def test_a_confirmed_track_keeps_its_instance_from_a_tentative_one_that_fits_it_better() -> None:
    t = tracker(confirm_hits=2)
    a = t.update(0, frame_of([chain((200, 240), ARM_A)]), SIZE).track_ids[0]
    # a tentative track born beside it, its box where the arm is about to be, its chain the arm's own
    t.update(1, frame_of([chain((200, 240), ARM_A), chain((230, 240), ARM_A)]), SIZE)
    only = t.update(2, frame_of([chain((228, 240), ARM_A)]), SIZE)  # the arm moved onto the tentative box
    assert only.track_ids[0] == a


def test_the_box_filter_restarts_where_a_border_cuts_the_box() -> None:
    # a box sliding in from the left border at 10 px a frame: while cut, its width grows and its centre
    # moves at half the speed; once in, it must be predicted at its true speed and width
    t = tracker(method=Method.KALMAN)
    def box(f: int) -> np.ndarray:
        right = 20.0 + 10 * f
        return np.array([[max(right - 100.0, 0.0), 200.0, right, 300.0]])
    for f in range(14):  # in fully from frame 8
        t.update(f, Instances(box(f), np.ones(1), np.array(["robot"]), np.zeros((1, 7, 3))), SIZE)
    predicted, true = t.predict(16, SIZE).boxes[0], box(16)[0]
    assert abs((predicted[2] - predicted[0]) - 100.0) < 1.0  # learnt from the cut frames: 22 px too narrow
    assert np.abs(predicted - true).max() < 8.0  # (26 px behind); the speed is learnt from six frames in


def test_the_overlap_fallback_takes_plain_iou_before_the_border_rule() -> None:
    # two arms at the left border, neither with joints: by intersection over the smaller box the small
    # one's new box lies inside the large one's as well, and greedy order would give it away
    t = tracker()
    large, small = np.array([0.0, 100.0, 120.0, 300.0]), np.array([0.0, 240.0, 40.0, 300.0])
    def frame(boxes: list[np.ndarray]) -> Instances:
        n = len(boxes)
        return Instances(np.stack(boxes), np.ones(n), np.full(n, "robot"), np.zeros((n, 7, 3)))
    first = t.update(0, frame([large, small]), SIZE).track_ids
    # unmatched by the chains' pass (IoU 0.41 and 0.54, under its 0.65); the small box's old one lies wholly
    # in the large one's new box (1.0 by the border rule), which greedy would take first
    moved = t.update(1, frame([small + np.array([0, 25, 0, 25]), large + np.array([0, 60, 0, 60])]), SIZE).track_ids
    assert moved.tolist() == first[::-1].tolist()


def test_a_tentative_track_is_predicted_and_a_pose_found_in_its_box_confirms_it() -> None:
    t = tracker(confirm_hits=2)
    t.update(0, frame_of([]), SIZE)
    assert t.update(1, frame_of([chain((200, 240), ARM_A)]), SIZE).track_ids[0] == NO_TRACK
    roi = t.predict(2, SIZE)  # the detector missed it in frame 2: the tracker's box is where to look
    assert len(roi) == 1 and roi.track_ids[0] >= 1
    again = t.update(2, frame_of([chain((201, 240), ARM_A)]).with_track_ids(roi.track_ids), SIZE)
    assert again.track_ids.tolist() == roi.track_ids.tolist()


def _full_kalman_step(x: np.ndarray, p: np.ndarray, dt: float, box: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One 8-state filter step with the full matrices (ByteTrack's model, the reference for the per-axis one)."""
    f = np.eye(8)
    f[range(4), range(4, 8)] = dt
    w, h = x[2:4]
    q = np.diag(np.r_[(np.array([w, h, w, h]) / 20) ** 2, (np.array([w, h, w, h]) / 160) ** 2]) * max(dt, 1)
    x, p = f @ x, f @ p @ f.T + q
    z = np.r_[(box[:2] + box[2:]) / 2, np.maximum(box[2:] - box[:2], 1.0)]
    size = np.maximum(x[2:4], 1.0)  # the predicted state's size, as ByteTrack's project: not the measured box's
    r = np.diag((np.r_[size, size] / 20) ** 2)
    hm = np.eye(4, 8)
    gain = p @ hm.T @ np.linalg.inv(hm @ p @ hm.T + r)
    return x + gain @ (z - hm @ x), (np.eye(8) - gain @ hm) @ p


def test_the_per_axis_kalman_step_is_the_full_matrix_filter() -> None:
    rng = np.random.default_rng(3)
    boxes = np.cumsum(rng.uniform(-8, 12, (12, 2, 4)), axis=0) + np.array([100, 80, 220, 260])
    x, p = kalman_start(boxes[0])
    full = [(x[i], np.diag(np.r_[p[i, 0], p[i, 2]])) for i in range(2)]
    for step, dt in zip(boxes[1:], [1, 1, 3, 1, 2, 1, 1, 5, 1, 1, 1], strict=True):
        x, p = kalman_step(x, p, np.full(2, float(dt)), step)
        full = [_full_kalman_step(fx, fp, dt, step[i]) for i, (fx, fp) in enumerate(full)]
    for i, (fx, fp) in enumerate(full):
        assert np.allclose(x[i], fx, rtol=1e-12, atol=1e-9)
        blocks = np.stack([np.diag(fp)[:4], np.diag(fp, 4), np.diag(fp)[4:]])
        assert np.allclose(p[i], blocks, rtol=1e-12, atol=1e-12)
        assert np.allclose(fp - np.diag(np.diag(fp)) - np.diag(np.diag(fp, 4), 4) - np.diag(np.diag(fp, 4), -4), 0)


def test_pose_similarity_over_half_the_pairs_is_the_mean_over_every_ordered_pair() -> None:
    rng = np.random.default_rng(5)
    kps = np.stack([chain((rng.uniform(150, 450), rng.uniform(150, 300)), rng.uniform(-np.pi, np.pi, 6))
                    for _ in range(6)])
    kps[1, 4:, 2] = 0.0  # joints not found
    kps[3, 1, 1] = kps[3, 0, 1]  # a horizontal link: +0 and -0 in y
    kps[2, 3, :2] = kps[2, 2, :2]  # two joints on one pixel: atan2 calls the zero vector 0 both ways
    d = describe(kps, np.array([box_of(k) for k in kps]), SIZE, 0.5)
    diff = np.abs(d.angles[:, None] - d.angles[None])
    per_pair = 0.5 * (1 - np.minimum(diff, 2 * np.pi - diff) / np.pi)
    b_norm = np.sqrt((d.areas[:, None] + d.areas[None]) / 2) / d.diagonal
    per_pair += 0.5 * np.maximum(1 - np.abs(d.lengths[:, None] - d.lengths[None]) / b_norm[..., None], 0)
    both = d.valid[:, None] & d.valid[None]
    every = (per_pair * both).sum(axis=2) / both.sum(axis=2)
    for rows in ([0, 1, 3, 4, 5], list(range(6))):  # the forward half alone; every pair (a zero vector)
        mean, enough = pose_similarity(d.take(rows), d.take(rows), SimilarityWeights())
        assert enough.all() and np.allclose(mean, every[np.ix_(rows, rows)], rtol=0, atol=1e-12)
    assert not pose_similarity(d.take([1]), d.take([1]), SimilarityWeights(min_pairs=13))[1].any()  # 4 joints: 12
    assert pose_similarity(d.take([1]), d.take([1]), SimilarityWeights(min_pairs=12))[1].all()


def test_a_prediction_for_a_frame_before_the_last_is_refused() -> None:
    t = tracker()
    for f in range(3):
        t.update(5 + f, frame_of([chain((200 + 10 * f, 240), ARM_A)]), SIZE)
    assert len(t.predict(7, SIZE)) == 1 and len(t.predict(8, SIZE)) == 1
    assert len(t.predict(6, SIZE)) == 0 and t.refused_frames == 1


def with_boxes(poses: list[np.ndarray], boxes: list[np.ndarray], scores: list[float] | None = None) -> Instances:
    n = len(poses)
    return Instances(np.array(boxes, float).reshape(-1, 4), np.array(scores or [1.0] * n), np.full(n, "robot"),
                     np.stack(poses))


def test_a_zero_area_box_matched_on_its_pose_leaves_the_box_filter_as_it_was() -> None:
    t = tracker(method=Method.KALMAN)
    poses = [chain((100 + 5 * f, 240), ARM_A) for f in range(6)]
    for f in range(4):
        t.update(f, frame_of([poses[f]]), SIZE)
    size = np.diff(t.predict(4, SIZE).boxes[0].reshape(2, 2), axis=0)[0]
    centre = box_of(poses[4])[:2] / 2 + box_of(poses[4])[2:] / 2
    for bad in ([*centre, *centre], [*centre + 5, *centre - 5]):  # a point; an inverted box
        t4 = tracker(method=Method.KALMAN)
        for f in range(4):
            t4.update(f, frame_of([poses[f]]), SIZE)
        tid = t4.predict(4, SIZE).track_ids[0]
        assert t4.update(4, with_boxes([poses[4]], [np.array(bad)]), SIZE).track_ids[0] == tid  # by its pose
        after = t4.predict(5, SIZE).boxes[0]
        assert np.diff(after.reshape(2, 2), axis=0)[0] == pytest.approx(size, rel=0.1)
        assert np.abs(after - box_of(poses[5])).max() < 6.0


def test_no_track_is_born_of_a_box_that_is_no_box() -> None:
    t = tracker(method=Method.KALMAN, confirm_hits=1)
    pose = chain((200, 240), ARM_A)
    centre = box_of(pose)[:2] / 2 + box_of(pose)[2:] / 2
    got = t.update(0, with_boxes([pose], [np.array([*centre, *centre])]), SIZE)  # a point: a filter of 1x1
    assert got.track_ids[0] == NO_TRACK and len(t.by_category["robot"].tracks) == 0
    assert t.update(1, frame_of([pose]), SIZE).track_ids[0] > 0  # the same robot with its box starts one


def test_a_pose_without_joints_keeps_the_tracks_chain_for_reidentification() -> None:
    t = tracker(max_missed=2, reid_frames=50)
    a = chain((200, 240), ARM_A)
    first = t.update(0, frame_of([a]), SIZE).track_ids[0]
    blind = a.copy()
    blind[:, 2] = 0.0
    assert t.update(1, frame_of([blind]), SIZE).track_ids[0] == first  # by its box
    for f in range(2, 10):
        t.update(f, frame_of([]), SIZE)
    assert t.update(10, frame_of([chain((420, 100), ARM_A)]), SIZE).track_ids[0] == first


def test_track_descriptors_in_another_image_size_are_the_pose_described_there() -> None:
    t = tracker()
    a = chain((200, 240), ARM_A)
    t.update(0, frame_of([a]), SIZE)
    d, ref = t.by_category["robot"].tracks.descriptor((1280, 960)), describe(a[None], box_of(a)[None], (1280, 960), 0.5)
    assert d.diagonal == ref.diagonal and np.allclose(d.lengths, ref.lengths) and np.array_equal(d.valid, ref.valid)


def test_two_instances_claiming_one_track_update_it_once_with_the_higher_scored() -> None:
    t = tracker()
    a = chain((200, 240), ARM_A)
    tid = t.update(0, frame_of([a]), SIZE).track_ids[0]
    near = chain((203, 240), ARM_A)
    claims = with_boxes([a, near], [box_of(a), box_of(near)], [0.4, 0.9]).with_track_ids(np.array([tid, tid]))
    out = t.update(1, claims, SIZE).track_ids
    assert out.tolist() == [NO_TRACK, tid]
    tracks = t.by_category["robot"].tracks
    assert tracks.frames[0, :3].tolist() == [1, 0, -1] and tracks.boxes[0, 0] == pytest.approx(box_of(near))


def test_a_claim_whose_chain_is_another_robots_is_matched_like_any_instance() -> None:
    t = tracker()
    a, b = chain((150, 240), ARM_A), chain((450, 240), ARM_B)
    ids = t.update(0, frame_of([a, b]), SIZE).track_ids
    # the tracker's box for track a came back with b's chain beside b, and the detector missed b
    roi = frame_of([chain((445, 240), ARM_B)]).with_track_ids(ids[:1])
    assert t.update(1, roi, SIZE).track_ids.tolist() == [ids[1]]
    assert t.by_category["robot"].tracks.frames[0, 0] == 0  # track a saw nothing


def test_a_claim_judged_another_chain_that_no_track_takes_starts_none() -> None:
    t = tracker()
    ids = t.update(0, frame_of([chain((150, 240), ARM_A)]), SIZE).track_ids
    # the tracker's box for a came back with another chain in it, and no track is that chain's: no id, no new track
    roi = frame_of([chain((150, 240), ARM_B)]).with_track_ids(ids)
    assert t.update(1, roi, SIZE).track_ids.tolist() == [NO_TRACK]
    assert t.by_category["robot"].tracks.ids.tolist() == ids.tolist()


def test_box_overlap_never_matches_a_pose_judged_to_be_another() -> None:
    t = tracker()
    a = chain((200, 240), ARM_A)
    first = t.update(0, frame_of([a]), SIZE).track_ids[0]
    t.update(1, frame_of([a]), SIZE)
    other = chain((200, 240), ARM_B)  # another chain, its box half over the arm's
    box = box_of(a) + np.array([40, 0, 40, 0])
    d = describe(np.stack([a, other]), np.stack([box_of(a), box]), SIZE, 0.5)
    pose, enough = pose_similarity(d.take([0]), d.take([1]), SimilarityWeights())
    assert enough[0, 0] and pose[0, 0] < 0.6  # judged, and different
    assert t.update(2, with_boxes([other], [box]), SIZE).track_ids[0] not in (first, NO_TRACK)


BIG = (1920, 1080)  # wide enough that a return across it lies outside the gate of a small arm


def small_arm(origin: tuple[float, float], angles: np.ndarray = ARM_A) -> np.ndarray:
    return chain(origin, angles, link=15.0)


@pytest.mark.parametrize("hidden", [5, 12])
def test_a_robot_back_elsewhere_gets_its_id_whether_it_was_hidden_briefly_or_long(hidden: int) -> None:
    t = tracker(max_missed=10, reid_frames=50)
    first = t.update(0, frame_of([small_arm((200, 500))]), BIG).track_ids[0]
    t.update(1, frame_of([small_arm((201, 500))]), BIG)
    for f in range(2, 2 + hidden):
        t.update(f, frame_of([]), BIG)
    back = t.update(2 + hidden, frame_of([small_arm((1600, 300))]), BIG).track_ids[0]
    assert back == first


def test_no_reidentification_where_reid_frames_is_zero() -> None:
    t = tracker(max_missed=10, reid_frames=0)
    first = t.update(0, frame_of([small_arm((200, 500))]), BIG).track_ids[0]
    for f in range(1, 6):
        t.update(f, frame_of([]), BIG)
    assert t.update(6, frame_of([small_arm((1600, 300))]), BIG).track_ids[0] not in (first, NO_TRACK)


@pytest.mark.parametrize(("veto", "same"), [(0.0, True), (0.6, False)])
def test_overlap_veto_lets_the_overlap_pass_match_poses_judged_only_weakly_other(veto: float, same: bool) -> None:
    """The pair above (pose similarity 0.50): with `overlap_veto` 0 the box overlap matches it to the arm's track
    (the joints of a detection may be that noisy), with 0.6 it is vetoed as with the default."""
    t = tracker(overlap_veto=veto)
    a = chain((200, 240), ARM_A)
    first = t.update(0, frame_of([a]), SIZE).track_ids[0]
    t.update(1, frame_of([a]), SIZE)
    box = box_of(a) + np.array([40, 0, 40, 0])
    got = t.update(2, with_boxes([chain((200, 240), ARM_B)], [box]), SIZE).track_ids[0]
    assert bool(got == first) == same, (got, first)
