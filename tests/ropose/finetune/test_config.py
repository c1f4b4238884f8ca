from __future__ import annotations

import pytest
from pydantic import ValidationError

from ropose.finetune.config import FinetuneConfig, FinetuneTrainConfig


def test_a_cosine_schedule_longer_than_the_kept_model_is_refused() -> None:
    with pytest.raises(ValidationError, match="curve_epochs"):
        FinetuneConfig(curve_epochs=5, train=FinetuneTrainConfig(epochs=3, lr_schedule="cosine"))
    assert FinetuneConfig(curve_epochs=3, train=FinetuneTrainConfig(epochs=3, lr_schedule="cosine"))
    assert FinetuneConfig(curve_epochs=5, train=FinetuneTrainConfig(epochs=3))  # exponential: the same lr either way
