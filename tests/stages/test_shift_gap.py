"""The look-shift gap: the shift split's figures against the test split's, from the reports both wrote."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ropose.errors import DataError
from stages import shift_gap


def _write(path: Path, metrics: dict[str, float]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(metrics))


def test_the_gap_is_test_minus_shift_and_a_missing_report_is_named(tmp_path: Path) -> None:
    _write(tmp_path / "reports/evaluate_detector/metrics.json", {"robot.ap_50": 0.9, "person.ap_50": 0.8})
    _write(tmp_path / "reports/evaluate/robot/metrics.json", {"pck_0.5": 0.85})
    _write(tmp_path / "reports/shift/detector/metrics.json", {"robot.ap_50": 0.6})
    with pytest.raises(DataError, match=r"pose_robot/metrics\.json.*ropose evaluate --data"):
        shift_gap.run(tmp_path)
    _write(tmp_path / "reports/shift/pose_robot/metrics.json", {"pck_0.5": 0.8})
    figures = shift_gap.run(tmp_path)
    assert figures["detector.robot.ap_50.gap"] == 0.3 and figures["pose_robot.pck_0.5.gap"] == 0.05
    assert "detector.person.ap_50.gap" not in figures  # only where both splits have the figure
    headline = json.loads((tmp_path / "reports/shift/headline.json").read_text())
    assert headline == {"detector.robot.ap_50.gap": 0.3, "pose_robot.pck_0.5.gap": 0.05}
