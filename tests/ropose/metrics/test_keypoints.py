from __future__ import annotations

import numpy as np
import pytest

from ropose.metrics.keypoints import KeypointErrors, summary


def test_pck_counts_joints_within_alpha_of_the_reference() -> None:
    gt = np.zeros((2, 3, 2))
    pred = gt.copy()
    pred[0, :, 0] = [1.0, 3.0, 9.0]  # distances 1, 3, 9 with ref 10
    pred[1, :, 0] = [0.0, 6.0, 100.0]
    valid = np.array([[True, True, True], [True, True, False]])
    e = KeypointErrors.compute(pred, gt, valid, np.array([10.0, 10.0]))
    per_joint, combined = e.pck(0.5)
    assert per_joint.tolist() == [1.0, 0.5, 0.0] and combined == pytest.approx(3 / 5)
    assert e.pck(0.2)[1] == pytest.approx(2 / 5)
    assert e.counted() == 5
    stats = e.pixel_stats()
    assert stats["mean"][1] == pytest.approx(4.5) and stats["median"][0] == pytest.approx(0.5)


def test_curve_is_monotone_and_summary_is_flat() -> None:
    rng = np.random.default_rng(0)
    gt = rng.uniform(0, 100, (50, 7, 2))
    pred = gt + rng.normal(0, 5, gt.shape)
    e = KeypointErrors.compute(pred, gt, np.ones((50, 7), bool), np.full(50, 20.0))
    _, combined = e.pck_curve(np.linspace(0, 1, 11))
    assert (np.diff(combined) >= 0).all() and combined[0] == 0 and combined[-1] > 0.9
    s = summary(e, tuple(f"J{i}" for i in range(7)))
    assert {"pck_0.2", "pck_0.5", "pck_0.8", "px_mean", "pck_0.2.J3", "px_var.J6"} <= s.keys()


def test_zero_reference_and_shape_errors() -> None:
    e = KeypointErrors.compute(np.ones((1, 2, 2)), np.zeros((1, 2, 2)), np.ones((1, 2), bool), np.zeros(1))
    assert e.counted() == 0 and np.isnan(e.pck(0.2)[1])
    with pytest.raises(ValueError, match="shape"):
        KeypointErrors.compute(np.ones((1, 2, 2)), np.zeros((1, 3, 2)), np.ones((1, 2), bool), np.zeros(1))


def test_a_counted_joint_without_a_prediction_is_wrong_not_left_out() -> None:
    gt = np.zeros((1, 3, 2))
    pred = np.array([[[1.0, 0.0], [np.nan, np.nan], [100.0, 0.0]]])
    valid = np.array([[True, True, False]])  # the third joint does not count, whatever its guess
    errors = KeypointErrors.compute(pred, gt, valid, np.array([10.0]))
    assert errors.counted() == 2 and errors.pck(0.5)[1] == 0.5  # not 1.0: the missing guess counts wrong
    assert float(errors.pixel_stats()["all_median"]) == 1.0  # pixel errors are of the joints predicted
    unknown = KeypointErrors.compute(pred, np.full((1, 3, 2), np.nan), valid, np.array([10.0]))
    assert unknown.counted() == 0  # no ground truth: nothing to count
