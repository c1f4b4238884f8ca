"""COCO keypoint AP through pycocotools: exact poses score 1, poses a torso away score 0, and the
instances too hidden to judge count neither way."""

from __future__ import annotations

import numpy as np
import pytest

from ropose.metrics.oks import PredictedPose, TruePose, oks_ap, sigmas_for

SIGMAS = sigmas_for("humanoid15", 15)


def _truth(image: int, rng: np.random.Generator, ignore: bool = False) -> TruePose:
    uv = rng.uniform(100, 200, (15, 2))
    vis = np.full(15, 2)
    vis[:2] = 1  # occluded joints count in OKS as in COCO
    return TruePose(image, uv, vis, (100.0, 100.0, 200.0, 200.0), 8000.0, ignore)


def test_exact_poses_score_one_and_far_poses_zero() -> None:
    rng = np.random.default_rng(0)
    truths = [_truth(i, rng) for i in range(5)]
    exact = [PredictedPose(t.image, t.uv.copy(), 0.9) for t in truths]
    assert oks_ap(truths, exact, SIGMAS)["AP"] == pytest.approx(1.0)
    far = [PredictedPose(t.image, t.uv + 60.0, 0.9) for t in truths]
    assert oks_ap(truths, far, SIGMAS)["AP"] == pytest.approx(0.0)


def test_a_few_pixels_off_lowers_ap_and_the_ranking_counts() -> None:
    rng = np.random.default_rng(1)
    truths = [_truth(i, rng) for i in range(20)]
    near = [PredictedPose(t.image, t.uv + rng.normal(0, 4.0, t.uv.shape), 0.5) for t in truths]
    ap = oks_ap(truths, near, SIGMAS)["AP"]
    assert 0.0 < ap < 1.0
    # a false pose scored above every right one costs precision
    fake = PredictedPose(0, truths[0].uv + 80.0, 0.99)
    assert oks_ap(truths, [*near, fake], SIGMAS)["AP"] < ap


def test_ignored_people_are_neither_missed_nor_false() -> None:
    rng = np.random.default_rng(2)
    truths = [_truth(0, rng), _truth(1, rng, ignore=True)]
    only_first = [PredictedPose(0, truths[0].uv.copy(), 0.9)]
    assert oks_ap(truths, only_first, SIGMAS)["AP"] == pytest.approx(1.0)  # the hidden one is not missed
    both = [*only_first, PredictedPose(1, truths[1].uv.copy(), 0.95)]
    assert oks_ap(truths, both, SIGMAS)["AP"] == pytest.approx(1.0)  # nor is a pose on it false


def test_nothing_true_or_nothing_found() -> None:
    rng = np.random.default_rng(3)
    assert oks_ap([], [], SIGMAS)["AP"] == -1.0
    assert oks_ap([_truth(0, rng)], [], SIGMAS)["AP"] == 0.0
    with pytest.raises(ValueError, match="15 for 7 keypoints"):
        sigmas_for("humanoid15", 7)
