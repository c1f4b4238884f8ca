"""Sources of `ropose run`: every kind a user may pass, and the bad ones named."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from ropose.app.source import SourceError, open_source
from ropose.calib.recording import frame_time
from ropose.sim.recorder import generate
from tests.helpers import small_sim_config


def _images(folder: Path, n: int, size: tuple[int, int] = (64, 48)) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n):
        path = folder / f"img_{i:02d}.png"
        cv2.imwrite(str(path), np.full((size[1], size[0], 3), 20 * i, np.uint8))
        paths.append(path)
    return paths


def write_video(path: Path, n: int, size: tuple[int, int] = (64, 48)) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, size)
    for i in range(n):
        writer.write(np.full((size[1], size[0], 3), 10 * i, np.uint8))
    writer.release()
    return path


def test_a_folder_of_images_in_name_order_with_a_corrupt_one_reported(tmp_path: Path) -> None:
    paths = _images(tmp_path / "shots", 3)
    paths[1].write_bytes(b"not a png")
    frames = list(open_source(tmp_path / "shots"))
    assert [f.name for f in frames] == ["img_00.png", "img_01.png", "img_02.png"]
    assert frames[1].image is None and "img_01.png" in (frames[1].error or "")
    assert frames[2].image is not None and frames[2].image.shape == (48, 64, 3)


def test_images_are_in_the_order_of_the_numbers_in_their_names(tmp_path: Path) -> None:
    """Before, as text: img_1, img_10, img_11, img_2, so --fps timed img_10 as the second frame."""
    folder = tmp_path / "shots"
    folder.mkdir()
    for name in ("img_10.png", "img_2.png", "img_11.png", "img_1.png"):
        cv2.imwrite(str(folder / name), np.zeros((4, 4, 3), np.uint8))
    frames = list(open_source(folder))
    assert [f.name for f in frames] == ["img_1.png", "img_2.png", "img_10.png", "img_11.png"]
    assert [frame_time(f, 10.0, 0.0) for f in frames] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert [f.name for f in open_source(str(folder / "img_*.png"))] == [f.name for f in frames]


def test_decimal_names_are_ordered_as_decimals(tmp_path: Path) -> None:
    for name in ("10.0.png", "9.5.png", "12.5.png", "12.25.png"):
        cv2.imwrite(str(tmp_path / name), np.zeros((4, 4, 3), np.uint8))
    assert [f.name for f in open_source(tmp_path)] == ["9.5.png", "10.0.png", "12.25.png", "12.5.png"]


def test_a_glob_a_single_image_and_a_video(tmp_path: Path) -> None:
    _images(tmp_path, 4)
    assert len(list(open_source(str(tmp_path / "img_0[12].png")))) == 2
    one = open_source(tmp_path / "img_03.png")
    assert one.count == 1 and next(iter(one)).image is not None
    video = open_source(write_video(tmp_path / "clip.mp4", 5))
    frames = list(video)
    assert len(frames) == video.count == 5 and video.fps == pytest.approx(10.0)
    assert all(f.image is not None and f.image.shape == (48, 64, 3) for f in frames)
    assert [f.timestamp for f in frames] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])  # the first at 0, not unknown


def test_a_dataset_split_brings_its_labels(tmp_path: Path) -> None:
    generate(small_sim_config(splits={"train": 2}, sequences={"count": 0}), tmp_path)
    frames = list(open_source(tmp_path / "train"))
    assert len(frames) == 2 and all(f.label is not None and f.image is not None for f in frames)
    assert frames[0].stream == "cam0"


@pytest.mark.parametrize("what", ["missing", "empty_folder", "not_a_video", "no_match", "camera"])
def test_bad_sources_are_named(tmp_path: Path, what: str) -> None:
    spec = {"missing": str(tmp_path / "nope.mp4"), "empty_folder": str(tmp_path),
            "not_a_video": str(tmp_path / "x.mp4"), "no_match": str(tmp_path / "*.png"), "camera": "97"}[what]
    (tmp_path / "x.mp4").write_text("hello")
    message = {"missing": "does not exist", "empty_folder": "no images in it", "not_a_video": "cannot be opened",
               "no_match": "no images match", "camera": "camera 97"}[what]
    with pytest.raises(SourceError, match=message):
        open_source(spec)
