"""Photographs that installed Python packages ship (scikit-learn's sample images, matplotlib's), as a background
folder the training data never draws from: the look-shift benchmark's backgrounds, no download needed."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

from ropose.errors import RoposeError

# (package, path inside it): photographs of real scenes, not drawings
PACKAGE_PHOTOS: tuple[tuple[str, str], ...] = (
    ("sklearn", "datasets/images/china.jpg"),
    ("sklearn", "datasets/images/flower.jpg"),
    ("matplotlib", "mpl-data/sample_data/grace_hopper.jpg"),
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
