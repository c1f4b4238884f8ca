from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from scripts import ship_models
from tests.helpers import tiny_model_files


def test_publish_swaps_the_set_and_leaves_no_stale_card(tmp_path: Path) -> None:
    out, staging = tmp_path / "shipped", tmp_path / "staging"
    out.mkdir()
    staging.mkdir()
    for name in ("detector", "pose_robot", "pose_person"):  # the old set: three models
        (out / f"{name}.json").write_text("old")
        (out / f"{name}.pt").write_text("old")
    (out / "__init__.py").write_text("# the package")
    for name in ("detector", "pose_robot"):  # the new one: no person network
        (staging / f"{name}.json").write_text("new")
        (staging / f"{name}.pt").write_text("new")
    (staging / "sample").mkdir()
    (staging / "sample.json").write_text("new")
    ship_models.publish(staging, out)
    assert sorted(p.name for p in out.iterdir()) == ["__init__.py", "detector.json", "detector.pt", "pose_robot.json",
                                                     "pose_robot.pt", "sample", "sample.json"]
    assert (out / "detector.pt").read_text() == "new"


def test_a_refused_set_leaves_the_shipped_files_as_they_were(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    root = tmp_path / "repo"
    (root / "models/detector").mkdir(parents=True)
    detector, _ = tiny_model_files(tmp_path / "tiny")
    (root / "models/detector/model.pt").write_bytes(detector.read_bytes())  # no pose network trained
    (root / "params.yaml").write_text("run: {profile: default}\n")
    for cmd in (["init", "-q"], ["add", "params.yaml"], ["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm",
                                                        "x"]):
        subprocess.run(["git", *cmd], cwd=root, check=True)
    out = tmp_path / "shipped"
    out.mkdir()
    (out / "detector.json").write_text("old card")
    monkeypatch.setattr(sys, "argv", ["ship_models", "--root", str(root), "--out", str(out)])
    with pytest.raises(SystemExit, match="must both be trained"):
        ship_models.main()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["repo", "shipped", "tiny"]  # no staging left behind
    assert [p.name for p in out.iterdir()] == ["detector.json"] and (out / "detector.json").read_text() == "old card"
