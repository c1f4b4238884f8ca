"""Write the results tables from the pipeline's own outputs (metrics.json files, params.yaml's profile), so
that no number in them is typed by hand: the README gets the headline rows, docs/results.md every row.

    python -m scripts.results_table [--readme README.md] [--all docs/results.md]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import NamedTuple

import yaml

from ropose.io import atomic_write_text

START, END = "<!-- results:start -->", "<!-- results:end -->"


class Row(NamedTuple):
    report: str  # a folder under reports/ (its metrics.json) or a .json file there
    key: str
    what: str
    goal: str = ""
    headline: bool = False  # also in the README's short table


ROWS = [
    Row("sim", "frames_per_second", "sim: frames/s, whole stage (2 workers)"),
    Row("composite", "chroma_key_iou", "composite: chroma key vs mask IoU, test split", ">= 0.98", True),
    Row("composite", "images_per_second", "composite: images/s (2 workers)"),
    Row("train_pose/robot", "train_images_per_second", "train_pose: training img/s, last epoch"),
    Row("train_pose/robot", "final_val_pck_0.2", "train_pose: val PCK@0.2, last epoch"),
    Row("evaluate/robot", "pck_0.2", "evaluate: test PCK@0.2 (GT boxes)", "> 0.498 (thesis)", True),
    Row("evaluate/robot", "pck_0.5", "evaluate: test PCK@0.5", "> 0.798 (thesis)", True),
    Row("evaluate/robot", "pck_0.8", "evaluate: test PCK@0.8", "0.858 (thesis)", True),
    Row("evaluate/robot", "px_median", "evaluate: median pixel error"),
    Row("evaluate/robot", "method.C_bicubic_input_quarter.pck_0.2",
        "evaluate: test PCK@0.2, bicubic + quarter, no flip test"),
    Row("evaluate/robot", "method.C_bicubic_input_quarter.pck_0.5",
        "evaluate: test PCK@0.5, bicubic + quarter, no flip test"),
    Row("evaluate/robot", "ref_px_median", "evaluate: median reference length J0-J1 (px)"),
    Row("evaluate/robot", "ref_bin0.pck_0.2", "evaluate: PCK@0.2, shortest-reference quartile"),
    Row("evaluate/robot", "ref_bin3.pck_0.2", "evaluate: PCK@0.2, longest-reference quartile"),
    Row("evaluate/robot", "baseline.untrained.pck_0.5", "baseline: untrained network PCK@0.5"),
    Row("evaluate/robot", "baseline.mean_pose.pck_0.5", "baseline: mean pose PCK@0.5"),
    Row("train_pose/person", "train_images_per_second", "train_pose@person: training img/s, last epoch"),
    Row("evaluate/person", "pck_0.2", "evaluate@person: test PCK@0.2 (GT boxes, torso reference)"),
    Row("evaluate/person", "pck_0.5", "evaluate@person: test PCK@0.5", ">= 0.90", True),
    Row("evaluate/person", "pck_0.8", "evaluate@person: test PCK@0.8"),
    Row("evaluate/person", "oks.AP", "evaluate@person: COCO keypoint AP (OKS, GT boxes)", ">= 0.75", True),
    Row("evaluate/person", "e2e.pck_0.5", "evaluate@person: end-to-end PCK@0.5 (detector boxes, misses wrong)"),
    Row("evaluate/person", "e2e.oks.AP", "evaluate@person: end-to-end COCO keypoint AP (detector boxes)"),
    Row("evaluate/person", "baseline.untrained.pck_0.5", "baseline@person: untrained network PCK@0.5"),
    Row("evaluate/person", "baseline.mean_pose.oks.AP", "baseline@person: mean pose OKS AP"),
    Row("train_detector", "train_images_per_second", "train_detector: training img/s, last epoch"),
    Row("evaluate_detector", "test_views", "evaluate_detector: passes per image (test-time views, fused)"),
    Row("evaluate_detector", "robot.ap_50", "evaluate_detector: robot AP50 (area under PR, IoU 0.5)", ">= 0.90", True),
    Row("evaluate_detector", "robot.coco_AP", "evaluate_detector: robot COCO AP@[.5:.95]", "0.724 (thesis AP)"),
    Row("evaluate_detector", "robot.f1_0.5", "evaluate_detector: robot F1@0.5", ">= 0.90 (thesis 0.82)", True),
    Row("evaluate_detector", "robot.miou", "evaluate_detector: robot mIoU (misses = 0)", "0.418 (thesis)"),
    Row("evaluate_detector", "robot.groups.simulated.recall", "evaluate_detector: robot recall@0.5, simulated robots"),
    Row("evaluate_detector", "robot.groups.pasted.recall",
        "evaluate_detector: robot recall@0.5, pasted (clutter) robots"),
    Row("evaluate_detector", "robot.single_view.ap_50", "evaluate_detector: robot AP50, one view"),
    Row("evaluate_detector", "robot.single_view.coco_AP", "evaluate_detector: robot COCO AP, one view"),
    Row("evaluate_detector", "robot.single_view.f1_0.5",
        "evaluate_detector: robot F1@0.5, one view (its own val cut)"),
    Row("evaluate_detector", "person.ap_50", "evaluate_detector: person AP50", "", True),
    Row("evaluate_detector", "person.f1_0.5", "evaluate_detector: person F1@0.5"),
    Row("evaluate/robot", "e2e.found_fraction", "evaluate: robots the detector found (test)"),
    Row("evaluate/robot", "e2e.pck_0.2", "evaluate: end-to-end PCK@0.2 (detector boxes, misses wrong)"),
    Row("evaluate/robot", "e2e.pck_0.5", "evaluate: end-to-end PCK@0.5", "", True),
    Row("calibrate", "gt_1px.frames_50.translation_mm",
        "calibrate: camera centre error (mm; the goals are base-in-camera's), ground truth + 1 px, 50 frames"),
    Row("calibrate", "gt_1px.frames_50.base_translation_mm",
        "calibrate: base-in-camera error (mm), ground truth + 1 px, 50 frames", "<= 5"),
    Row("calibrate", "network.frames_50.translation_mm",
        "calibrate: camera centre error (mm; the goals are base-in-camera's), network keypoints, 50 frames", "",
        True),
    Row("calibrate", "network.frames_50.base_translation_mm",
        "calibrate: base-in-camera error (mm), network keypoints, 50 frames", "<= 20", True),
    Row("calibrate", "network.frames_50.rotation_deg",
        "calibrate: camera error (deg), network keypoints, 50 frames", "<= 1", True),
    Row("calibrate", "tag.frames_50.base_translation_mm",
        "calibrate: base-in-camera error (mm), AprilTag on the flange, same frames (network: within 1.5x)"),
    Row("calibrate", "gt_1px.frames_50.pair_translation_mm",
        "calibrate: camera-to-camera error (mm), ground truth + 1 px"),
    Row("track", "robot.gt.cross.kinematic.idf1", "track_bench: crossing robots IDF1, kinematic tracker", "", True),
    Row("track", "robot.gt.cross.bytetrack.idf1", "track_bench: crossing robots IDF1, ByteTrack", "", True),
    Row("track", "robot.gt.cross.kinematic.id_switches", "track_bench: crossing robots ID switches, kinematic"),
    Row("track", "robot.gt.cross.bytetrack.id_switches", "track_bench: crossing robots ID switches, ByteTrack"),
    Row("track", "net.recovered_fraction", "track_bench: detector misses the tracker's boxes recover", ">= 0.90",
        True),
    Row("track", "net.tracker_box_precision", "track_bench: the tracker's added robot boxes that lie on a robot",
        "", True),
    Row("track", "robot.net.cross.application.mota", "track_bench: crossing robots MOTA, the application's tracks"),
    Row("finetune", "mining.admitted", "finetune: frames mined on the new domain"),
    Row("finetune", "self_supervision.precision_0.5", "finetune: mined boxes right at IoU 0.5"),
    Row("finetune", "gain.domain.robot.recall_0.5", "finetune: held-out domain recall@0.5 gain (one pass)",
        ">= 0.10", True),
    Row("finetune", "gain.original.robot.ap_50", "finetune: original test AP50 change (one pass)", ">= -0.01", True),
    Row("shift/gap.json", "pose_robot.pck_0.5.gap", "shift: robot PCK@0.5, test minus look-shift split", "<= 0.05",
        True),
    Row("shift/gap.json", "detector.robot.ap_50.gap", "shift: robot AP50, test minus look-shift split", "<= 0.05",
        True),
]


def values(root: Path, rows: list[Row]) -> list[tuple[Row, object]]:
    """The rows whose metrics file and key exist, with their values (a stage not run yet has no rows)."""
    found = []
    for row in rows:
        path = root / "reports" / row.report
        path = path if path.suffix == ".json" else path / "metrics.json"
        if path.is_file():
            value = json.loads(path.read_text()).get(row.key)
            if value is not None:
                found.append((row, value))
    return found


def table(root: Path, headline: bool) -> str:
    profile = yaml.safe_load((root / "params.yaml").read_text())["run"]["profile"]
    rows = [r for r in ROWS if r.headline or not headline]
    lines = [f"Profile `{profile}`, from `reports/` of the last `dvc repro` "
             "(regenerate: `python -m scripts.results_table`).", "", "| measure | value | goal |", "|---|---|---|"]
    lines += [f"| {row.what} | {value} | {row.goal} |" for row, value in values(root, rows)]
    return "\n".join(lines)


def full_page(root: Path) -> str:
    return ("# Results: every measure\n\n<!-- generated by `python -m scripts.results_table`; do not edit -->\n\n"
            f"{table(root, headline=False)}\n\nWhat each row measures: [stages/](stages/README.md); the README "
            "keeps the headline rows.\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--readme", type=Path, default=Path("README.md"))
    ap.add_argument("--all", type=Path, default=None, help="the page of every row (default: docs/results.md)")
    args = ap.parse_args()
    root = args.readme.parent.resolve()
    text = args.readme.read_text()
    if START not in text or END not in text:
        raise SystemExit(f"{args.readme}: markers {START} ... {END} not found")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    full = args.all or root / "docs" / "results.md"
    full.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(full, full_page(root))
    atomic_write_text(args.readme, f"{head}{START}\n{table(root, headline=True)}\n{END}{tail}")
    print(f"updated the results table in {args.readme} and every row in {full}")


if __name__ == "__main__":
    main()
