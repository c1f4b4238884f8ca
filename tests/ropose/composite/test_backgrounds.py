"""Background sources: the user's folder (any image size), the procedural generators, and the factory."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from pydantic import ValidationError

from ropose.composite.backgrounds import (
    GENERATORS,
    KEY_GREEN,
    BackgroundConfig,
    FolderBackgrounds,
    MixedBackgrounds,
    ProceduralBackgrounds,
    avoid_key_green,
    make_backgrounds,
)
from ropose.errors import ConfigError, DataError, RoposeError

W, H = 160, 120


@pytest.fixture
def photo_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "photos"
    rng = np.random.default_rng(0)
    sizes = {"big.jpg": (400, 300), "wide.png": (500, 90), "nested/tall.jpeg": (100, 380), "small.png": (40, 30)}
    for name, (w, h) in sizes.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        assert cv2.imwrite(str(path), rng.integers(0, 256, (h, w, 3), dtype=np.uint8))
    (folder / "notes.txt").write_text("not an image")
    return folder


def test_folder_lists_images_recursively_and_sorted(photo_folder: Path) -> None:
    source = FolderBackgrounds(photo_folder)
    assert source.files == ["big.jpg", "nested/tall.jpeg", "small.png", "wide.png"]


def test_folder_returns_the_requested_shape_for_any_image_size(photo_folder: Path) -> None:
    source = FolderBackgrounds(photo_folder, scale=(1.0, 2.0))
    rng = np.random.default_rng(1)
    seen = set()
    for _ in range(40):
        image, record = source.sample(rng, W, H)
        assert image.shape == (H, W, 3) and image.dtype == np.uint8
        assert record["source"] == "folder"
        x0, y0, x1, y1 = record["crop"]
        iw, ih = record["image_size"]
        assert 0 <= x0 < x1 <= iw and 0 <= y0 < y1 <= ih
        json.dumps(record)
        seen.add(record["file"])
    assert "small.png" in seen  # smaller than the frame: scaled up, then cropped


def test_folder_is_deterministic_by_seed(photo_folder: Path) -> None:
    source = FolderBackgrounds(photo_folder)
    a = source.sample(np.random.default_rng(5), W, H)
    b = source.sample(np.random.default_rng(5), W, H)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_missing_or_empty_folder_is_named(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere"
    with pytest.raises(RoposeError, match="nowhere"):
        FolderBackgrounds(missing)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(RoposeError, match=r"empty.*is empty"):
        FolderBackgrounds(empty)
    (empty / "readme.md").write_text("no images here")
    with pytest.raises(RoposeError, match=r"empty.*no \.jpg"):
        FolderBackgrounds(empty)


def test_corrupt_image_is_a_data_error_naming_the_file(tmp_path: Path) -> None:
    (tmp_path / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    source = FolderBackgrounds(tmp_path)
    with pytest.raises(DataError, match=r"broken\.png"):
        source.sample(np.random.default_rng(0), W, H)


@pytest.mark.parametrize("kind", sorted(GENERATORS))
def test_procedural_generator(kind: str) -> None:
    source = ProceduralBackgrounds([kind])
    a, rec_a = source.sample(np.random.default_rng(0), 640, 480)
    b, _ = source.sample(np.random.default_rng(1), 640, 480)
    again, rec_again = source.sample(np.random.default_rng(0), 640, 480)
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8
    assert not np.array_equal(a, b)
    assert np.array_equal(a, again) and rec_a == rec_again and rec_a["kind"] == kind
    json.dumps(rec_a)
    for image in (a, b):
        near_key = np.linalg.norm(image.astype(np.float32) - KEY_GREEN, axis=2) < 30
        assert near_key.mean() < 0.2


def test_procedural_record_redraws_the_image() -> None:
    image, record = ProceduralBackgrounds().sample(np.random.default_rng(3), W, H)
    generator = GENERATORS[str(record["kind"])]
    redrawn = avoid_key_green(generator(np.random.default_rng(int(str(record["seed"]))), W, H))
    assert np.array_equal(image, redrawn)


def test_unknown_procedural_kind_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="nope"):
        ProceduralBackgrounds(["nope"])


def test_make_backgrounds(photo_folder: Path) -> None:
    with pytest.raises(ConfigError, match=r"composite\.backgrounds"):
        make_backgrounds(BackgroundConfig(procedural=False))
    assert isinstance(make_backgrounds(BackgroundConfig()), ProceduralBackgrounds)
    cfg = BackgroundConfig(folder=photo_folder.name, folder_weight=0.5)
    mixed = make_backgrounds(cfg, root=photo_folder.parent)
    assert isinstance(mixed, MixedBackgrounds)
    rng = np.random.default_rng(0)
    kinds = {mixed.sample(rng, W, H)[1]["source"] for _ in range(30)}
    assert kinds == {"folder", "procedural"}
    only_folder = make_backgrounds(BackgroundConfig(folder=str(photo_folder), procedural=False))
    assert isinstance(only_folder, FolderBackgrounds)


def test_package_photos_take_their_share_beside_the_folder_and_procedural(photo_folder: Path) -> None:
    cfg = BackgroundConfig(folder=str(photo_folder), folder_weight=0.3, package_photos=0.4)
    mixed = make_backgrounds(cfg)
    assert isinstance(mixed, MixedBackgrounds) and np.allclose(mixed.p, [0.3, 0.4, 0.3])
    rng = np.random.default_rng(0)
    records = [mixed.sample(rng, W, H)[1] for _ in range(300)]
    counts = {k: sum(r["source"] == k for r in records) for k in ("folder", "skimage", "procedural")}
    assert all(60 <= n <= 150 for n in counts.values()), counts
    assert {r["file"] for r in records if r["source"] == "skimage"} <= {"astronaut.png", "brick.png", "camera.png",
        "chelsea.png", "coffee.png", "grass.png", "gravel.png", "motorcycle_left.png", "rocket.jpg"}
    # off (the default): the same draws as before the option existed
    plain = make_backgrounds(BackgroundConfig(folder=str(photo_folder)))
    assert isinstance(plain, MixedBackgrounds) and np.allclose(plain.p, [0.5, 0.5])
    with pytest.raises(ValidationError, match="nothing would be left"):
        BackgroundConfig(folder=str(photo_folder), folder_weight=0.7, package_photos=0.4)
    assert BackgroundConfig(package_photos=0.4, folder_weight=0.9).package_photos == 0.4  # no folder: no share


def test_config_validation() -> None:
    for bad in ({"scale": (1.5, 1.0)}, {"scale": (0.0, 1.0)}, {"folder_weight": 1.5}, {"extra": 1}):
        with pytest.raises(ValidationError):
            BackgroundConfig.model_validate(bad)
