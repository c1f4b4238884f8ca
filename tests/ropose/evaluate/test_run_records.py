"""Scoring `ropose run`'s JSON lines against labels: perfect records score 1, empty ones 0."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ropose.dataset import open_split
from ropose.evaluate.run_records import score_records
from ropose.instances import Instances
from ropose.sim.recorder import generate
from ropose.structures import Category
from tests.helpers import small_sim_config


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(splits={"train": 3}, sequences={"count": 0}), out)
    return out / "train"


def _records(split: Path, shift: float) -> list[dict]:
    reader = open_split(split)
    out = []
    for frame in reader:
        robots = Instances.from_labels(frame.label.instances_of(Category.ROBOT))
        kp = robots.keypoints.copy()  # type: ignore[union-attr]
        kp[..., 0] += shift
        items = [{**r, "source": "detector"} for r in robots.with_keypoints(kp).to_json()]
        out.append({"frame": frame.label.frame, "name": f"{frame.label.camera}/{frame.label.frame:06d}",
                    "instances": items})
    return out


def test_records_of_the_labels_score_perfectly_and_far_off_ones_do_not(split: Path) -> None:
    reader = open_split(split)
    perfect = score_records(_records(split, 0.0), reader)
    assert perfect["found_fraction"] == 1.0 and perfect["pck_0.2"] == 1.0 and perfect["track.idf1"] == 1.0
    off = score_records(_records(split, 500.0), reader)
    assert off["found_fraction"] == 1.0 and off["pck_0.8"] == 0.0
    empty = [{**r, "instances": []} for r in _records(split, 0.0)]
    none = score_records(empty, reader)
    assert none["found_fraction"] == 0.0 and none["pck_0.8"] == 0.0 and np.isfinite(none["pck_0.2"])


def test_a_frame_the_run_could_not_read_counts_its_robots_as_missed(split: Path) -> None:
    reader = open_split(split)
    records = _records(split, 0.0)
    records[1] = {"frame": records[1]["frame"], "name": records[1]["name"], "error": "not a readable image",
                  "instances": []}
    got = score_records(records, reader)
    perfect = score_records(_records(split, 0.0), reader)
    assert got["instances"] == perfect["instances"] and got["found_fraction"] < 1.0 and got["pck_0.2"] < 1.0
