"""Photographs that installed Python packages ship, no download needed: scikit-image's sample photos as real
scenes in the training backgrounds (`composite.backgrounds.package_photos`), and scikit-learn's and
matplotlib's as a folder the training data never draws from (the look-shift benchmark's backgrounds)."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

from ropose.errors import RoposeError

# (package, path inside it): photographs of real scenes, not drawings; the look-shift split's, never training's
PACKAGE_PHOTOS: tuple[tuple[str, str], ...] = (
    ("sklearn", "datasets/images/china.jpg"),
    ("sklearn", "datasets/images/flower.jpg"),
    ("matplotlib", "mpl-data/sample_data/grace_hopper.jpg"),
)


# scikit-image's photos of scenes and surfaces (its data folder also holds drawings, text and microscopy);
# grey ones are read as three equal channels
TRAINING_PACKAGE = "skimage"
TRAINING_PHOTOS: tuple[str, ...] = (
    "data/astronaut.png", "data/brick.png", "data/camera.png", "data/chelsea.png", "data/coffee.png",
    "data/grass.png", "data/gravel.png", "data/motorcycle_left.png", "data/rocket.jpg",
)


def package_photo(package: str, relative: str) -> Path:
    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        raise RoposeError(f"package {package} is not installed: its photo {relative} is a look-shift background")
    path = Path(next(iter(spec.submodule_search_locations))) / relative
    if not path.is_file():
        raise RoposeError(f"{path}: the {package} package no longer ships this photo (ropose.composite.photos)")
    return path


def copy_package_photos(folder: Path) -> list[Path]:
    """Copy every photo of `PACKAGE_PHOTOS` into ``folder`` (a background folder for `composite`)."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for package, relative in PACKAGE_PHOTOS:
        target = folder / f"{package}-{Path(relative).name}"
        shutil.copyfile(package_photo(package, relative), target)
        out.append(target)
    return out


def training_photos() -> tuple[Path, list[str]]:
    """The folder of scikit-image's photos and the names in it of `TRAINING_PHOTOS` (each checked to exist)."""
    paths = [package_photo(TRAINING_PACKAGE, relative) for relative in TRAINING_PHOTOS]
    return paths[0].parent, [p.name for p in paths]
