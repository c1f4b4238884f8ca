"""A corrupt image in a training split: the run stops before epoch 0 naming it, or, where the user asks
(`skip_unreadable`), the frame is left out and counted, whether the frames fit in memory or not."""

from __future__ import annotations

from pathlib import Path

import pytest

from ropose.dataset import open_split
from ropose.detect.config import DetectDataConfig
from ropose.detect.data import DetectionDataset
from ropose.errors import DataError
from ropose.pose.config import PoseDataConfig
from ropose.pose.data import PoseDataset
from ropose.sim.recorder import generate
from ropose.skeleton import ARM_7
from tests.helpers import small_sim_config

POSE = PoseDataConfig(input_size=(64, 48))


@pytest.fixture(scope="module")
def broken(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A split of 5 frames whose frame 2's PNG is cut short."""
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(splits={"train": 5}, sequences={"count": 0}, humans={"count": [0, 0]}), out)
    image = out / "train" / "cam0" / "rgb" / "000002.png"
    image.write_bytes(image.read_bytes()[:200])
    return out / "train", image


def test_a_corrupt_frame_stops_the_preload_naming_it(broken: tuple[Path, Path]) -> None:
    split, _ = broken
    for dataset in (PoseDataset([open_split(split)], POSE, ARM_7, train=True, seed=0),
                    DetectionDataset([open_split(split)], DetectDataConfig(), (64, 96), train=True, seed=0)):
        with pytest.raises(DataError, match=r"000002\.png"):
            dataset.preload(1 << 30)


@pytest.mark.parametrize("max_bytes", [1 << 30, 0], ids=["preloaded", "too-big-to-preload"])
def test_skipping_leaves_the_frame_out_and_counts_it(broken: tuple[Path, Path], max_bytes: int) -> None:
    split, image = broken
    pose = PoseDataset([open_split(split)], POSE.model_copy(update={"skip_unreadable": True}), ARM_7, train=True,
                       seed=0)
    before = len(pose)
    assert pose.preload(max_bytes) == (max_bytes > 0)
    assert len(pose) == before - 1 and list(pose.unreadable) == [(0, "cam0", 2)]
    assert str(image) in next(iter(pose.unreadable.values()))
    assert all(ref[2] != 2 for ref in pose.index) and all(pose[i]["image"].shape[0] == 3 for i in range(len(pose)))
    detect = DetectionDataset([open_split(split)], DetectDataConfig(skip_unreadable=True), (64, 96), train=True,
                              seed=0)
    detect.preload(max_bytes)
    assert len(detect) == 4 and (0, "cam0", 2) not in detect.keys and len(detect.unreadable) == 1
    assert len(detect.targets) == len(detect.sizes) == 4
    for i in range(len(detect)):
        detect[i]
