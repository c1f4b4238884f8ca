"""Crossing sequences: a second arm sweeps across the first, with stable ids and labelled occlusion."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ropose.composite.crossing import CrossingConfig, pairs, sweep_x, write_crossing
from ropose.dataset import open_split
from ropose.sim.recorder import generate
from ropose.structures import Category, Visibility
from tests.helpers import small_sim_config


@pytest.fixture(scope="module")
def seq(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    generate(small_sim_config(splits={"train": 1}, sequences={"count": 1, "frames": 16}), out)
    return out / "seq_0"


def test_the_sweep_leaves_both_borders_and_comes_back() -> None:
    cfg = CrossingConfig(margin=0.3)
    xs = [sweep_x(t, 21, 100, cfg) for t in range(21)]
    assert xs[0] == pytest.approx(-30) and xs[10] == pytest.approx(130) and xs[20] == pytest.approx(-30)


@pytest.mark.parametrize("k", [0, 1])
def test_a_crossing_split_has_two_arms_with_stable_ids(seq: Path, tmp_path: Path, k: int) -> None:
    reader = open_split(seq)
    (pair,) = pairs([reader], {"seq_0": reader}, k + 1)[k:]
    assert pair.offset == 8 and pair.front == (k == 0)
    out = tmp_path / f"cross_{k}"
    assert write_crossing(pair, out, CrossingConfig(), k) == 16
    split = open_split(out)
    base_ids = {i.instance_id for f in reader for i in f.label.instances_of(Category.ROBOT)}
    robots = [f.label.instances_of(Category.ROBOT) for f in split]
    pasted = {i.instance_id for r in robots for i in r} - base_ids
    assert len(pasted) == 1 and sum(len(r) >= 2 for r in robots) >= 4  # one id for the second arm, in many frames
    assert any(len(r) == len(reader.frame("cam0", 0).label.instances_of(Category.ROBOT)) for r in robots)  # gone
    (pid,) = pasted
    for f in split:
        mask = f.mask()
        for inst in f.label.instances:
            assert inst.box is not None and (mask == inst.instance_id).any()
    if pair.front:  # in front it hides some of the first arm's joints somewhere in the sweep
        base = [i for f in split for i in f.label.instances_of(Category.ROBOT) if i.instance_id != pid]
        original = [i for f in reader for i in f.label.instances_of(Category.ROBOT)]
        hidden = sum(int((i.visibility() == Visibility.OCCLUDED).sum()) for i in base)
        assert hidden >= sum(int((i.visibility() == Visibility.OCCLUDED).sum()) for i in original)


def test_a_finished_crossing_is_kept_and_new_settings_rewrite_it(seq: Path, tmp_path: Path) -> None:
    reader = open_split(seq)
    (pair,) = pairs([reader], {"seq_0": reader}, 1)
    out = tmp_path / "cross_0"
    write_crossing(pair, out, CrossingConfig(), 0)
    stamp = (out / "manifest.json").stat().st_mtime_ns
    write_crossing(pair, out, CrossingConfig(), 0)
    assert (out / "manifest.json").stat().st_mtime_ns == stamp
    write_crossing(pair, out, CrossingConfig(scale=(0.5, 0.6)), 0)
    assert (out / "manifest.json").stat().st_mtime_ns != stamp
    assert np.isfinite([f.label.instances[0].box.x0 for f in open_split(out)]).all()  # type: ignore[union-attr]
