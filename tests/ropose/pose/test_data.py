"""PoseDataset on a really generated tiny dataset: shapes, targets at the keypoints, exact inverse,
determinism per (seed, epoch, index), flips of persons, errors, DataLoader workers."""

from __future__ import annotations

import re

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader, Subset

from ropose.composite.photometric import PhotometricConfig
from ropose.dataset.reader import SplitReader, open_split
from ropose.errors import RoposeError
from ropose.pose.config import PoseDataConfig
from ropose.pose.crop import AugmentConfig, CropTransform, input_to_heatmap
from ropose.pose.data import PoseDataset, index_instances
from ropose.sim.recorder import generate
from ropose.skeleton import ARM_7, HUMANOID_15
from ropose.structures import Visibility
from tests.helpers import small_sim_config

CFG = PoseDataConfig(input_size=(128, 96))  # test-sized; the maths does not depend on it
K = ARM_7.num_keypoints


@pytest.fixture(scope="module")
def reader(tmp_path_factory: pytest.TempPathFactory) -> SplitReader:
    """Eight 160x120 frames of the UR10, some with humanoids."""
    out = tmp_path_factory.mktemp("pose_data")
    generate(small_sim_config(splits={"train": 8}, sequences={"count": 0}, humans={"count": (1, 2)}, seed=4), out)
    return open_split(out / "train")


def _label(ds: PoseDataset, i: int) -> tuple[np.ndarray, np.ndarray]:
    r, camera, frame, pos = ds.index[i]
    inst = ds.readers[r].frame(camera, frame).label.instances[pos]
    return inst.uv(), inst.visibility()


def _transform(item: dict) -> CropTransform:
    return CropTransform(item["matrix"].numpy(), CFG.input_size, tuple(item["crop_size"].tolist()))


def test_item_shapes_and_dtypes(reader: SplitReader) -> None:
    item = PoseDataset([reader], CFG, ARM_7, train=True, seed=0)[0]
    h, w = CFG.heatmap_size
    assert item["image"].shape == (3, 128, 96) and item["image"].dtype == torch.float32
    assert item["target"].shape == (K + 1, h, w) and item["target"].dtype == torch.float32
    assert item["target_weight"].shape == (K,) and item["target_weight"].dtype == torch.float32
    assert item["keypoints"].shape == (K, 2) and item["visibility"].shape == (K,)
    assert item["visibility"].dtype == torch.int64
    assert item["matrix"].shape == (2, 3) and item["matrix"].dtype == torch.float64
    assert item["crop_size"].shape == (2,)
    assert isinstance(item["ref_length"], float) and item["ref_length"] > 0 and item["index"] == 0
    assert item["image"].min() > -3 and item["image"].max() < 3  # ImageNet-normalised
    no_bg = PoseDataset([reader], CFG.model_copy(update={"background_map": False}), ARM_7, train=False, seed=0)
    assert no_bg[0]["target"].shape == (K, h, w)


@pytest.mark.parametrize("train", [False, True])
def test_target_peaks_at_weighted_keypoints(reader: SplitReader, train: bool) -> None:
    ds = PoseDataset([reader], CFG, ARM_7, train=train, seed=1)
    for i in range(len(ds)):
        item = ds[i]
        weight = item["target_weight"].numpy()
        assert weight.any()
        expected = input_to_heatmap(item["keypoints"].numpy(), CFG.stride)
        for k in np.flatnonzero(weight):
            heat = item["target"][k]
            y, x = np.unravel_index(int(heat.argmax()), heat.shape)
            assert np.abs([x, y] - expected[k]).max() <= 1.0
        assert (item["target"][:K][weight == 0] == 0).all()
        vis = item["visibility"].numpy()
        assert (vis[weight > 0] != Visibility.OUTSIDE).all()


