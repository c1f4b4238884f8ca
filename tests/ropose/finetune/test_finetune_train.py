"""The finetune's training: only the heads move (the rest bit-identical, BatchNorm statistics included),
the heads learn, every epoch's weights are kept, and the parent must fit the configured architecture."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from ropose.dataset import open_split
from ropose.detect.config import DetectAugmentConfig, DetectDataConfig, DetectorConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.model import KIND, build_detector, head_parameter_names
from ropose.detect.thresholds import export_detector
from ropose.errors import RoposeError
from ropose.finetune.config import FinetuneConfig, FinetuneTrainConfig
from ropose.finetune.train import MixedDataset, finetune_detector, original_share, parent_config
from ropose.sim.recorder import generate
from ropose.training import save_checkpoint
from tests.helpers import small_sim_config

MODEL = DetectorConfig(input_size=(96, 128), score_threshold=0.05, fpn_channels=64, flip_test=False, test_scales=[])
DATA = DetectDataConfig(augment=DetectAugmentConfig(enabled=False))


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(splits={"train": 12}, sequences={"count": 0}, humans={"count": [0, 0]}), out)
    return out / "train"


@pytest.fixture(scope="module")
def parent(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("parent")
    torch.manual_seed(0)
    save_checkpoint(folder / "best.pt", build_detector(MODEL), None, 0, KIND, MODEL.model_dump())
    export_detector(folder / "best.pt", folder / "model.pt", {"robot": 0.3, "person": 0.3},
                    single_view={"robot": 0.3, "person": 0.3})
    return folder / "model.pt"


def _state(path: Path) -> dict[str, torch.Tensor]:
    return torch.load(path, weights_only=True, map_location="cpu")["model"]


def test_only_the_heads_move_and_they_learn(split: Path, parent: Path, tmp_path: Path) -> None:
    data = DetectionDataset([open_split(split)], DATA, MODEL.input_size, train=True, seed=0)
    cfg = FinetuneConfig(curve_epochs=4, train=FinetuneTrainConfig(epochs=2, lr=0.01, momentum=0.9, batch_size=4,
                                                                   workers=0))
    done = finetune_detector(parent, parent_config(parent, MODEL), cfg, data, tmp_path, progress=False)
    assert [p.name for p in done.epochs] == ["epoch_1.pt", "epoch_2.pt", "epoch_3.pt", "epoch_4.pt"]
    before, after = _state(parent), _state(done.epochs[-1])
    heads = set(head_parameter_names(build_detector(MODEL), MODEL))
    moved = [k for k in before if not torch.equal(before[k], after[k])]
    assert moved and set(moved) <= heads, [k for k in moved if k not in heads][:5]
    assert any(k.endswith("running_mean") for k in before if k not in heads)  # BatchNorm statistics were checked
    losses = [e.train_loss for e in done.result.epochs]
    assert losses[-1] < 0.9 * losses[0], losses


def test_the_thesis_learning_rate_barely_moves_the_heads(split: Path, parent: Path, tmp_path: Path) -> None:
    data = DetectionDataset([open_split(split)], DATA, MODEL.input_size, train=True, seed=0)
    cfg = FinetuneConfig(curve_epochs=1, train=FinetuneTrainConfig(epochs=1, batch_size=4, workers=0))
    done = finetune_detector(parent, parent_config(parent, MODEL), cfg, data, tmp_path, progress=False)
    before, after = _state(parent), _state(done.epochs[0])
    change = max(float((before[k].float() - after[k].float()).abs().max()) for k in before)
    assert 0 < change < 1e-3


def test_a_parent_of_another_architecture_is_refused(parent: Path) -> None:
    with pytest.raises(RoposeError, match="fpn_channels"):
        parent_config(parent, MODEL.model_copy(update={"fpn_channels": 128}))


def test_the_original_share_and_the_mix_see_the_epoch(split: Path) -> None:
    original = DetectionDataset([open_split(split)], DATA, MODEL.input_size, train=True, seed=0)
    mined = DetectionDataset([open_split(split)], DATA, MODEL.input_size, train=True, seed=1)
    share = original_share(original, 4, 1.5, seed=0)
    assert len(share) == 6 and len(original_share(original, 4, 10.0, seed=0)) == len(original)
    mix = MixedDataset([mined, share])
    mix.set_epoch(3)
    assert mined.epoch == original.epoch == 3 and len(mix) == len(mined) + 6
