"""Calibration measured on a rendered sequence: exact pixels give the true camera, noise costs, and the
3D side comes from forward kinematics of the recorded angles, not from the labels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ropose.calib.config import CalibrateConfig
from ropose.calib.evaluate import errors_over_frames, fixed_source, ground_truth_source, sequences
from ropose.dataset import open_split
from ropose.sim.recorder import generate
from ropose.structures import Category
from tests.helpers import small_sim_config


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(splits={"train": 1}, sequences={"count": 1, "frames": 10}), out)
    return out / "seq_0"


def test_forward_kinematics_reproduces_the_labels_3d(seq: Path) -> None:
    reader = open_split(seq)
    (s,) = sequences(reader, "seq_0")
    label = reader.frame("cam0", s.frames[3]).label.instances_of(Category.ROBOT)[0]
    assert np.abs(s.points[3] - label.joints_world()).max() < 1e-6


def test_exact_pixels_give_the_true_camera_and_noise_costs(seq: Path) -> None:
    (s,) = sequences(open_split(seq), "seq_0")
    cfg = CalibrateConfig(frames=[1, 5], trials=3)
    exact = errors_over_frames([s], ground_truth_source(0.0), cfg, seed=0)
    noisy = errors_over_frames([s], ground_truth_source(3.0), cfg, seed=0)
    assert exact[5]["translation_mm"] < 1.0 and exact[5]["failed"] == 0
    assert noisy[5]["translation_mm"] > 10 * exact[5]["translation_mm"] and noisy[5]["reprojection_px"] > 1
    nothing = {s.name: [np.full((7, 3), np.nan) for _ in s.frames]}  # a network that found no robot
    none = errors_over_frames([s], fixed_source(nothing), cfg, seed=0)
    assert none[5]["failed"] == 1.0 and np.isnan(none[5]["translation_mm"])
