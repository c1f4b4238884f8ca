"""Training: the model learns, the NaN guard keeps the last good checkpoint, resume, DDP."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import torch
from torch.utils.data import Dataset

from ropose.dataset import open_split
from ropose.errors import RoposeError
from ropose.pose.config import PoseDataConfig, PoseModelConfig
from ropose.pose.config import PoseTrainConfig as TrainConfig
from ropose.pose.crop import AugmentConfig
from ropose.pose.data import PoseDataset
from ropose.pose.model import KIND, checkpoint_config, load_pose_checkpoint, load_pose_model
from ropose.pose.train import train_pose
from ropose.runtime import TrainingDiverged
from ropose.sim.recorder import generate
from ropose.skeleton import ARM_7
from ropose.training import (
    CHECKPOINT_BEST,
    CHECKPOINT_LAST,
    learning_rate,
    resumable_settings,
    runtime_fingerprint,
    save_checkpoint,
)
from tests.helpers import (
    Interrupted,
    KilledAtItem,
    assert_resume_is_exact,
    small_sim_config,
    stop_after_first_epoch,
)

MODEL = PoseModelConfig(input_size=(64, 64))
DATA = PoseDataConfig(input_size=(64, 64), augment=AugmentConfig(enabled=False))


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(splits={"train": 12}, sequences={"count": 0}, humans={"count": [0, 0]}), out)
    return out / "train"


def _data(split: Path) -> PoseDataset:
    return PoseDataset([open_split(split)], DATA, ARM_7, train=False, seed=0)


def _cfg(**kw: object) -> TrainConfig:
    return TrainConfig.model_validate({"epochs": 2, "batch_size": 4, "workers": 0, "lr": 2e-3, "lr_decay": 0.0,
                                       **kw})


@pytest.mark.slow
def test_training_learns_against_an_untrained_baseline(split: Path, tmp_path: Path) -> None:
    ds = _data(split)
    result = train_pose(MODEL, _cfg(epochs=12), ds, ds, tmp_path)
    first, last = result.epochs[0], result.epochs[-1]
    untrained = train_pose(MODEL, _cfg(epochs=1, lr=1e-12), ds, ds, tmp_path / "untrained").epochs[0]
    assert last.val["loss"] < 0.5 * untrained.val["loss"]
    assert last.train_loss < 0.5 * first.train_loss
    model, cfg = load_pose_model(tmp_path / "best.pt", MODEL)
    assert cfg.backbone == "resnet18" and not model.training


class _NaNAfter(Dataset):
    """Yields NaN images from the given epoch on: the loss must turn NaN there."""

    def __init__(self, base: PoseDataset, epoch: int) -> None:
        self.base, self.bad_from, self.epoch = base, epoch, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        item = self.base[i]
        if self.epoch >= self.bad_from:
            item["image"] = torch.full_like(item["image"], float("nan"))
        return item


def test_the_learning_rate_follows_the_configured_schedule() -> None:
    assert learning_rate(TrainConfig(epochs=10, lr=1e-3, lr_decay=0.1), 5, 0) == pytest.approx(1e-3 * 0.6065, rel=1e-4)
    assert learning_rate(TrainConfig(epochs=10, lr=1e-3, lr_schedule="cosine"), 5, 0) == pytest.approx(5e-4)


def test_an_extended_run_resumes_only_where_the_schedule_ignores_the_epoch_count() -> None:
    exp = TrainConfig(epochs=13, lr_decay=0.1)
    assert resumable_settings(exp) == resumable_settings(exp.model_copy(update={"epochs": 20, "workers": 0,
                                                                               "checkpoint_minutes": 0.0}))
    cos = TrainConfig(epochs=13, lr_schedule="cosine")
    assert resumable_settings(cos) != resumable_settings(cos.model_copy(update={"epochs": 20}))
    assert resumable_settings(cos) == resumable_settings(cos.model_copy(update={"workers": 0}))
    assert resumable_settings(exp) != resumable_settings(exp.model_copy(update={"lr_decay": 0.2}))


def test_nan_loss_stops_and_keeps_the_last_good_checkpoint(split: Path, tmp_path: Path) -> None:
    ds = _data(split)
    with pytest.raises(TrainingDiverged, match="epoch 1") as err:
        train_pose(MODEL, _cfg(epochs=3), _NaNAfter(ds, 1), ds, tmp_path)
    assert str(tmp_path / CHECKPOINT_LAST) in str(err.value)
    state = load_pose_checkpoint(tmp_path / CHECKPOINT_LAST, MODEL)
    assert state["epoch"] == 0
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())


def test_resume_continues_only_the_same_run(split: Path, tmp_path: Path) -> None:
    ds = _data(split)
    train_pose(MODEL, _cfg(epochs=1), ds, ds, tmp_path, fingerprint="a")
    resumed = train_pose(MODEL, _cfg(epochs=2), ds, ds, tmp_path, resume=True, fingerprint="a")
    assert [e.epoch for e in resumed.epochs] == [0, 1]  # epoch 0's record comes back from the checkpoint
    finished = train_pose(MODEL, _cfg(epochs=2), ds, ds, tmp_path, resume=True, fingerprint="a")
    assert finished.epochs == resumed.epochs  # a finished run resumed trains nothing and reports everything
    other = train_pose(MODEL, _cfg(epochs=1), ds, ds, tmp_path, resume=True, fingerprint="b")
    assert [e.epoch for e in other.epochs] == [0]


def test_resume_over_another_architectures_checkpoint_starts_afresh(split: Path, tmp_path: Path) -> None:
    # the out folder persists under DVC: a changed architecture must retrain, not fail on the old file
    ds = _data(split)
    train_pose(MODEL, _cfg(epochs=1), ds, ds, tmp_path, fingerprint="old")
    old = load_pose_checkpoint(tmp_path / CHECKPOINT_LAST, MODEL)["fingerprint"]
    other = MODEL.model_copy(update={"skips": not MODEL.skips})
    result = train_pose(other, _cfg(epochs=1), ds, ds, tmp_path, resume=True, fingerprint="new")
    assert [e.epoch for e in result.epochs] == [0]
    new = load_pose_checkpoint(tmp_path / CHECKPOINT_LAST, other)["fingerprint"]
    assert new != old and new == runtime_fingerprint("new", _cfg(epochs=1), torch.device("cpu"), 1)


def test_checkpoint_bytes_do_not_depend_on_where_the_start_weights_lay(tmp_path: Path) -> None:
    from ropose.pose.model import build_pose_model

    model = build_pose_model(MODEL)
    for name, start in (("a.pt", "/one/checkout/backbone.pt"), ("b.pt", "/another/backbone.pt")):
        cfg = MODEL.model_copy(update={"pretrained_weights": start})
        save_checkpoint(tmp_path / name, model, None, 0, KIND, checkpoint_config(cfg))
    assert (tmp_path / "a.pt").read_bytes() == (tmp_path / "b.pt").read_bytes()
    assert load_pose_checkpoint(tmp_path / "a.pt")["model_config"].get("pretrained_weights") is None


def test_checkpoint_of_another_architecture_is_refused(split: Path, tmp_path: Path) -> None:
    ds = _data(split)
    train_pose(MODEL, _cfg(epochs=1), ds, ds, tmp_path)
    with pytest.raises(RoposeError, match="backbone"):
        load_pose_checkpoint(tmp_path / CHECKPOINT_LAST, MODEL.model_copy(update={"backbone": "resnet34"}))
    with pytest.raises(RoposeError, match="num_joints"):
        load_pose_checkpoint(tmp_path / CHECKPOINT_LAST, MODEL.model_copy(update={"num_joints": 15}))
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(RoposeError, match=r"junk\.pt"):
        load_pose_checkpoint(tmp_path / "junk.pt")


DDP_SCRIPT = """
import sys
from pathlib import Path
from ropose.dataset import open_split
from ropose.pose.train import train_pose
from tests.ropose.pose.test_train import DATA, MODEL, _cfg
from ropose.pose.data import PoseDataset
from ropose.skeleton import ARM_7
import torch.distributed as dist
ds = PoseDataset([open_split(sys.argv[1])], DATA, ARM_7, train=True, seed=0)
result = train_pose(MODEL, _cfg(epochs=1), ds, ds, Path(sys.argv[2]))
rank = dist.get_rank()
(Path(sys.argv[2]) / f"rank{rank}.txt").write_text(f"{dist.get_world_size()} {len(result.epochs)}")
"""


@pytest.mark.slow
def test_ddp_with_two_cpu_processes(split: Path, tmp_path: Path) -> None:
    script = tmp_path / "ddp_train.py"
    script.write_text(DDP_SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[3]), "OMP_NUM_THREADS": "1"}
    # --standalone: a local rendezvous on a free port (a fixed port can still be in TIME_WAIT)
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                           str(script), str(split), str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    # both ranks trained; only rank 0 validates and reports epochs
    assert (tmp_path / "out/rank0.txt").read_text() == "2 1" and (tmp_path / "out/rank1.txt").read_text() == "2 0"
    assert (tmp_path / "out" / CHECKPOINT_LAST).is_file()



def test_an_interrupted_run_resumes_to_the_weights_of_an_uninterrupted_one(split: Path, tmp_path: Path) -> None:
    ds = PoseDataset([open_split(split)], DATA.model_copy(update={"augment": AugmentConfig()}), ARM_7, train=True,
                     seed=0)
    cfg = _cfg(epochs=3, lr_decay=0.1)

    def train(out: Path, resume: bool, on_epoch: Any) -> Any:
        return train_pose(MODEL, cfg, ds, ds, out, resume=resume, fingerprint="f", on_epoch=on_epoch)

    assert_resume_is_exact(train, lambda path: load_pose_checkpoint(path)["model"], tmp_path)


def test_a_run_killed_within_an_epoch_resumes_from_the_batch_it_reached(split: Path, tmp_path: Path) -> None:
    ds = PoseDataset([open_split(split)], DATA.model_copy(update={"augment": AugmentConfig()}), ARM_7, train=True,
                     seed=0)
    cfg = _cfg(epochs=2, lr_decay=0.1, checkpoint_minutes=1e-9)  # last.pt after every batch: 3 batches of 4 a epoch
    full = train_pose(MODEL, cfg, ds, ds, tmp_path / "full", fingerprint="f")
    with pytest.raises(Interrupted):  # killed while loading epoch 1's second batch
        train_pose(MODEL, cfg, KilledAtItem(ds, len(ds) + 5), ds, tmp_path / "cut", fingerprint="f")
    partial = load_pose_checkpoint(tmp_path / "cut" / CHECKPOINT_LAST)
    assert partial["epoch"] == 0 and partial["partial"]["epoch"] == 1 and partial["partial"]["batches"] == 1
    resumed = train_pose(MODEL, cfg, ds, ds, tmp_path / "cut", resume=True, fingerprint="f")
    a, b = (load_pose_checkpoint(tmp_path / run / CHECKPOINT_LAST)["model"] for run in ("full", "cut"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert [(e.train_loss, e.val) for e in resumed.epochs] == [(e.train_loss, e.val) for e in full.epochs]
    assert "partial" not in load_pose_checkpoint(tmp_path / "cut" / CHECKPOINT_LAST)  # an epoch's end clears it


def test_a_longer_runs_checkpoint_within_an_epoch_past_this_runs_end_is_not_continued(split: Path,
                                                                                      tmp_path: Path) -> None:
    ds = _data(split)
    cfg = _cfg(epochs=3, checkpoint_minutes=1e-9)  # exponential: the epoch count is not in the fingerprint
    with pytest.raises(Interrupted):  # killed within epoch 1, past the end of a 1-epoch run
        train_pose(MODEL, cfg, KilledAtItem(ds, len(ds) + 5), ds, tmp_path / "cut", fingerprint="f")
    short = cfg.model_copy(update={"epochs": 1})
    resumed = train_pose(MODEL, short, ds, ds, tmp_path / "cut", resume=True, fingerprint="f")
    train_pose(MODEL, short, ds, ds, tmp_path / "fresh", fingerprint="f")
    a, b = (load_pose_checkpoint(tmp_path / run / CHECKPOINT_LAST)["model"] for run in ("fresh", "cut"))
    assert [e.epoch for e in resumed.epochs] == [0] and all(torch.equal(a[k], b[k]) for k in a)


def test_a_best_checkpoint_of_another_run_makes_the_resume_start_afresh(split: Path, tmp_path: Path) -> None:
    # a run of other settings killed between writing best.pt and last.pt: its best.pt beside this run's last.pt
    ds = PoseDataset([open_split(split)], DATA, ARM_7, train=True, seed=0)
    cfg = _cfg(epochs=2)
    with pytest.raises(Interrupted):
        train_pose(MODEL, cfg, ds, ds, tmp_path / "a", resume=False, fingerprint="mine",
                   on_epoch=stop_after_first_epoch)
    with pytest.raises(Interrupted):
        train_pose(MODEL, cfg, ds, ds, tmp_path / "b", resume=False, fingerprint="other",
                   on_epoch=stop_after_first_epoch)
    (tmp_path / "a" / CHECKPOINT_BEST).write_bytes((tmp_path / "b" / CHECKPOINT_BEST).read_bytes())
    resumed = train_pose(MODEL, cfg, ds, ds, tmp_path / "a", resume=True, fingerprint="mine")
    assert [e.epoch for e in resumed.epochs] == [0, 1]  # trained from epoch 0 again, not continued at 1
