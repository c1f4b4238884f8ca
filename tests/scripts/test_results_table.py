from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from scripts import results_table


def test_tables_are_written_from_the_metrics_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "params.yaml").write_text("run: {profile: ci}\n")
    (tmp_path / "reports/evaluate/robot").mkdir(parents=True)
    (tmp_path / "reports/evaluate/robot/metrics.json").write_text(
        json.dumps({"pck_0.2": 0.123, "pck_0.5": 0.456, "px_median": 2.5}))
    (tmp_path / "reports/shift").mkdir(parents=True)
    (tmp_path / "reports/shift/gap.json").write_text(json.dumps({"pose_robot.pck_0.5.gap": 0.04}))
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{results_table.START}\nold\n{results_table.END}\nrest\n")
    monkeypatch.setattr(sys, "argv", ["results_table", "--readme", str(readme)])
    results_table.main()
    text = readme.read_text()
    assert "| evaluate: test PCK@0.2 (GT boxes) | 0.123 |" in text and "old" not in text
    assert "| shift: robot PCK@0.5, test minus look-shift split | 0.04 |" in text
    assert "median pixel error" not in text  # not a headline row: only on the full page
    assert text.startswith("intro\n") and text.endswith("rest\n") and "Profile `ci`" in text
    full = (tmp_path / "docs/results.md").read_text()
    assert "| evaluate: median pixel error | 2.5 |" in full and "| evaluate: test PCK@0.5 | 0.456 |" in full


def test_a_readme_without_the_markers_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "params.yaml").write_text("run: {profile: ci}\n")
    readme = tmp_path / "README.md"
    readme.write_text("no markers\n")
    monkeypatch.setattr(sys, "argv", ["results_table", "--readme", str(readme)])
    with pytest.raises(SystemExit, match="markers"):
        results_table.main()
    assert readme.read_text() == "no markers\n"
