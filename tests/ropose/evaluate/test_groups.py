"""Recall per group of ground truths counts each group's own boxes only."""

from __future__ import annotations

import numpy as np
import pytest

from ropose.evaluate.groups import error_kinds, recall_by_group
from ropose.metrics.boxes import FrameBoxes


def test_recall_per_group() -> None:
    gt = np.array([[0.0, 0, 10, 10], [20, 20, 30, 30], [50, 50, 60, 60]])
    # the first box found, the second found by a low-scoring box only, the third missed
    frame = FrameBoxes(gt, np.array([[0.0, 0, 10, 10], [20, 20, 30, 30]]), np.array([0.9, 0.2]))
    groups = {"all": [np.ones(3, bool)], "first": [np.array([True, False, False])],
              "rest": [np.array([False, True, True])], "none": [np.zeros(3, bool)]}
    out = recall_by_group([frame], groups, score_cut=0.5)
    assert out["all"].instances == 3 and out["all"].recall == {0.5: pytest.approx(1 / 3)}
    assert out["first"].recall[0.5] == 1.0 and out["rest"].recall[0.5] == 0.0
    assert recall_by_group([frame], groups, score_cut=0.1)["rest"].recall[0.5] == 0.5
    assert out["none"].instances == 0 and np.isnan(out["none"].recall[0.5])
    with pytest.raises(ValueError, match="group 'all'"):
        recall_by_group([frame, frame], {"all": groups["all"]}, 0.5)


def test_loose_threshold_counts_loose_boxes() -> None:
    # a box of IoU 0.25 with its ground truth: a hit at 0.2, a miss at 0.5
    frame = FrameBoxes(np.array([[0.0, 0, 10, 10]]), np.array([[0.0, 0, 10, 2.5]]), np.array([0.9]))
    out = recall_by_group([frame], {"all": [np.ones(1, bool)]}, 0.5, iou_thresholds=(0.5, 0.2))
    assert out["all"].recall == {0.5: 0.0, 0.2: 1.0}


def test_error_kinds_name_each_false_positive_and_miss() -> None:
    gt = np.array([[0.0, 0, 10, 10], [20, 20, 30, 30], [50, 50, 60, 60], [80, 80, 90, 90]])
    pred = np.array([[0.0, 0, 10, 10],     # found
                     [0.5, 0, 10, 10],     # a second box on the found robot: duplicate
                     [20, 20, 30, 22],     # a fifth of the second robot: part (that robot a loose miss)
                     [100, 100, 110, 110],  # on a person
                     [150, 150, 160, 160],  # on nothing
                     [50, 50, 60, 60]])    # the third robot, scored under the cut
    scores = np.array([0.9, 0.8, 0.7, 0.7, 0.7, 0.1])
    robots = FrameBoxes(gt, pred, scores)
    people = FrameBoxes(np.array([[100.0, 100, 110, 110]]), np.zeros((0, 4)), np.zeros(0))
    out = error_kinds([robots], [people], score_cut=0.5)
    assert out == {"fp.duplicate": 1, "fp.part": 1, "fp.other_class": 1, "fp.background": 1, "miss.taken": 0,
                   "miss.scored_low": 1, "miss.loose": 1, "miss.no_box": 1}  # the fourth: no box


def test_a_miss_whose_box_went_to_another_robot_is_taken_not_scored_low() -> None:
    # two robots nearly on top of each other and one confident box: it goes to one, the other is not "low"
    gt = np.array([[0.0, 0, 10, 10], [0.5, 0, 10.5, 10]])
    robots = FrameBoxes(gt, np.array([[0.2, 0, 10.2, 10]]), np.array([0.9]))
    people = FrameBoxes(np.zeros((0, 4)), np.zeros((0, 4)), np.zeros(0))
    out = error_kinds([robots], [people], score_cut=0.5)
    assert out["miss.taken"] == 1 and out["miss.scored_low"] == 0
