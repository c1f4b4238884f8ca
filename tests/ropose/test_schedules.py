"""The learning-rate schedules both trainers share."""

from __future__ import annotations

import itertools

import pytest

from ropose.schedules import SCHEDULES, lr_at, not_resumed_on


def test_exponential_is_eq_3_14_and_ignores_the_epoch_count() -> None:
    assert lr_at("exponential", 1e-3, 0, 10, 0.1) == 1e-3
    assert lr_at("exponential", 1e-3, 5, 10, 0.1) == pytest.approx(1e-3 * 0.6065, rel=1e-4)
    assert lr_at("exponential", 1e-3, 5, 10, 0.1) == lr_at("exponential", 1e-3, 5, 20, 0.1)
    assert not SCHEDULES["exponential"].uses_epoch_count and "epochs" in not_resumed_on("exponential")


def test_cosine_falls_to_near_zero_at_the_last_epoch_of_the_run() -> None:
    lrs = [lr_at("cosine", 1e-3, e, 10, 0.0) for e in range(10)]
    assert lrs[0] == 1e-3 and lrs[5] == pytest.approx(5e-4)
    assert all(a > b for a, b in itertools.pairwise(lrs)) and 0 < lrs[-1] < 0.03e-3
    assert lr_at("cosine", 1e-3, 5, 20, 0.0) != lrs[5]
    assert SCHEDULES["cosine"].uses_epoch_count and not_resumed_on("cosine") == {"workers"}
