"""How a frame's look is drawn: dressed humans, and what dressing leaves alone."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from pydantic import ValidationError

from ropose.sim.config import SimConfig
from ropose.sim.planning import sample_look
from ropose.sim.scene import Scene
from tests.helpers import small_sim_config

APPEARANCE = {"random_colors": 0.5, "textures": 2, "texture_probability": 0.3, "random_light": True}


def _scene(**appearance: object) -> Scene:
    return Scene(small_sim_config(humans={"count": [2, 2]}, appearance=APPEARANCE | appearance), render=False)


@pytest.fixture(scope="module")
def scenes() -> Iterator[tuple[Scene, Scene]]:
    plain, dressed = _scene(human_clothes=0.0), _scene(human_clothes=1.0, long_sleeves=0.0)
    yield plain, dressed
    plain.close()
    dressed.close()


def _part_colours(scene: Scene, colours: tuple, part: str) -> set[tuple]:
    return {c for worn, c in zip(scene.human_parts, colours, strict=True) if worn == part}


def test_dressed_humans_have_skin_a_shirt_and_trousers(scenes: tuple[Scene, Scene]) -> None:
    _, scene = scenes
    # every humanoid link is covered: head and hands skin, the rest clothes (the base link has no shape)
    assert scene.human_parts.count("skin") == 4 and {"shirt", "sleeve", "trousers", "shoe"} <= set(scene.human_parts)
    skin_tones = np.array(scene.config.appearance.skin_rgb)
    for seed in range(20):
        look = sample_look(scene, np.random.default_rng(seed))
        for colours in look.human_rgba:
            skin, shirt, trousers = (_part_colours(scene, colours, p) for p in ("skin", "shirt", "trousers"))
            # one colour per garment (short sleeves: the forearms are skin too)
            assert len(skin) == len(shirt) == len(trousers) == 1
            assert _part_colours(scene, colours, "sleeve") == skin
            rgb = np.array(next(iter(skin))[:3])
            ratio = rgb / skin_tones
            assert np.any(np.all((ratio > 0.89) & (ratio < 1.11), axis=1)), f"{rgb} is no skin tone"
            assert len(set(colours)) >= 3  # not a one-colour mannequin


def test_dressing_changes_only_the_humans(scenes: tuple[Scene, Scene]) -> None:
    plain, dressed = scenes
    changed = 0
    for seed in range(20):
        a, b = (sample_look(s, np.random.default_rng(seed)) for s in (plain, dressed))
        assert (a.robot_rgba, a.robot_texture, a.light) == (b.robot_rgba, b.robot_texture, b.light)
        assert all(len(set(c)) == 1 for c in a.human_rgba)  # undressed: one colour per body
        changed += a.human_rgba != b.human_rgba
    assert changed == 20


def test_apply_look_paints_each_human_link(scenes: tuple[Scene, Scene]) -> None:
    _, scene = scenes
    look = sample_look(scene, np.random.default_rng(3))
    scene.apply_look(look)
    for bodies, colours in zip(scene.humans, look.human_rgba, strict=True):
        for body in bodies:
            painted = {v[1]: tuple(round(c, 4) for c in v[7]) for v in scene.client.getVisualShapeData(body)}
            for link, rgba in painted.items():
                assert rgba == tuple(round(c, 4) for c in colours[link + 1])


def test_skin_tones_must_be_unit_rgb() -> None:
    with pytest.raises(ValidationError, match=r"skin_rgb\[1\]"):
        SimConfig.model_validate({"appearance": {"skin_rgb": [[0.5, 0.4, 0.3], [200, 150, 100]]}})
