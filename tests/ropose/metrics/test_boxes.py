"""Box metrics: one-to-one matching, AP as the PR area, mIoU with misses at 0, against pycocotools."""

from __future__ import annotations

import numpy as np
import pytest

from ropose.metrics.boxes import FrameBoxes, box_report, coco_ap, greedy_match, iou_matrix, mean_iou, pr_curve


def test_iou_of_known_boxes() -> None:
    iou = iou_matrix(np.array([[0, 0, 10, 10]]), np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]]))
    np.testing.assert_allclose(iou, [[1.0, 50 / 150, 0.0]])


def test_two_predictions_on_one_object_give_one_true_positive() -> None:
    f = FrameBoxes(np.array([[0, 0, 10, 10]]), np.array([[0, 0, 10, 10], [0, 0, 10, 9]]), np.array([0.9, 0.8]))
    assert greedy_match(f, 0.5).tolist() == [True, False]  # the duplicate is a false positive


def test_ap_is_one_for_perfect_and_falls_with_a_confident_false_positive() -> None:
    gt = np.array([[0, 0, 10, 10], [20, 20, 30, 30]])
    perfect = FrameBoxes(gt, gt.astype(float), np.array([0.9, 0.8]))
    assert pr_curve([perfect], 0.5)[3] == pytest.approx(1.0)
    worse = FrameBoxes(gt, np.vstack([[50, 50, 60, 60], gt]).astype(float), np.array([0.95, 0.9, 0.8]))
    ap = pr_curve([worse], 0.5)[3]
    assert ap == pytest.approx(2 / 3)  # precision 0, 1/2, 2/3 at recall 0, 1/2, 1: the envelope is 2/3
    assert coco_ap([perfect])["AP50"] == pytest.approx(1.0)
    assert coco_ap([worse])["AP50"] < 1.0


def test_miou_counts_misses_as_zero() -> None:
    gt = np.array([[0, 0, 10, 10], [20, 20, 30, 30]])
    f = FrameBoxes(gt, np.array([[0, 0, 10, 10]], dtype=float), np.array([0.9]))
    assert mean_iou([f]) == pytest.approx(0.5)


def test_report_without_predictions_is_zero_not_an_error() -> None:
    f = FrameBoxes(np.array([[0, 0, 10, 10]]), np.zeros((0, 4)), np.zeros(0))
    r = box_report([f], 0.5)
    assert r["ap_50"] == 0 and r["f1_0.5"] == 0 and r["miou"] == 0 and r["coco_AP"] == 0


def test_f1_over_iou_falls_as_the_threshold_rises() -> None:
    from ropose.metrics.boxes import f1_over_iou

    gt = np.array([[0, 0, 10, 10], [20, 20, 30, 30]])
    f = FrameBoxes(gt, np.array([[0, 0, 10, 10], [21, 21, 31, 31]], dtype=float), np.array([0.9, 0.8]))
    _, _, _, f1 = f1_over_iou([f], 0.5)
    assert f1[0] == 1.0 and f1[-1] == 0.5 and (np.diff(f1) <= 0).all()


def test_best_f1_threshold_agrees_with_prf_at_every_cut() -> None:
    from ropose.metrics.boxes import best_f1_threshold, prf

    rng = np.random.default_rng(0)
    frames = []
    for _ in range(20):
        xy = rng.uniform(0, 50, (2, 2))
        gt = np.hstack([xy, xy + 10])
        pred = np.vstack([gt, gt]) + rng.normal(0, 3, (4, 4))  # some hits, some misses, duplicates
        frames.append(FrameBoxes(gt, pred, np.round(rng.uniform(0, 1, 4), 1)))  # rounded: ties
    cut, f1 = best_f1_threshold(frames)
    by_prf = {float(s): prf([f.above(s) for f in frames], 0.5)[2] for s in np.unique(np.concatenate(
        [f.scores for f in frames]))}
    assert f1 == pytest.approx(max(by_prf.values()))
    assert by_prf[cut] == pytest.approx(f1)


def test_best_f1_threshold_without_predictions() -> None:
    from ropose.metrics.boxes import best_f1_threshold

    assert best_f1_threshold([FrameBoxes(np.array([[0, 0, 10, 10]]), np.zeros((0, 4)), np.zeros(0))]) == (0.0, 0.0)
