from __future__ import annotations

import colorsys

import numpy as np

from ropose.sim.textures import random_rgb, write_textures
from tests.helpers import small_sim_config


def test_random_colours_avoid_the_key_greens() -> None:
    rng = np.random.default_rng(0)
    hues = [colorsys.rgb_to_hsv(*random_rgb(rng, (70.0, 170.0)))[0] * 360 for _ in range(2000)]
    hues_arr = np.array(hues)
    assert not ((hues_arr > 70.0 + 1e-6) & (hues_arr < 170.0 - 1e-6)).any()
    assert hues_arr.min() < 30 and hues_arr.max() > 300  # the rest of the circle is used


def test_texture_pool_is_deterministic() -> None:
    cfg = small_sim_config(appearance={"textures": 3})
    a = [p.read_bytes() for p in write_textures(cfg)]
    assert len(a) == 3 and a == [p.read_bytes() for p in write_textures(cfg)]
    assert write_textures(small_sim_config()) == []
