from __future__ import annotations

import pytest

from pipeline.stage import log_epoch
from ropose.training import EpochResult


class _LockedStore:
    def log_metrics(self, metrics: dict[str, float], step: int) -> None:
        raise RuntimeError("database is locked")


def test_a_store_that_fails_an_epoch_does_not_end_the_training(capsys: pytest.CaptureFixture[str]) -> None:
    log_epoch(_LockedStore(), EpochResult(2, 0.5, {}, {"pck_0.2": 0.61}, 1e-3, 12.0, 40.0))
    assert "epoch 2 not logged to MLflow (RuntimeError: database is locked)" in capsys.readouterr().err