def test_unaugmented_item_maps_back_to_the_label(reader: SplitReader) -> None:
    ds = PoseDataset([reader], CFG, ARM_7, train=False, seed=0)
    for i in range(len(ds)):
        item = ds[i]
        uv, vis = _label(ds, i)
        assert np.abs(_transform(item).to_image(item["keypoints"].numpy()) - uv).max() < 1e-9
        assert np.array_equal(item["visibility"].numpy(), vis)
        assert item["ref_length"] == pytest.approx(float(np.linalg.norm(uv[0] - uv[1])))
    # the eval crop holds every in-image joint: the box is the joints' box, enlarged
    assert all((ds[i]["target_weight"].numpy() > 0).sum() == (_label(ds, i)[1] > 0).sum() for i in range(len(ds)))


def test_deterministic_per_seed_epoch_and_index(reader: SplitReader) -> None:
    cfg = CFG.model_copy(update={"photometric": PhotometricConfig()})
    a, b = (PoseDataset([reader], cfg, ARM_7, train=True, seed=7) for _ in range(2))
    a.set_epoch(3)
    b.set_epoch(3)
    first, again = a[1], b[1]
    for key in ("image", "target", "keypoints", "matrix"):
        assert torch.equal(first[key], again[key])
    b.set_epoch(4)
    other = b[1]
    assert not torch.equal(first["matrix"], other["matrix"])
    assert not torch.equal(first["image"], other["image"])
    assert not torch.equal(a[1]["matrix"], a[2]["matrix"])  # items of one epoch differ too


def test_evaluation_ignores_augmentation_and_photometric(reader: SplitReader) -> None:
    plain = PoseDataset([reader], CFG, ARM_7, train=False, seed=0)
    noisy = PoseDataset([reader], CFG.model_copy(update={"photometric": PhotometricConfig(p=1.0)}), ARM_7,
                        train=False, seed=5)
    noisy.set_epoch(2)
    assert torch.equal(plain[0]["image"], noisy[0]["image"])
    assert torch.equal(plain[0]["matrix"], noisy[0]["matrix"])


def test_person_flip_permutes_channels(reader: SplitReader) -> None:
    aug = AugmentConfig(scale=0.0, rotation_deg=0.0, translation=0.0, flip=1.0)
    cfg = CFG.model_copy(update={"category": "person", "augment": aug})
    ds = PoseDataset([reader], cfg, HUMANOID_15, train=True, seed=0)
    item = ds[0]
    uv, vis = _label(ds, 0)
    assert item["flipped"]
    perm = HUMANOID_15.flip_permutation()
    back = _transform(item).to_image(item["keypoints"].numpy())
    assert np.abs(back - uv[perm]).max() < 1e-9
    assert np.array_equal(item["visibility"].numpy(), vis[perm])
    assert item["target"].shape[0] == HUMANOID_15.num_keypoints + 1


def test_zero_usable_instances_is_an_error(reader: SplitReader) -> None:
    with pytest.raises(RoposeError, match=re.escape(str(reader.root))):
        PoseDataset([reader], CFG.model_copy(update={"min_visible": 99}), ARM_7, train=True, seed=0)
    with pytest.raises(RoposeError, match="no usable"):
        index_instances([], "robot")


def test_index_reads_only_usable_instances(reader: SplitReader) -> None:
    index = index_instances([reader], "robot", min_visible=2)
    for r, camera, frame, pos in index:
        inst = reader.frame(camera, frame).label.instances[pos]
        assert r == 0 and inst.category == "robot" and (inst.visibility() > 0).sum() >= 2


def test_dataloader_workers_match_direct_items(reader: SplitReader) -> None:
    ds = PoseDataset([reader], CFG, ARM_7, train=True, seed=3)
    ds.set_epoch(1)
    loader = DataLoader(Subset(ds, [0, 1, 2, 3]), batch_size=2, num_workers=2)
    batches = list(loader)
    assert batches[0]["image"].shape == (2, 3, 128, 96) and batches[1]["index"].tolist() == [2, 3]
    direct = ds[3]
    assert torch.equal(batches[1]["image"][1], direct["image"])
    assert torch.equal(batches[1]["target"][1], direct["target"])


