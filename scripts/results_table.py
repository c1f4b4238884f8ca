"""Write the README's results table from the pipeline's own outputs (metrics.json files, dvc.lock's
profile), so that no number in it is typed by hand.

    python -m scripts.results_table [--readme README.md]   # rewrites the block between the markers
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml

START, END = "<!-- results:start -->", "<!-- results:end -->"

ROWS = [  # (report, key, what it is, goal)
    ("sim", "frames_per_second", "sim: frames/s, whole stage (2 workers)", ""),
    ("composite", "chroma_key_iou", "composite: chroma key vs mask IoU, test split", ">= 0.98"),
    ("composite", "images_per_second", "composite: images/s (2 workers)", ""),
    ("train_pose/robot", "train_images_per_second", "train_pose: training img/s, last epoch", ""),
    ("train_pose/robot", "final_val_pck_0.2", "train_pose: val PCK@0.2, last epoch", ""),
    ("evaluate/robot", "pck_0.2", "evaluate: test PCK@0.2 (GT boxes)", "> 0.498 (thesis)"),
    ("evaluate/robot", "pck_0.5", "evaluate: test PCK@0.5", "> 0.798 (thesis)"),
    ("evaluate/robot", "pck_0.8", "evaluate: test PCK@0.8", "0.858 (thesis)"),
    ("evaluate/robot", "px_median", "evaluate: median pixel error", ""),
    ("evaluate/robot", "method.C_bicubic_input_quarter.pck_0.2",
     "evaluate: test PCK@0.2, bicubic + quarter, no flip test", ""),
    ("evaluate/robot", "method.C_bicubic_input_quarter.pck_0.5",
     "evaluate: test PCK@0.5, bicubic + quarter, no flip test", ""),
    ("evaluate/robot", "ref_px_median", "evaluate: median reference length J0-J1 (px)", ""),
    ("evaluate/robot", "ref_bin0.pck_0.2", "evaluate: PCK@0.2, shortest-reference quartile", ""),
    ("evaluate/robot", "ref_bin3.pck_0.2", "evaluate: PCK@0.2, longest-reference quartile", ""),
    ("evaluate/robot", "baseline.untrained.pck_0.5", "baseline: untrained network PCK@0.5", ""),
    ("evaluate/robot", "baseline.mean_pose.pck_0.5", "baseline: mean pose PCK@0.5", ""),
    ("train_pose/person", "train_images_per_second", "train_pose@person: training img/s, last epoch", ""),
    ("evaluate/person", "pck_0.2", "evaluate@person: test PCK@0.2 (GT boxes, torso reference)", ""),
    ("evaluate/person", "pck_0.5", "evaluate@person: test PCK@0.5", ">= 0.90"),
    ("evaluate/person", "pck_0.8", "evaluate@person: test PCK@0.8", ""),
    ("evaluate/person", "oks.AP", "evaluate@person: COCO keypoint AP (OKS, GT boxes)", ">= 0.75"),
    ("evaluate/person", "e2e.pck_0.5", "evaluate@person: end-to-end PCK@0.5 (detector boxes, misses wrong)", ""),
    ("evaluate/person", "e2e.oks.AP", "evaluate@person: end-to-end COCO keypoint AP (detector boxes)", ""),
    ("evaluate/person", "baseline.untrained.pck_0.5", "baseline@person: untrained network PCK@0.5", ""),
    ("evaluate/person", "baseline.mean_pose.oks.AP", "baseline@person: mean pose OKS AP", ""),
    ("train_detector", "train_images_per_second", "train_detector: training img/s, last epoch", ""),
    ("evaluate_detector", "test_views", "evaluate_detector: passes per image (test-time views, fused)", ""),
    ("evaluate_detector", "robot.ap_50", "evaluate_detector: robot AP50 (area under PR, IoU 0.5)", ">= 0.90"),
    ("evaluate_detector", "robot.coco_AP", "evaluate_detector: robot COCO AP@[.5:.95]", "0.724 (thesis AP)"),
    ("evaluate_detector", "robot.f1_0.5", "evaluate_detector: robot F1@0.5", ">= 0.90 (thesis 0.82)"),
    ("evaluate_detector", "robot.miou", "evaluate_detector: robot mIoU (misses = 0)", "0.418 (thesis)"),
    ("evaluate_detector", "robot.groups.simulated.recall", "evaluate_detector: robot recall@0.5, simulated robots", ""),
    ("evaluate_detector", "robot.groups.pasted.recall", "evaluate_detector: robot recall@0.5, pasted (clutter) robots",
     ""),
    ("evaluate_detector", "robot.single_view.ap_50", "evaluate_detector: robot AP50, one view", ""),
    ("evaluate_detector", "robot.single_view.coco_AP", "evaluate_detector: robot COCO AP, one view", ""),
    ("evaluate_detector", "robot.single_view.f1_0.5", "evaluate_detector: robot F1@0.5, one view (its own val cut)",
     ""),
    ("evaluate_detector", "person.ap_50", "evaluate_detector: person AP50", ""),
    ("evaluate_detector", "person.f1_0.5", "evaluate_detector: person F1@0.5", ""),
    ("evaluate/robot", "e2e.found_fraction", "evaluate: robots the detector found (test)", ""),
    ("evaluate/robot", "e2e.pck_0.2", "evaluate: end-to-end PCK@0.2 (detector boxes, misses wrong)", ""),
    ("evaluate/robot", "e2e.pck_0.5", "evaluate: end-to-end PCK@0.5", ""),
    ("calibrate", "gt_1px.frames_50.translation_mm", "calibrate: camera error (mm), ground truth + 1 px, 50 frames",
     "<= 5"),
    ("calibrate", "network.frames_50.translation_mm", "calibrate: camera error (mm), network keypoints, 50 frames",
     "<= 20"),
    ("calibrate", "network.frames_50.rotation_deg", "calibrate: camera error (deg), network keypoints, 50 frames",
     "<= 1"),
    ("calibrate", "gt_1px.frames_50.pair_translation_mm", "calibrate: camera-to-camera error (mm), ground truth + 1 px",
     ""),
    ("track", "robot.gt.cross.kinematic.idf1", "track_bench: crossing robots IDF1, kinematic tracker", ""),
    ("track", "robot.gt.cross.bytetrack.idf1", "track_bench: crossing robots IDF1, ByteTrack", ""),
    ("track", "robot.gt.cross.kinematic.id_switches", "track_bench: crossing robots ID switches, kinematic", ""),
    ("track", "robot.gt.cross.bytetrack.id_switches", "track_bench: crossing robots ID switches, ByteTrack", ""),
    ("track", "net.recovered_fraction", "track_bench: detector misses the tracker's boxes recover", ""),
    ("finetune", "mining.admitted", "finetune: frames mined on the new domain", ""),
    ("finetune", "self_supervision.precision_0.5", "finetune: mined boxes right at IoU 0.5", ""),
    ("finetune", "gain.domain.robot.recall_0.5", "finetune: held-out domain recall@0.5 gain (one pass)", ">= 0.10"),
    ("finetune", "gain.original.robot.ap_50", "finetune: original test AP50 change (one pass)", ">= -0.01"),
]


def table(root: Path) -> str:
    params = yaml.safe_load((root / "params.yaml").read_text())
    lines = [f"Profile `{params['run']['profile']}`, from `reports/*/metrics.json` of the last `dvc repro` "
             "(regenerate: `python -m scripts.results_table`).", "", "| measure | value | goal |", "|---|---|---|"]
    for report, key, what, goal in ROWS:
        path = root / "reports" / report / "metrics.json"
        if not path.is_file():
            continue
        value = json.loads(path.read_text()).get(key)
        if value is not None:
            lines.append(f"| {what} | {value} | {goal} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--readme", type=Path, default=Path("README.md"))
    args = ap.parse_args()
    text = args.readme.read_text()
    if START not in text or END not in text:
        raise SystemExit(f"{args.readme}: markers {START} ... {END} not found")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    args.readme.write_text(f"{head}{START}\n{table(args.readme.parent.resolve())}\n{END}{tail}")
    print(f"updated the results table in {args.readme}")


if __name__ == "__main__":
    main()
