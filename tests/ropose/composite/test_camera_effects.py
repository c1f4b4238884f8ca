"""Over-exposure, backlight and motion blur: each does what a camera does, and off draws nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ropose.composite.backgrounds import ProceduralBackgrounds
from ropose.composite.camera_effects import (
    Backlight,
    MotionBlur,
    OverExposure,
    apply_backlight,
    apply_overexposure,
    blur_moving,
    line_kernel,
)
from ropose.composite.runner import CompositeConfig, _velocities, composite_frame
from ropose.dataset import open_split
from ropose.sim.recorder import generate
from tests.helpers import small_sim_config


def test_a_line_kernel_spans_the_motion_through_its_centre() -> None:
    k = line_kernel(10.0, 0.0)
    assert k is not None and k.shape == (11, 11) and abs(k.sum() - 1) < 1e-6
    assert (k[5] > 0).sum() == 11 and k[:5].sum() == 0 and k[6:].sum() == 0
    assert line_kernel(0.3, 0.4) is None  # under a pixel: no blur


def test_only_what_moves_is_smeared_along_its_motion() -> None:
    fg = np.full((60, 80, 3), 200, np.uint8)
    alpha, mask = np.zeros((60, 80), np.float32), np.zeros((60, 80), np.uint8)
    alpha[20:30, 20:30], mask[20:30, 20:30] = 1, 1  # moving right
    alpha[40:50, 50:60], mask[40:50, 50:60] = 1, 2  # still
    _, a, record = blur_moving(fg, alpha, mask, {1: (12.0, 0.0)}, np.random.default_rng(0),
                                  MotionBlur(p=1.0, exposure=(1.0, 1.0)))
    assert a[25, 16] > 0.1 and a[25, 33] > 0.1 and a[17, 25] < 1e-6  # wider, not taller
    assert np.array_equal(a[40:50, 50:60], alpha[40:50, 50:60]) and record["motion_blur"]["px"]["1"][0] > 0


def test_over_exposure_and_backlight() -> None:
    image = np.full((60, 80, 3), 120, np.uint8)
    bright, rec = apply_overexposure(image, np.random.default_rng(0), OverExposure(p=1.0))
    assert bright.mean() > 160 and rec["overexposure"] >= 1.4
    lit, rec = apply_backlight(image, np.random.default_rng(0), Backlight(p=1.0, glare_px=(2.0, 2.0)))
    x0, y0, x1, y1 = rec["backlight"]["window"]
    assert lit[(y0 + y1) // 2, (x0 + x1) // 2].min() == 255 and lit.min() < 120 * 0.75


@pytest.mark.parametrize("effect", [OverExposure(), Backlight()])
def test_off_draws_nothing(effect: OverExposure | Backlight) -> None:
    rng = np.random.default_rng(0)
    image = np.zeros((4, 4, 3), np.uint8)
    fn = apply_overexposure if isinstance(effect, OverExposure) else apply_backlight
    out, record = fn(image, rng, effect)  # type: ignore[arg-type]
    assert out is image and record == {} and rng.random() == np.random.default_rng(0).random()


def test_a_sequence_frame_is_blurred_and_keeps_its_labels(tmp_path: Path) -> None:
    generate(small_sim_config(splits={}, sequences={"count": 1, "frames": 12, "max_joint_step": 1.0,
                                                    "segment_frames": [2, 3], "dwell_frames": [0, 0]},
                              humans={"count": [0, 0]}), tmp_path)
    reader = open_split(tmp_path / "seq_0")
    frame = max((reader.frame("cam0", i) for i in range(1, 11)),  # the frame whose arm moves most
                key=lambda f: np.hypot(*_velocities(reader, f).get(1, (0.0, 0.0))))
    sharp = composite_frame(reader, frame, ProceduralBackgrounds(), CompositeConfig())
    blurred = composite_frame(reader, frame, ProceduralBackgrounds(), CompositeConfig(
        camera={"motion_blur": {"p": 1.0, "exposure": [1.0, 1.0]}}))  # type: ignore[arg-type]
    assert blurred[2].instances == sharp[2].instances and np.array_equal(blurred[1], sharp[1])
    moved = blurred[2].provenance["camera_effects"]["motion_blur"]["px"]["1"]
    assert np.hypot(*moved) >= 1 and not np.array_equal(blurred[0], sharp[0])
    assert "camera_effects" not in sharp[2].provenance


def test_the_window_lies_behind_the_robots_and_people() -> None:
    image = np.full((60, 80, 3), 120, np.uint8)
    lit, rec = apply_backlight(image, np.random.default_rng(0), Backlight(p=1.0, glare_px=(2.0, 2.0)))
    x0, y0, x1, y1 = rec["backlight"]["window"]
    robot = np.zeros((60, 80), np.uint8)
    robot[(y0 + y1) // 2, (x0 + x1) // 2] = 1  # a robot pixel in front of the window's middle
    lit_robot, _ = apply_backlight(image, np.random.default_rng(0), Backlight(p=1.0, glare_px=(2.0, 2.0)), robot)
    assert lit[(y0 + y1) // 2, (x0 + x1) // 2].min() == 255  # the window itself
    assert lit_robot[(y0 + y1) // 2, (x0 + x1) // 2].max() < 255  # the robot is not painted white
    assert (lit_robot[robot == 0] == lit[robot == 0]).all()  # the background is lit as before
