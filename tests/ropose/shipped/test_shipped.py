"""Shipped models: compact files that load and predict as the originals do, cards that catch a changed byte,
a sample that scores the same again; and the models that really ship with the package, checked against their
cards."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from ropose.dataset import open_split
from ropose.detect.predict import Detector
from ropose.errors import DataError
from ropose.evaluate.app_scores import app_scores
from ropose.io import read_model
from ropose.pose.model import load_pose_model
from ropose.pose.predict import PoseEstimator
from ropose.runtime import SCALES, load_state, save_state
from ropose.shipped import (
    DETECTOR,
    POSE_ROBOT,
    SAMPLE_CARD,
    SampleCard,
    card_path,
    ship,
    shipped,
    shipped_card,
    shipped_model,
    verify,
    write_sample,
    write_sample_card,
)
from ropose.sim.recorder import generate
from ropose.structures import Category
from tests.helpers import small_sim_config, tiny_model_files

ORIGIN = {"profile": "test", "commit": "abc", "params_sha256": "0" * 64}


@pytest.fixture(scope="module")
def models(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return tiny_model_files(tmp_path_factory.mktemp("models"))


@pytest.fixture(scope="module")
def sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(splits={}, sequences={"count": 1, "frames": 6}), out)
    return out / "seq_0"


def test_a_shipped_model_is_a_quarter_of_the_bytes_and_predicts_as_the_original(models: tuple[Path, Path],
                                                                         tmp_path: Path) -> None:
    detector, untrained = models
    pose = tmp_path / "pose.pt"  # every weight of the size training gives (the untrained head's are ~0)
    state = torch.load(untrained, weights_only=True)
    gen = torch.Generator().manual_seed(0)
    state["model"] = {k: torch.randn(v.shape, generator=gen) * (2 / v[0].numel()) ** 0.5 if v.dim() >= 2 else v
                      for k, v in state["model"].items()}
    save_state(pose, state)
    card = ship(POSE_ROBOT, pose, tmp_path, ORIGIN, {"pck_0.5": 0.5})
    small = tmp_path / card.file
    assert small.stat().st_size < 0.35 * pose.stat().st_size
    state = torch.load(small, weights_only=True)
    assert state["optimizer"] is None and all(v.dtype in (torch.int8, torch.float16, torch.int64)
                                              for v in state["model"].values())
    x = torch.randn(2, 3, 64, 64, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        full, half = (load_pose_model(p)[0](x) for p in (pose, small))
    # int8 weights' rounding through 20 layers: a few percent of the output's norm (what it costs a trained
    # network in keypoints the ship script measures on the sample before it ships)
    assert (full - half).norm() < 0.05 * full.norm()
    image = np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8)
    shipped_det = tmp_path / ship(DETECTOR, detector, tmp_path, ORIGIN, {}).file
    original = torch.load(detector, weights_only=True)["model"]
    state = load_state(shipped_det, ("model",), "detector")
    assert SCALES not in state  # the loader's state is an ordinary float32 checkpoint's
    loaded = state["model"]
    for name, w in original.items():  # each weight within half a step of its channel's int8 grid
        if w.is_floating_point() and w.dim() >= 2:
            step = w.abs().flatten(1).amax(dim=1) / 127
            assert ((loaded[name] - w).abs().flatten(1).amax(dim=1) <= step * 0.51 + 1e-7).all(), name
    assert len(Detector.load(shipped_det, "cpu", bf16=False).predict([image])[0]) > 0


def test_verify_names_a_file_whose_bytes_changed_or_that_is_missing(models: tuple[Path, Path], tmp_path: Path) -> None:
    card = ship(DETECTOR, models[0], tmp_path, ORIGIN, {})
    assert [c.name for c in verify(tmp_path)] == [DETECTOR]
    file = tmp_path / card.file
    data = bytearray(file.read_bytes())
    data[len(data) // 2] ^= 1
    file.write_bytes(bytes(data))
    with pytest.raises(DataError, match=r"detector\.pt.*sha256"):
        verify(tmp_path)
    file.unlink()
    with pytest.raises(DataError, match="missing"):
        verify(tmp_path)


def test_a_shipped_model_whose_file_is_not_its_cards_is_refused_where_it_is_used(models: tuple[Path, Path],
                                                                                 tmp_path: Path) -> None:
    card = ship(DETECTOR, models[0], tmp_path, ORIGIN, {})
    assert shipped_model(DETECTOR, tmp_path) == tmp_path / card.file
    (tmp_path / card.file).write_bytes(b"not the model")
    with pytest.raises(DataError, match=r"detector\.pt.*sha256"):
        shipped_model(DETECTOR, tmp_path)
    outside = card.model_copy(update={"file": "../elsewhere.pt"})
    (tmp_path / "detector.json").write_text(outside.model_dump_json())
    with pytest.raises(DataError, match="not a file name"):
        shipped(DETECTOR, tmp_path)


def test_without_a_card_there_is_no_shipped_model_and_the_error_says_how_to_get_one(tmp_path: Path) -> None:
    assert shipped_card(DETECTOR, tmp_path) is None
    with pytest.raises(DataError, match="dvc repro"):
        shipped_model(DETECTOR, tmp_path)


def test_the_sample_is_a_split_and_scores_the_same_again(models: tuple[Path, Path], sequence: Path,
                                                         tmp_path: Path) -> None:
    detector, pose = (tmp_path / ship(n, p, tmp_path, ORIGIN, {}).file for n, p in zip((DETECTOR, POSE_ROBOT), models,
                                                                                       strict=True))
    sample = write_sample(sequence, tmp_path, 4)
    reader = open_split(sample)
    assert len(reader) == 4 and reader.manifest.frames == 4  # type: ignore[union-attr]
    assert next(iter(reader)).image_path.suffix == ".jpg"
    scores = app_scores(detector, [pose], sample)
    assert set(scores) == {"robot.found_fraction", "robot.pck_0.2", "robot.pck_0.5"}
    with pytest.raises(DataError, match="not shipped"):  # compact models that score off the full ones' do not ship
        write_sample_card(tmp_path, scores, {k: v + 0.5 for k, v in scores.items()}, 4)
    card = write_sample_card(tmp_path, scores, app_scores(models[0], [models[1]], sample), 4)
    assert set(card.models) == {DETECTOR, POSE_ROBOT}
    assert app_scores(detector, [pose], sample) == pytest.approx(card.scores, abs=card.tolerance)


def test_the_models_that_ship_match_their_cards_and_score_their_sample() -> None:
    cards = verify()
    if not cards:
        pytest.skip("no models ship in this checkout yet (scripts/ship_models.py after a default `dvc repro`)")
    folder = card_path(DETECTOR).parent
    sample = read_model(folder / SAMPLE_CARD, SampleCard)
    assert sample.models == {c.name: c.sha256 for c in cards}  # the scores are of these very files
    poses = [shipped_model(c.name) for c in cards if c.kind == "pose"]
    assert {PoseEstimator.load(p, "cpu", bf16=False).category for p in poses} >= {Category.ROBOT.value}
    scores = app_scores(shipped_model(DETECTOR), poses, folder / "sample")
    assert scores == pytest.approx(sample.scores, abs=sample.tolerance)
