"""The look-shift backgrounds: photos that installed packages ship, copied into a folder composite reads."""

from __future__ import annotations

from pathlib import Path

import pytest

from ropose.composite import photos
from ropose.composite.backgrounds import FolderBackgrounds
from ropose.errors import RoposeError


def test_the_package_photos_become_a_background_folder(tmp_path: Path) -> None:
    import numpy as np

    copied = photos.copy_package_photos(tmp_path / "photos")
    assert len(copied) == len(photos.PACKAGE_PHOTOS) and all(p.stat().st_size > 10_000 for p in copied)
    image, record = FolderBackgrounds(tmp_path / "photos").sample(np.random.default_rng(0), 320, 240)
    assert image.shape == (240, 320, 3) and record["source"] == "folder" and image.std() > 10  # a photo, not flat


def test_a_photo_a_package_no_longer_ships_is_named(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(photos, "PACKAGE_PHOTOS", (("matplotlib", "mpl-data/sample_data/gone.jpg"),))
    with pytest.raises(RoposeError, match=r"gone\.jpg"):
        photos.copy_package_photos(tmp_path)
    with pytest.raises(RoposeError, match="not installed"):
        photos.package_photo("no_such_package_xyz", "a.jpg")


def test_the_training_photos_are_scenes_that_scikit_image_ships() -> None:
    from ropose.io import read_rgb

    folder, names = photos.training_photos()
    assert len(names) == len(photos.TRAINING_PHOTOS) >= 8
    for name in names:
        image = read_rgb(folder / name)
        assert image.ndim == 3 and image.shape[2] == 3 and min(image.shape[:2]) >= 256 and image.std() > 10
    from ropose.fingerprint import file_sha256

    shift = {file_sha256(photos.package_photo(package, relative)) for package, relative in photos.PACKAGE_PHOTOS}
    assert not shift & {file_sha256(folder / name) for name in names}  # the shift split's photos are never training's
