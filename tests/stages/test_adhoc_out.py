"""An ad hoc run of a data stage into another --out writes its report there, never over the pipeline's."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from pipeline.compose import compose
from stages import composite, sim


def test_sim_and_composite_into_another_out_leave_the_tracked_reports_alone(
        repo_root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    params = compose(repo_root / "params", "ci")
    params["sim"]["splits"] = {"train": 2, "val": 1, "test": 1}
    params["sim"]["sequences"]["count"] = 0
    (tmp_path / "params.yaml").write_text(yaml.safe_dump(params))
    monkeypatch.chdir(tmp_path)  # the stage's root: its MLflow store and its reports/
    sim.run(tmp_path / "params.yaml", tmp_path, out_dir=tmp_path / "mysim", workers=1)
    composite.run(tmp_path / "params.yaml", tmp_path, in_dir=tmp_path / "mysim", out_dir=tmp_path / "mycomp",
                  workers=1)
    assert not (tmp_path / "reports").exists()
    assert json.loads((tmp_path / "mysim/report/metrics.json").read_text())["train.images"] == 2
    assert (tmp_path / "mycomp/report/metrics.json").is_file()
    assert (tmp_path / "mycomp/report/sheets/train.png").is_file()
