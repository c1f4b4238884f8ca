"""DVC stage `shift_gap`: how much the look shift costs, from the reports `evaluate-detector` and `evaluate` wrote
on the shift split (reports/shift/{detector,pose_robot}) and on the normal test split -> reports/shift/gap.json."""

from __future__ import annotations

from pathlib import Path

from pipeline.paths import report_dir
from pipeline.stage import write_headline
from ropose.errors import DataError
from ropose.io import atomic_write_json, read_json

STAGE = "shift"
# (name in gap.json, which report pair, the key in both)
GAP_KEYS = (("detector.robot.ap_50", "detector", "robot.ap_50"),
            ("detector.robot.single_view.ap_50", "detector", "robot.single_view.ap_50"),
            ("detector.person.ap_50", "detector", "person.ap_50"),
            ("pose_robot.pck_0.2", "pose_robot", "pck_0.2"),
            ("pose_robot.pck_0.5", "pose_robot", "pck_0.5"),
            ("pose_robot.e2e.pck_0.5", "pose_robot", "e2e.pck_0.5"))
# per report pair: the normal test split's report folder (stage, item) and the command that writes the shifted one
NORMAL = {"detector": ("evaluate_detector", None), "pose_robot": ("evaluate", "robot")}
SHIFTED = {"detector": "evaluate-detector", "pose_robot": "evaluate"}


def _metrics(path: Path, command: str) -> dict[str, float]:
    if not path.is_file():
        raise DataError(path, f"missing: run `ropose {command}` (dvc repro writes it)")
    return read_json(path)


def gap(shifted: dict[str, dict[str, float]], normal: dict[str, dict[str, float]]) -> dict[str, float]:
    """Per figure: the normal test split's, the shift split's, and their difference (normal - shift)."""
    out: dict[str, float] = {}
    for name, pair, key in GAP_KEYS:
        a, b = normal[pair].get(key), shifted[pair].get(key)
        if a is not None and b is not None:  # a figure undefined on either split (null) has no gap
            out |= {f"{name}.test": a, f"{name}.shift": b, f"{name}.gap": round(a - b, 5)}
    return out


def run(root: Path) -> dict[str, float]:
    report = report_dir(STAGE, root)
    shifted = {pair: _metrics(report / pair / "metrics.json", f"{command} --data data/shift/composite/test --out "
                              f"reports/shift/{pair}") for pair, command in SHIFTED.items()}
    normal = {pair: _metrics(report_dir(stage, root, item) / "metrics.json", stage.replace("_", "-"))
              for pair, (stage, item) in NORMAL.items()}
    figures = gap(shifted, normal)
    atomic_write_json(report / "gap.json", figures)
    write_headline(report / "headline.json", figures, tuple(f"{n}.gap" for n, _, _ in GAP_KEYS))
    return figures
