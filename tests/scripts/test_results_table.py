from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from scripts import results_table


def test_table_is_written_from_the_metrics_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "params.yaml").write_text("run: {profile: ci}\n")
    (tmp_path / "reports/evaluate/robot").mkdir(parents=True)
    (tmp_path / "reports/evaluate/robot/metrics.json").write_text(json.dumps({"pck_0.2": 0.123, "pck_0.5": 0.456}))
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{results_table.START}\nold\n{results_table.END}\nrest\n")
    monkeypatch.setattr(sys, "argv", ["results_table", "--readme", str(readme)])
    results_table.main()
    text = readme.read_text()
    assert "| evaluate: test PCK@0.2 (GT boxes) | 0.123 |" in text and "old" not in text
    assert text.startswith("intro\n") and text.endswith("rest\n") and "Profile `ci`" in text
