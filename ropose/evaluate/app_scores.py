"""What the streaming application scores on a labelled split, on any machine alike: the check that shipped
models still score what their sample card says (`ropose.shipped`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ropose.app.config import AppConfig, Runtime, Views
from ropose.app.outputs import frame_record
from ropose.app.source import SourceFrame
from ropose.app.stream import Models, StreamApp
from ropose.dataset.reader import open_split
from ropose.evaluate.run_records import score_records
from ropose.io import read_rgb
from ropose.structures import Category
from ropose.track.config import TrackerConfig


def app_scores(detector: Path, poses: Sequence[Path], split: Path) -> dict[str, float]:
    """Per category the fraction found and PCK@0.2 / 0.5 of what the streaming application (one view each,
    tracking on, fp32 torch on the CPU: the same on every machine) writes for the frames of ``split``'s first camera
    (one stream, as a user's video), scored as `ropose run`'s output is."""
    cfg = AppConfig(detector_views=Views.SINGLE, pose_views=Views.SINGLE, bf16=False, runtime=Runtime.TORCH)
    models = Models.load(detector, list(poses), cfg, "cpu")
    app = StreamApp(models, cfg, TrackerConfig())
    reader = open_split(split)
    camera = reader.cameras[0]
    records: list[dict[str, Any]] = []
    for index in reader.indices(camera):
        frame = reader.frame(camera, index)
        image = read_rgb(frame.image_path)
        records.append(frame_record(app.process(SourceFrame(index, f"{camera}/{index}", image, camera))))
    scores: dict[str, float] = {}
    for category in (c for c in Category if c.value in models.poses):
        got = score_records(records, reader, category)
        for key in ("found_fraction", "pck_0.2", "pck_0.5"):
            if key in got:
                scores[f"{category.value}.{key}"] = float(got[key])
    return scores
