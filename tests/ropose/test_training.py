"""The shared training loop: one checkpoint format for every kind (another kind refused by name), the epoch kept."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from ropose.errors import RoposeError
from ropose.runtime import save_state
from ropose.training import EpochResult, fit, load_checkpoint, save_checkpoint, summary_line
from ropose.training_config import TrainConfig


def test_a_checkpoint_of_another_kind_is_refused(tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "a.pt", torch.nn.Linear(2, 1), None, 0, "pose", {"width": 2})
    assert load_checkpoint(tmp_path / "a.pt", "pose")["model_config"] == {"width": 2}
    with pytest.raises(RoposeError, match=r"a\.pt: a pose checkpoint, not a detector one"):
        load_checkpoint(tmp_path / "a.pt", "detector")


def test_a_detector_checkpoint_of_the_older_format_still_loads(tmp_path: Path) -> None:
    save_state(tmp_path / "old.pt", {"model": {}, "epoch": 3, "detector_config": {"family": "fcos_resnet18"}})
    state = load_checkpoint(tmp_path / "old.pt", "detector")
    assert state["model_config"] == {"family": "fcos_resnet18"} and state["kind"] == "detector"
    with pytest.raises(RoposeError, match="model_config"):
        load_checkpoint(tmp_path / "old.pt", "pose")


def test_the_epoch_summary_names_the_score_and_the_best() -> None:
    e = EpochResult(2, 0.5, {}, {"pck_0.2": 0.61}, 1e-3, 12.0, 40.0)
    line = summary_line(e, 20, "pck_0.2", best=True)
    assert line.startswith("epoch 3/20: loss 0.5, val pck_0.2 0.6100 (best)") and "40.0 img/s" in line


class _FallingScoreTask:
    """A linear model whose validation score falls every epoch, so "best" and "last" keep different epochs."""

    kind = "pose"
    score_key = "score"
    collate = None

    def __init__(self) -> None:
        self.calls = 0

    def model_config(self) -> dict[str, int]:
        return {"width": 2}

    def check_compatible(self, path: Path, state: dict) -> None:
        pass

    def loss(self, model: torch.nn.Module, batch: torch.Tensor, device: torch.device
             ) -> tuple[torch.Tensor, dict[str, torch.Tensor], int]:
        return (model(batch) ** 2).mean(), {}, len(batch)

    def validate(self, model: torch.nn.Module) -> dict[str, float]:
        self.calls += 1
        return {"score": -float(self.calls)}

    def train_mode(self, model: torch.nn.Module) -> None:
        model.train()


@pytest.mark.parametrize(("keep", "kept"), [("best", 0), ("last", 2)])
def test_keep_chooses_the_epoch_whose_weights_are_kept(tmp_path: Path, keep: str, kept: int) -> None:
    cfg = TrainConfig(epochs=3, batch_size=4, workers=0, bf16=False, device="cpu", keep=keep)
    data = torch.utils.data.TensorDataset(torch.randn(16, 2))
    task = _FallingScoreTask()
    result = fit(lambda: torch.nn.Linear(2, 1), task, cfg, _Unwrapped(data), tmp_path, progress=False)
    best = load_checkpoint(tmp_path / "best.pt", "pose")
    assert result.best_epoch == best["epoch"] == kept
    last = load_checkpoint(tmp_path / "last.pt", "pose")
    assert torch.equal(best["model"]["weight"], last["model"]["weight"]) == (keep == "last")


class _Unwrapped(torch.utils.data.Dataset):
    """TensorDataset's items are 1-tuples; the task takes the tensor."""

    def __init__(self, data: torch.utils.data.TensorDataset) -> None:
        self.data = data

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, i: int) -> torch.Tensor:
        return self.data[i][0]
