"""PoseEstimator: keypoints on plain images and boxes, the same as the evaluation measures for those boxes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from ropose.dataset import open_split
from ropose.instances import Instances
from ropose.pose.config import PoseDataConfig, PoseModelConfig
from ropose.pose.crop import AugmentConfig
from ropose.pose.data import PoseDataset
from ropose.pose.model import PoseCard, build_pose_model
from ropose.pose.predict import PoseEstimator
from ropose.pose.train import export_pose_model
from ropose.sim.recorder import generate
from ropose.skeleton import ARM_7
from ropose.structures import Category
from ropose.training import save_checkpoint
from tests.helpers import small_sim_config

MODEL = PoseModelConfig(input_size=(64, 64), deconv_channels=32)
DATA = PoseDataConfig(input_size=(64, 64), augment=AugmentConfig(enabled=False))


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(splits={"train": 4}, sequences={"count": 0}), out)
    return out / "train"


def test_predict_on_images_matches_the_dataset_path(split: Path) -> None:
    torch.manual_seed(0)
    card = PoseCard(detection_enlarge=DATA.detection_enlarge)
    estimator = PoseEstimator.of(build_pose_model(MODEL), MODEL, card, "cpu", bf16=False, batch_size=3)
    reader = open_split(split)
    ds = PoseDataset([reader], DATA, ARM_7, train=False, seed=0)
    frames = [reader.frame(c, i) for c, i in sorted({(c, i) for _, c, i, _ in ds.index})]
    labels = [Instances.from_labels(f.label.instances_of(Category.ROBOT)) for f in frames]
    found = estimator.predict([f.rgb() for f in frames], labels)
    assert all(f.keypoints.shape == (len(f), 7, 3) for f in found)  # type: ignore[union-attr]
    # the same boxes through the evaluation's dataset path
    by_key = {(c, i): inst for (c, i), inst in zip(sorted({(c, i) for _, c, i, _ in ds.index}), found, strict=True)}
    boxes = []
    for _, c, i, pos in ds.index:
        label = ds.frames[(0, c, i)].label.instances[pos]
        boxes.append(label.box)
    raw = estimator.predict_batches(DataLoader(ds.with_boxes(boxes), batch_size=4), {"d": card.decode})
    mine = []
    for _, c, i, pos in ds.index:
        robots = [x for x in ds.frames[(0, c, i)].label.instances_of(Category.ROBOT) if x.box is not None]
        row = next(k for k, x in enumerate(robots) if x is ds.frames[(0, c, i)].label.instances[pos])
        mine.append(by_key[(c, i)].keypoints[row])  # type: ignore[index]
    mine_arr = np.stack(mine)
    assert np.allclose(mine_arr[..., :2], raw["pred/d"], atol=1e-3)
    assert np.allclose(mine_arr[..., 2], raw["score/d"], atol=1e-5)


def test_only_the_models_category_is_predicted_and_the_card_travels(split: Path, tmp_path: Path) -> None:
    save_checkpoint(tmp_path / "best.pt", build_pose_model(MODEL), None, 0, "pose",
                    MODEL.model_dump(exclude={"pretrained_weights"}))
    export_pose_model(tmp_path / "best.pt", tmp_path / "model.pt", PoseCard(detection_enlarge=0.3))
    estimator = PoseEstimator.load(tmp_path / "model.pt", "cpu", batch_size=2)
    assert estimator.card.detection_enlarge == 0.3 and estimator.category == "robot"
    image = open_split(split).frame("cam0", 0).rgb()
    both = Instances(np.array([[10, 10, 60, 70], [5, 5, 40, 90]]), np.array([0.9, 0.8]), np.array(["robot", "person"]))
    (out,) = estimator.predict([image], [both])
    assert len(out) == 1 and out.categories[0] == "robot" and out.keypoints.shape == (1, 7, 3)  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="2 images but 1"):
        estimator.predict([image, image], [both])


def test_a_viewer_sided_network_swaps_a_pair_where_its_facing_map_says_back() -> None:
    from ropose.pose.predict import to_body_sides
    from ropose.skeleton import HUMANOID_15

    perm = HUMANOID_15.flip_permutation()
    maps = {(): torch.rand(2, 15, 8, 6)}
    plain = torch.zeros(2, 17, 8, 6)
    plain[0, -1] = 0.9  # facing the camera: the viewer's sides are the body's
    plain[1, -1] = 0.1  # the back turned: swapped
    body = to_body_sides(maps, plain, perm)[()]
    assert torch.equal(body[0], maps[()][0]) and torch.equal(body[1], maps[()][1, perm])
