"""Mining's rules on hand-made application results, and the audit of mined boxes against ground truth."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ropose.app.source import SourceFrame
from ropose.app.stream import FrameResult
from ropose.finetune.config import MiningConfig
from ropose.finetune.mine import (
    DETECTOR_RULE,
    MINED_RULE,
    MinedFrame,
    MinedInstance,
    Referee,
    admit,
    audit,
    joints_box,
)
from ropose.instances import Instances
from ropose.structures import Box

CFG = MiningConfig(min_joints=5, keypoint_score=0.5, box_enlarge=0.1, min_box_side=8.0, max_inside=0.5)
IMAGE = np.zeros((120, 160, 3), np.uint8)


def _pose(x0: float, y0: float, found: int, score: float = 0.9) -> np.ndarray:
    kp = np.stack([x0 + np.arange(7) * 6.0, y0 + np.arange(7) * 4.0, np.full(7, score)], axis=1)
    kp[found:, 2] = 0.1
    return kp


def _result(rows: list[tuple[tuple[float, float, float, float], np.ndarray, bool]], detected: bool = True
            ) -> FrameResult:
    boxes = np.array([r[0] for r in rows], dtype=np.float64).reshape(-1, 4)
    kp = np.stack([r[1] for r in rows]) if rows else np.zeros((0, 7, 3))
    robots = Instances(boxes, np.full(len(rows), 0.8), np.array(["robot"] * len(rows)), kp)
    frame = SourceFrame(3, "cam0/000003", IMAGE, "cam0")
    return FrameResult(frame, {"robot": robots}, {"robot": np.array([r[2] for r in rows], bool)}, detected, {})


def test_a_frame_the_detector_covered_is_not_admitted() -> None:
    assert admit(_result([((10, 10, 60, 50), _pose(12, 12, 7), False)]), CFG) == (None, "no_miss")


def test_a_confirmed_tracker_box_is_admitted_with_its_joints_box_and_the_detections() -> None:
    rows = [((10, 10, 60, 50), _pose(12, 12, 7), False), ((100, 60, 150, 100), _pose(105, 65, 6), True)]
    instances, reason = admit(_result(rows), CFG)
    assert reason == "admitted" and instances is not None
    assert [i.rule for i in instances] == [DETECTOR_RULE, MINED_RULE]
    assert instances[0].box.as_xyxy() == (10, 10, 60, 50)  # a detection keeps the detector's box
    mined = instances[1]
    assert mined.joints == 6 and mined.score == pytest.approx(0.9)
    # the six found joints span x 105..135, y 65..85; each side grows by 0.1 x the diagonal, clipped at 160
    tight = np.array([105.5, 65.5, 135.5, 85.5])
    margin = 0.1 * np.hypot(30, 20)
    assert np.allclose(mined.box.as_xyxy(), [tight[0] - margin, tight[1] - margin, min(160, tight[2] + margin),
                                             tight[3] + margin])


def test_a_weak_pose_rejects_the_whole_frame() -> None:
    rows = [((100, 60, 150, 100), _pose(105, 65, 6), True), ((10, 10, 60, 50), _pose(12, 12, 4), True)]
    assert admit(_result(rows), CFG) == (None, "weak_pose")


def test_a_tracker_box_the_app_left_out_for_its_weak_pose_rejects_the_frame_too() -> None:
    rows = [((0, 0, 60, 50), _pose(5, 5, 7), False), ((100, 60, 150, 100), _pose(105, 65, 6), True)]
    assert admit(_result(rows), CFG)[1] == "admitted"
    dropped = replace(_result(rows), weak={"robot": np.array([[70.0, 0.0, 95.0, 40.0]])})  # 0-2 joints: not kept
    assert admit(dropped, CFG) == (None, "weak_pose")
    ghost = replace(_result(rows), weak={"robot": np.array([[10.0, 10.0, 40.0, 40.0]])})  # inside the detection
    assert admit(ghost, CFG)[1] == "admitted"


def test_a_tracker_box_inside_a_detection_is_part_of_it_not_a_miss() -> None:
    rows = [((0, 0, 100, 80), _pose(5, 5, 7), False), ((30, 20, 70, 60), _pose(32, 22, 7), True)]
    assert admit(_result(rows), CFG) == (None, "no_miss")


def test_a_weak_ghost_inside_a_detection_does_not_reject_a_frame_with_a_real_miss() -> None:
    rows = [((0, 0, 100, 80), _pose(5, 5, 7), False), ((30, 20, 70, 60), _pose(32, 22, 2), True),
            ((110, 60, 158, 100), _pose(112, 65, 6), True)]
    instances, reason = admit(_result(rows), CFG)
    assert reason == "admitted" and instances is not None
    assert [i.rule for i in instances] == [DETECTOR_RULE, MINED_RULE]  # the ghost left out, the miss mined


def test_frames_the_detector_skipped_or_could_not_read_are_not_mined() -> None:
    rows = [((100, 60, 150, 100), _pose(105, 65, 6), True)]
    assert admit(_result(rows, detected=False), CFG) == (None, "not_detected")
    frame = FrameResult(SourceFrame(0, "x", None, error="bad"), {}, {}, False, {})
    assert admit(frame, CFG) == (None, "unreadable")


def test_a_thin_mined_box_is_refused() -> None:
    kp = _pose(100, 60, 7)
    kp[:, 1] = 60.0  # every joint on one row: a box 1 px high grows to ~8 px
    rows = [((100, 55, 140, 65), kp, True)]
    assert admit(_result(rows), CFG.model_copy(update={"box_enlarge": 0.0})) == (None, "thin_box")


def test_joints_box_takes_only_the_found_joints() -> None:
    kp = _pose(10, 10, 7)
    seen = np.array([True, True, False, False, False, False, False])
    assert joints_box(kp, seen, 0.0, (160, 120)).as_xyxy() == (10.5, 10.5, 16.5, 14.5)


def _mined(box: tuple[float, float, float, float], rule: str = MINED_RULE) -> MinedInstance:
    return MinedInstance("robot", Box(x0=box[0], y0=box[1], x1=box[2], y1=box[3]), rule, 0.9, 7, np.zeros((7, 3)))


def test_the_audit_tells_right_loose_ghost_and_unlabelled() -> None:
    truth = {("s", "a"): Instances(np.array([[0, 0, 40, 40], [100, 0, 140, 40]]), np.ones(2), np.array(["robot"] * 2)),
             ("s", "b"): Instances(np.array([[0, 0, 40, 40], [60, 60, 100, 100]]), np.ones(2),
                                   np.array(["robot"] * 2))}
    frames = [MinedFrame("s", "a", 0, IMAGE, [_mined((0, 0, 40, 40), DETECTOR_RULE), _mined((102, 2, 140, 40))]),
              MinedFrame("s", "b", 1, IMAGE, [_mined((0, 0, 80, 80)), _mined((200, 200, 220, 220))])]
    result = audit(frames, truth)
    m = result.mined
    assert (m.labels, m.correct, m.loose, m.ghost) == (3, 1, 1, 1)
    # frame b: the loose box (IoU 0.25) covers its first robot; its second (60..100) no label holds
    assert result.unlabelled == 1 and result.wrong_frames == 1 and m.precision == pytest.approx(1 / 3)
    missing = audit([MinedFrame("s", "b", 1, IMAGE, [_mined((0, 0, 40, 40))])], truth)
    assert missing.unlabelled == 1 and missing.mined.correct == 1 and missing.wrong_frames == 1


def test_the_audit_judges_the_detections_taught_beside_the_mined_boxes() -> None:
    truth = {("s", "a"): Instances(np.array([[0, 0, 40, 40]]), np.ones(1), np.array(["robot"]))}
    # a correct mined box, and a false detection where nothing is: the frame teaches a robot that is not there
    frame = MinedFrame("s", "a", 0, IMAGE, [_mined((0, 0, 40, 40)), _mined((60, 60, 95, 95), DETECTOR_RULE)])
    result = audit([frame], truth)
    assert (result.mined.correct, result.detected.labels, result.detected.ghost) == (1, 1, 1)
    assert result.wrong_frames == 1 and result.labels_precision == pytest.approx(0.5)
    assert result.as_metrics()["detector_ghost"] == 1 and result.as_metrics()["precision_0.5"] == 1.0


def test_a_box_whose_best_match_is_taken_takes_the_next_free_one() -> None:
    # two robots side by side; the detection takes the left one, the mined box overlaps both at IoU >= 0.5
    truth = {("s", "a"): Instances(np.array([[0, 0, 40, 40], [8, 0, 48, 40]]), np.ones(2), np.array(["robot"] * 2))}
    frame = MinedFrame("s", "a", 0, IMAGE, [_mined((0, 0, 40, 40), DETECTOR_RULE), _mined((2, 0, 42, 40))])
    result = audit([frame], truth)
    assert (result.mined.correct, result.mined.duplicate, result.wrong_frames) == (1, 0, 0)


def _with(result: FrameResult, category: str, boxes: list[tuple[float, float, float, float]]) -> FrameResult:
    """``result`` with ``category`` detections (box only) added."""
    found = Instances(np.array(boxes, dtype=np.float64), np.full(len(boxes), 0.7), np.array([category] * len(boxes)),
                      np.zeros((len(boxes), 0, 3)))
    return replace(result, instances={**result.instances, category: found},
                   from_tracker={**result.from_tracker, category: np.zeros(len(boxes), bool)})


def test_a_tracker_box_inside_a_detection_of_another_category_is_no_miss() -> None:
    rows = [((10, 10, 60, 50), _pose(12, 12, 7), False), ((100, 60, 150, 100), _pose(105, 65, 6), True)]
    assert admit(_with(_result(rows), "person", [(95, 55, 155, 110)]), CFG) == (None, "no_miss")
    # the same person elsewhere leaves the miss a miss
    assert admit(_with(_result(rows), "person", [(0, 60, 40, 110)]), CFG)[1] == "admitted"


def test_a_tracker_box_whose_joints_lie_inside_a_detection_is_no_miss() -> None:
    # the tracker's box reaches far beyond the person, but the joints it found are on it
    rows = [((10, 10, 60, 50), _pose(12, 12, 7), False), ((100, 40, 159, 119), _pose(105, 65, 6), True)]
    assert admit(_with(_result(rows), "person", [(100, 60, 145, 95)]), CFG) == (None, "no_miss")
    assert admit(_result(rows), CFG)[1] == "admitted"


def test_what_the_referee_calls_mistaken_is_no_miss_and_a_mistaken_detection_rejects_the_frame() -> None:
    rows = [((10, 10, 60, 50), _pose(12, 12, 7), False), ((100, 60, 150, 100), _pose(105, 65, 6), True)]
    assert admit(_result(rows), CFG, {"robot": np.array([False, True])}) == (None, "no_miss")
    assert admit(_result(rows), CFG, {"robot": np.array([True, False])}) == (None, "mistaken")
    assert admit(_result(rows), CFG, {"robot": np.array([False, False])})[1] == "admitted"


def test_the_shipped_person_network_calls_people_posed_as_robots_mistaken_and_robots_not() -> None:
    from ropose.dataset import open_split
    from ropose.pose.predict import PoseEstimator
    from ropose.shipped import DETECTOR, POSE_PERSON, POSE_ROBOT, SAMPLE_DIR, card_path, shipped, shipped_model

    if shipped(POSE_PERSON) is None or shipped(POSE_ROBOT) is None:
        pytest.skip("no person and robot networks ship in this checkout")
    robot_net = PoseEstimator.load(None, "cpu", bf16=False)
    referee = Referee.from_config(PoseEstimator.load(shipped_model(POSE_PERSON), "cpu", bf16=False), MiningConfig())
    assert referee is not None and referee.judged == "robot"
    called: dict[str, list[bool]] = {"robot": [], "person": []}
    for frame in open_split(card_path(DETECTOR).parent / SAMPLE_DIR):
        image = frame.rgb()
        for category in called:
            boxes = np.array([i.box.as_xyxy() for i in frame.label.instances if i.category == category and i.box])
            if not len(boxes):
                continue
            asked = Instances(boxes, np.ones(len(boxes)), np.full(len(boxes), "robot"))
            posed = robot_net.predict([image], [asked])[0]
            result = FrameResult(SourceFrame(frame.label.frame, "cam0", image, "cam0"), {"robot": posed},
                                 {"robot": np.ones(len(boxes), bool)}, True, {})  # as the tracker's boxes
            called[category] += referee.mistaken(result)["robot"].tolist()
            # a frame with no tracker box can mine nothing: the person network is not asked
            assert referee.mistaken(replace(result, from_tracker={"robot": np.zeros(len(boxes), bool)})) == {}
    # the sample's 40 people and 20 robots: all 40 and none of the 20 when this was written
    assert np.mean(called["person"]) >= 0.9 and np.mean(called["robot"]) <= 0.05, called