def test_preloaded_frames_give_identical_items(reader: SplitReader) -> None:
    ds = PoseDataset([reader], CFG, ARM_7, train=True, seed=1)
    before = [ds[i] for i in range(len(ds))]
    assert ds.preload(1 << 30) and len(ds.cache) == len({r[:3] for r in ds.index})
    for i, item in enumerate(before):
        assert torch.equal(ds[i]["image"], item["image"]) and torch.equal(ds[i]["target"], item["target"])


def test_preload_refuses_what_does_not_fit(reader: SplitReader) -> None:
    ds = PoseDataset([reader], CFG, ARM_7, train=False, seed=0)
    assert not ds.preload(1000) and len(ds.cache) == 0
    assert ds[0]["image"].shape == (3, *CFG.input_size)  # still reads from disk


def test_given_boxes_replace_the_label_boxes(reader: SplitReader) -> None:
    from ropose.structures import Box

    ds = PoseDataset([reader], CFG, ARM_7, train=False, seed=0)
    boxes = [Box(x0=0, y0=0, x1=160, y1=120) if i % 2 == 0 else None for i in range(len(ds))]
    sub = ds.with_boxes(boxes)
    assert len(sub) == (len(ds) + 1) // 2 and sub.index == ds.index[::2]
    item = sub[0]
    # the given box, enlarged (clipped to the 160x120 image) and padded to the input's 3:4
    assert item["crop_size"].tolist() == pytest.approx([160.0, 160.0 * 128 / 96])
    with pytest.raises(ValueError, match="boxes for"):
        ds.with_boxes(boxes[:-1])


def test_people_with_too_few_joints_in_view_are_skipped_and_counted(reader: SplitReader) -> None:
    person = CFG.model_copy(update={"category": "person", "min_visible": 1})
    every = PoseDataset([reader], person, HUMANOID_15, train=False, seed=0)
    strict = PoseDataset([reader], person.model_copy(update={"min_visible": 10}), HUMANOID_15, train=False, seed=0)
    assert every.skipped + len(every) == strict.skipped + len(strict)
    assert strict.skipped > every.skipped and len(strict) < len(every)


def test_a_network_for_another_skeleton_refuses_the_data(reader: SplitReader) -> None:
    person = CFG.model_copy(update={"category": "person"})
    with pytest.raises(RoposeError, match=re.escape("metadata.skeletons.person: the data's person instances are "
                                                    "labelled 'humanoid15', this network's skeleton is 'arm7'")):
        PoseDataset([reader], person, ARM_7, train=False, seed=0)


def test_a_person_is_measured_by_the_longer_torso_diagonal(reader: SplitReader) -> None:
    ds = PoseDataset([reader], CFG.model_copy(update={"category": "person", "min_visible": 4}), HUMANOID_15,
                     train=False, seed=0)
    names = HUMANOID_15.keypoints
    pairs = [(names.index(a), names.index(b)) for a, b in (("left_shoulder", "right_hip"),
                                                            ("right_shoulder", "left_hip"))]
    checked = 0
    for i in range(len(ds)):
        uv, vis = _label(ds, i)
        if (vis[[p for pair in pairs for p in pair]] > 0).all():
            expected = max(float(np.linalg.norm(uv[a] - uv[b])) for a, b in pairs)
            assert ds[i]["ref_length"] == pytest.approx(expected)
            checked += 1
    assert checked > 0


