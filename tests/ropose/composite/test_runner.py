"""The composite stage's library side on real (small) simulated splits."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from ropose.composite.runner import CompositeConfig, chroma_agreement, composite_dataset
from ropose.dataset import open_split
from ropose.dataset.reader import RoposeSplitReader
from ropose.errors import ConfigError, DataError, RoposeError
from ropose.sim.recorder import generate
from ropose.structures import Box, Visibility
from tests.helpers import HEIGHT, WIDTH, small_sim_config, write_original_set

PLAIN = {"photometric": {"brightness": None, "contrast": None, "saturation": None, "hue_shift_deg": None,
                         "blur_sigma": None, "noise_std": None, "jpeg_quality": None},
         "clutter": {"probability": 0.0}}


@pytest.fixture(scope="module")
def sim_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    appearance = {"random_colors": 0.5, "textures": 3, "texture_probability": 0.3, "random_light": True}
    generate(small_sim_config(splits={"train": 6, "test": 4}, humans={"count": [0, 1]}, appearance=appearance,
                              sequences={"count": 1, "frames": 5}), out)
    return out


def _cfg(**update: object) -> CompositeConfig:
    data = CompositeConfig(workers=1).model_dump()
    for key, value in update.items():
        data[key] = {**data[key], **value} if isinstance(value, dict) else value
    return CompositeConfig.model_validate(data)


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_deterministic_and_resumable(sim_dir: Path, tmp_path: Path) -> None:
    cfg = _cfg(clutter={"probability": 1.0})
    composite_dataset(cfg, sim_dir, tmp_path / "a")
    composite_dataset(cfg.model_copy(update={"workers": 2}), sim_dir, tmp_path / "b")
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    for p in list((tmp_path / "b/train/cam0/labels").glob("*.json"))[:3]:
        p.unlink()
    results = composite_dataset(cfg, sim_dir, tmp_path / "b")
    assert sum(r.rendered for r in results) == 3
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    meta = open_split(tmp_path / "a/train").metadata
    assert not meta.greenscreened and meta.generator == "ropose.composite" and "composite" in meta.settings


def test_sequence_keeps_one_background(sim_dir: Path, tmp_path: Path) -> None:
    composite_dataset(_cfg(), sim_dir, tmp_path)
    frames = list(open_split(tmp_path / "seq_0"))
    assert len({str(f.label.provenance["background"]) for f in frames}) == 1
    train = list(open_split(tmp_path / "train"))
    assert len({str(f.label.provenance["background"]) for f in train}) > 1


def test_one_colour_background_keeps_the_foreground(sim_dir: Path, tmp_path: Path) -> None:
    folder = tmp_path / "bg"
    folder.mkdir()
    cv2.imwrite(str(folder / "grey.png"), np.full((50, 70, 3), 128, np.uint8))
    cfg = _cfg(backgrounds={"folder": str(folder), "procedural": False}, **PLAIN)
    composite_dataset(cfg, sim_dir, tmp_path / "out")
    source, result = RoposeSplitReader(sim_dir / "train"), open_split(tmp_path / "out/train")
    for i in source.indices("cam0"):
        a, b = source.frame("cam0", i), result.frame("cam0", i)
        fg = a.mask() > 0
        assert (b.rgb()[fg] == a.rgb()[fg]).all()
        assert (b.rgb()[~fg] == 128).all()
        assert b.label.instances == a.label.instances  # labels carry through unchanged
        assert b.label.provenance["background"]["file"] == "grey.png"


def test_clutter_adds_robots_and_keeps_visibility_honest(sim_dir: Path, tmp_path: Path) -> None:
    composite_dataset(_cfg(clutter={"probability": 1.0, "count": [2, 2], "front_probability": 0.5}), sim_dir,
                      tmp_path)
    added = checked = 0
    for f in open_split(tmp_path / "train"):
        added += len([i for i in f.label.instances if i.category == "robot"]) - 1
        # the provenance names exactly the pasted robots (evaluate_detector's recall groups rely on it)
        pasted = {c["instance_id"] for c in f.label.provenance["clutter"]}
        assert pasted == {i.instance_id for i in f.label.instances
                          if i.category == "robot" and i.keypoints[0].world is None}
        mask = f.mask()
        for inst in f.label.instances:
            assert (mask == inst.instance_id).any() and inst.box == Box.from_mask(mask == inst.instance_id)
            for k in inst.keypoints:  # a visible keypoint still sits on its own instance's pixels
                if k.visibility == Visibility.VISIBLE:
                    r, c = round(k.v), round(k.u)
                    win = mask[max(r - 3, 0) : r + 4, max(c - 3, 0) : c + 4]
                    assert (win == inst.instance_id).any()
                    checked += 1
    assert added >= 6 and checked >= 30


def test_split_probability_changes_only_its_split(sim_dir: Path, tmp_path: Path) -> None:
    composite_dataset(_cfg(clutter={"probability": 0.0}), sim_dir, tmp_path / "base")
    composite_dataset(_cfg(clutter={"probability": 0.0, "split_probability": {"train": 1.0}}), sim_dir,
                      tmp_path / "more")
    for split in ("test", "seq_0"):  # same draws, same threshold: the same pixels and labels
        a = _files(tmp_path / "base" / split)
        b = _files(tmp_path / "more" / split)
        assert a.keys() == b.keys()
        assert all(a[k] == b[k] for k in a if not k.endswith("metadata.json"))
    robots = [len([i for i in f.label.instances if i.category == "robot"]) for f in open_split(tmp_path / "more/train")]
    assert min(robots) >= 2
    assert all(len([i for i in f.label.instances if i.category == "robot"]) == 1
               for f in open_split(tmp_path / "base/train"))


def test_split_probability_of_an_unknown_split_is_an_error(sim_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"split_probability names splits \['trian'\]"):
        composite_dataset(_cfg(clutter={"split_probability": {"trian": 0.7}}), sim_dir, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_chroma_key_agrees_with_the_mask(sim_dir: Path) -> None:
    result = chroma_agreement(RoposeSplitReader(sim_dir / "test"), CompositeConfig().chroma)
    assert result["iou"] >= 0.98


def test_chroma_foreground_runs(sim_dir: Path, tmp_path: Path) -> None:
    composite_dataset(_cfg(foreground="chroma"), sim_dir, tmp_path)
    assert len(open_split(tmp_path / "train")) == 6


def test_bad_backgrounds_fail_before_any_output(sim_dir: Path, tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "out"
    with pytest.raises(RoposeError, match="empty"):
        composite_dataset(_cfg(backgrounds={"folder": str(empty)}), sim_dir, out)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "photo.png").write_bytes(b"this is not a png")
    with pytest.raises(DataError, match=r"photo\.png"):
        composite_dataset(_cfg(backgrounds={"folder": str(bad)}), sim_dir, out)
    assert not out.exists()


def test_green_range_that_keys_everything_is_an_error(sim_dir: Path, tmp_path: Path) -> None:
    cfg = _cfg(foreground="chroma", chroma={"hsv_low": [0, 0, 0], "hsv_high": [179, 255, 255]})
    with pytest.raises(RoposeError, match="hsv_low"):
        composite_dataset(cfg, sim_dir, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_missing_input(tmp_path: Path) -> None:
    with pytest.raises(RoposeError, match="run the sim stage first"):
        composite_dataset(_cfg(), tmp_path / "nothing", tmp_path / "out")


def test_original_green_screen_set_without_masks(tmp_path: Path) -> None:
    """A keyed recording in the original RoPose format: the chroma key gives the foreground and mask."""
    from ropose.dataset.original import OriginalSplitReader

    write_original_set(tmp_path / "set")
    reader = OriginalSplitReader(tmp_path / "set")
    for frame in reader:  # a grey robot blob around the in-image joints on a green screen
        image = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
        image[:] = (20, 170, 70)
        for a, b in zip(frame.label.instances[0].uv()[:-1], frame.label.instances[0].uv()[1:], strict=True):
            cv2.line(image, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), (150, 150, 160), 5)
        cv2.imwrite(str(frame.image_path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    composite_dataset(_cfg(foreground="chroma", **PLAIN), tmp_path / "set", tmp_path / "out")
    out = open_split(tmp_path / "out/set")
    assert len(out) == len(reader) and not out.metadata.greenscreened
    for frame in out:
        mask, rgb = frame.mask(), frame.rgb()
        assert mask is not None and (mask == 1).sum() > 20
        green = (rgb[:, :, 1].astype(int) - np.maximum(rgb[:, :, 0], rgb[:, :, 2])) > 60
        assert green.mean() < 0.05  # the screen is gone


def test_a_split_without_its_metadata_is_an_error_naming_it(sim_dir: Path, tmp_path: Path) -> None:
    import shutil

    copy = tmp_path / "sim"
    shutil.copytree(sim_dir, copy)
    (copy / "train" / "metadata.json").unlink()
    with pytest.raises(DataError, match=r"train/metadata\.json: file is missing"):
        composite_dataset(_cfg(), copy, tmp_path / "out")


def test_the_draws_inputs_count_in_a_splits_hash(tmp_path: Path) -> None:
    # another background file or a larger source split changes what frames draw: a resume must not mix them
    from types import SimpleNamespace

    from ropose.composite.backgrounds import FolderBackgrounds
    from ropose.composite.runner import inputs_fingerprint

    folder = tmp_path / "bg"
    folder.mkdir()
    cv2.imwrite(str(folder / "a.png"), np.zeros((8, 8, 3), np.uint8))
    reader = SimpleNamespace(cameras=["cam0"], indices=lambda camera: list(range(10)))
    before = inputs_fingerprint(reader, FolderBackgrounds(folder))  # type: ignore[arg-type]
    cv2.imwrite(str(folder / "b.png"), np.zeros((8, 8, 3), np.uint8))
    assert inputs_fingerprint(reader, FolderBackgrounds(folder)) != before  # type: ignore[arg-type]
    bigger = SimpleNamespace(cameras=["cam0"], indices=lambda camera: list(range(12)))
    now = FolderBackgrounds(folder)
    assert inputs_fingerprint(bigger, now) != inputs_fingerprint(reader, now)  # type: ignore[arg-type]
