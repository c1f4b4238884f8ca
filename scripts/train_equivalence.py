"""Proof that a refactor of the training code kept its behaviour: train the pose network and the detector for
two epochs on a small sim split with the code on PYTHONPATH, save the weights and every epoch's losses and
validation metrics; `compare` then says whether two such runs are tensor-for-tensor identical.

    PYTHONPATH=/path/to/old/checkout python -m scripts.train_equivalence train OUT_OLD DATA
    PYTHONPATH=. python -m scripts.train_equivalence train OUT_NEW DATA
    python -m scripts.train_equivalence compare OUT_OLD OUT_NEW

It speaks both the API before the shared loop (commit 011ef1f) and after it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import torch

POSE_SIZE, DETECT_SIZE = (64, 64), (96, 128)


def train(out: Path, data: Path) -> None:
    import ropose.detect.train as dt
    import ropose.pose.train as pt
    from ropose.dataset import open_split
    from ropose.detect.config import DetectDataConfig, DetectorConfig
    from ropose.detect.data import DetectionDataset
    from ropose.pose.config import PoseDataConfig, PoseModelConfig
    from ropose.pose.data import PoseDataset
    from ropose.skeleton import ARM_7

    new = hasattr(pt, "PoseTrainConfig")
    model = PoseModelConfig(input_size=POSE_SIZE, skips=True, deconv_channels=64)
    data_cfg = PoseDataConfig(input_size=POSE_SIZE)
    train_set = PoseDataset([open_split(data)], data_cfg, ARM_7, train=True, seed=0)
    val_set = PoseDataset([open_split(data)], data_cfg, ARM_7, train=False, seed=0)
    config = pt.PoseTrainConfig if new else pt.TrainConfig  # type: ignore[attr-defined]
    cfg = config(epochs=2, batch_size=4, workers=2, lr=2e-3, lr_decay=0.1, foreground_weight=5.0)
    pose = pt.train_pose(model, cfg, train_set, val_set, out / "pose")
    det_model = DetectorConfig(input_size=DETECT_SIZE, score_threshold=0.05, fpn_channels=64)
    det_train = DetectionDataset([open_split(data)], DetectDataConfig(), DETECT_SIZE, True, 0)
    det_val = DetectionDataset([open_split(data)], DetectDataConfig(), DETECT_SIZE, False, 0)
    det_cfg = dt.DetectTrainConfig(epochs=2, batch_size=4, workers=2, warmup_steps=3)
    if new:
        det = dt.train_detector(det_model, det_cfg, det_train, out / "det", det_val)
    else:
        from ropose.detect.thresholds import evaluate_boxes

        def validate(m: torch.nn.Module) -> dict[str, float]:
            return evaluate_boxes(m, det_val, det_model.score_threshold, "auto", True, 4)

        det = dt.train_detector(det_model, det_cfg, det_train, out / "det", validate, "robot.ap_50")  # type: ignore[arg-type]
    result: dict[str, Any] = {
        "pose_val": [e.val if new else {"loss": e.val_loss, **e.val_pck} for e in pose.epochs],  # type: ignore[attr-defined]
        "pose_loss": [e.train_loss for e in pose.epochs], "pose_best": pose.best_epoch,
        "det_val": [e.val for e in det.epochs], "det_loss": [(e.train_loss, e.losses, e.lr) for e in det.epochs],
        "det_best": det.best_epoch}
    weights = {f"{net}/{f}": torch.load(out / net / f, weights_only=True)["model"]
               for net in ("pose", "det") for f in ("best.pt", "last.pt")}
    torch.save(weights, out / "weights.pt")
    (out / "result.json").write_text(json.dumps(result, indent=1, sort_keys=True))


def compare(a: Path, b: Path) -> bool:
    wa, wb = torch.load(a / "weights.pt", weights_only=True), torch.load(b / "weights.pt", weights_only=True)
    same = True
    for key in wa:
        ok = wa[key].keys() == wb[key].keys() and all(torch.equal(wa[key][n], wb[key][n]) for n in wa[key])
        print(f"{key}: {len(wa[key])} tensors {'identical' if ok else 'DIFFER'}")
        same &= ok
    ra, rb = json.loads((a / "result.json").read_text()), json.loads((b / "result.json").read_text())
    for key in ra:
        print(f"{key}: {'identical' if ra[key] == rb[key] else 'DIFFER'}")
        same &= ra[key] == rb[key]
    return same


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=("train", "compare"))
    ap.add_argument("first", type=Path)
    ap.add_argument("second", type=Path)
    args = ap.parse_args()
    if args.command == "train":
        train(args.first, args.second)
    else:
        raise SystemExit(0 if compare(args.first, args.second) else 1)


if __name__ == "__main__":
    main()
