"""Errors keep their file and field when they cross a process boundary (DataLoader workers)."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
from torch.utils.data import DataLoader, Dataset

from ropose.errors import DataError


class _Corrupt(Dataset):
    def __len__(self) -> int:
        return 2

    def __getitem__(self, i: int) -> int:
        raise DataError(Path("/data/train/cam0/rgb/000001.png"), "not a readable image")


def test_a_data_error_survives_pickling() -> None:
    err = pickle.loads(pickle.dumps(DataError(Path("/a/b.json"), "bad", field="instances.0.box")))
    assert isinstance(err, DataError) and str(err) == "/a/b.json: field 'instances.0.box': bad"


def test_a_data_error_in_a_loader_worker_reaches_the_caller_with_its_file() -> None:
    with pytest.raises(DataError) as err:
        next(iter(DataLoader(_Corrupt(), batch_size=1, num_workers=1)))
    assert str(err.value) == "/data/train/cam0/rgb/000001.png: not a readable image"
    assert err.value.path == Path("/data/train/cam0/rgb/000001.png")