def test_the_facing_map_is_the_last_map_and_a_mirror_keeps_it(reader: SplitReader) -> None:
    facing = ("pelvis", "neck", "right_shoulder", "left_shoulder")
    cfg = CFG.model_copy(update={"category": "person", "facing_map": True, "facing_joints": facing})
    mirrored = cfg.model_copy(update={"augment": AugmentConfig(scale=0.0, rotation_deg=0.0, translation=0.0,
                                                               flip=1.0)})
    plain = PoseDataset([reader], cfg, HUMANOID_15, train=False, seed=0)
    flipped = PoseDataset([reader], mirrored, HUMANOID_15, train=True, seed=0)
    values = []
    for i in range(len(plain)):
        a, b = plain[i], flipped[i]
        assert a["target"].shape[0] == HUMANOID_15.num_keypoints + 2 and b["flipped"]
        assert torch.equal(a["target"][-1], b["target"][-1]) and a["facing_weight"] == b["facing_weight"]
        assert float(a["target"][-1].min()) == float(a["target"][-1].max())  # one value over the map
        values.append(float(a["target"][-1, 0, 0]))
    assert set(values) == {0.0, 1.0}  # people facing the camera and turned away
    with pytest.raises(ValueError, match="facing_joints"):
        CFG.model_copy(update={"category": "person"}).model_validate({"facing_map": True})
    assert "facing_weight" not in PoseDataset([reader], CFG.model_copy(update={"category": "person"}),
                                              HUMANOID_15, train=False, seed=0)[0]



def test_viewer_sides_swap_the_channels_of_a_person_turned_away_and_keep_the_labels(reader: SplitReader) -> None:
    facing = ("pelvis", "neck", "right_shoulder", "left_shoulder")
    body = CFG.model_copy(update={"category": "person", "facing_map": True, "facing_joints": facing})
    viewer = body.model_copy(update={"sides": "viewer"})
    a, b = PoseDataset([reader], body, HUMANOID_15, train=False, seed=0), PoseDataset([reader], viewer,
                                                                                     HUMANOID_15, train=False, seed=0)
    perm = HUMANOID_15.flip_permutation()
    k = HUMANOID_15.num_keypoints
    turned = 0
    for i in range(len(a)):
        x, y = a[i], b[i]
        assert torch.equal(x["keypoints"], y["keypoints"])  # the labels stay the body's
        back = float(x["target"][-1, 0, 0]) == 0.0
        turned += back
        expected = x["target"][:k][perm] if back else x["target"][:k]
        assert torch.equal(y["target"][:k], expected) and torch.equal(y["target"][k:], x["target"][k:])
    assert 0 < turned < len(a)


def test_a_pasted_robot_with_its_base_off_the_image_is_measured_by_j0_j1_not_its_box() -> None:
    """A robot composite pasted in has no 3D of its own: its J0-J1 off the image used to fall back to the box
    diagonal, 5-10x longer, a far looser PCK."""
    from ropose.pose.data import reference_length
    from ropose.structures import Box, Category, InstanceLabel, KeypointLabel

    uv = [(-8.0, 100.0), (4.0, 95.0), (40, 80), (70, 60), (90, 50), (100, 45), (105, 44)]  # J0 left of the image
    keypoints = [KeypointLabel(name=n, u=u, v=v, visibility=Visibility.OUTSIDE if u < 0 else Visibility.VISIBLE)
                 for n, (u, v) in zip(ARM_7.keypoints, uv, strict=True)]
    pasted = InstanceLabel(instance_id=2, category=Category.ROBOT, model="ur10", skeleton=ARM_7.name,
                           keypoints=keypoints, box=Box(x0=0, y0=40, x1=110, y1=110))
    assert reference_length(pasted, Category.ROBOT, ARM_7, 160, 120) == pytest.approx(np.hypot(12.0, 5.0))
    behind = [k.model_copy(update={"camera": [0.0, 0.0, -1.0]}) if k.visibility == Visibility.OUTSIDE else k
              for k in keypoints]  # a real render's joint behind the camera: its 2D label is no projection
    assert reference_length(pasted.model_copy(update={"keypoints": behind}), Category.ROBOT, ARM_7, 160,
                            120) == pytest.approx(np.hypot(110, 70))
