"""Schemas of a split folder's metadata and manifest, and the folder layout."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field

from ropose.structures import CameraIntrinsics, Strict

FORMAT_VERSION = 1

METADATA_FILE = "metadata.json"
MANIFEST_FILE = "manifest.json"
RGB_DIR = "rgb"
MASK_DIR = "mask"
OCCLUDER_ID = 255  # mask value of scene objects that hide instances but are none (the sim's distractors)


def next_instance_id(mask: np.ndarray) -> int:
    """The id a new instance takes in ``mask``: one above every instance's (occluders are none)."""
    ids = mask[mask != OCCLUDER_ID]
    return int(ids.max(initial=0)) + 1
LABEL_DIR = "labels"


class DatasetMetadata(Strict):
    """What a reader must know about a split without guessing; written before any frame."""

    format_version: int = FORMAT_VERSION
    robot_type: str
    simulated: bool
    greenscreened: bool
    generator: str = Field(description="program that wrote the split, e.g. 'ropose.sim'")
    generator_version: str
    seed: int | None = None
    renderer: str | None = None
    cameras: dict[str, CameraIntrinsics] = Field(min_length=1)
    skeletons: dict[str, str] = Field(description="category -> skeleton name")
    occlusion_labelled: bool = Field(default=True, description="False where 'occluded' was never decided")
    config_hash: str | None = Field(default=None, description="hash of the settings that made the split")
    settings: dict[str, Any] = Field(default_factory=dict)


class Manifest(Strict):
    """Counts over a finished split; its presence marks the split complete."""

    frames: int = Field(ge=0, description="frame indices per camera")
    cameras: list[str]
    images: int = Field(ge=0)
    instances: dict[str, int]
    redundant_frames: int = Field(ge=0)
    sequences: list[str] = Field(default_factory=list)


def frame_stem(index: int) -> str:
    return f"{index:06d}"


def camera_dir(split_dir: Path, camera: str) -> Path:
    return split_dir / camera


def label_path(split_dir: Path, camera: str, index: int) -> Path:
    return split_dir / camera / LABEL_DIR / f"{frame_stem(index)}.json"


def rgb_relpath(index: int) -> str:
    return f"{RGB_DIR}/{frame_stem(index)}.png"


def mask_relpath(index: int) -> str:
    return f"{MASK_DIR}/{frame_stem(index)}.png"
