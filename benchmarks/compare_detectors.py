"""Which detector family trains best from scratch on this CPU: each candidate trains on the same
frames for the same wall-clock budget, then all are scored on the same validation frames.
Writes reports/bench/detectors.md; not a test.

    python -m benchmarks.compare_detectors [--data data/composite] [--minutes 6] [--frames 1500]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from benchmarks.report import publish
from pipeline.params import load_params
from ropose.dataset import open_split
from ropose.detect.data import DetectionDataset
from ropose.detect.thresholds import evaluate_boxes
from ropose.detect.train import train_detector

CANDIDATES = {
    "fcos_resnet18": {"family": "fcos_resnet18"},
    "ssdlite_mobilenet_v3": {"family": "ssdlite_mobilenet_v3"},
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/composite"))
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--minutes", type=float, default=6.0, help="training budget per candidate")
    ap.add_argument("--frames", type=int, default=1500, help="training frames (an epoch)")
    ap.add_argument("--out", type=Path, default=Path("reports/bench/detectors.md"))
    args = ap.parse_args()
    params = load_params(args.params)
    base_model, data_cfg, train_cfg = params.detector_configs()
    train = DetectionDataset([open_split(args.data / "train")], data_cfg, base_model.input_size, True, 0)
    val = DetectionDataset([open_split(args.data / "val")], data_cfg, base_model.input_size, False, 0)
    train.keys, train.targets, train.sizes = train.keys[: args.frames], train.targets[: args.frames], \
        train.sizes[: args.frames]
    train.preload(params.cache_bytes)
    val.preload(params.cache_bytes)
    rows = []
    for name, update in CANDIDATES.items():
        cfg = base_model.model_copy(update=update)

        def validate(model, threshold=cfg.score_threshold):  # type: ignore[no-untyped-def]
            return evaluate_boxes(model, val, threshold, train_cfg.device, train_cfg.bf16, 8)

        with tempfile.TemporaryDirectory() as tmp:
            start, epochs, result = time.perf_counter(), 0, None
            while time.perf_counter() - start < args.minutes * 60:
                epochs += 1
                tc = train_cfg.model_copy(update={"epochs": epochs})
                result = train_detector(cfg, tc, train, Path(tmp), resume=True, fingerprint=name, validator=validate)
                e = result.epochs[-1]
                print(f"{name} epoch {e.epoch}: loss {e.train_loss:.3f} robot AP50 {e.val['robot.ap_50']:.3f} "
                      f"({e.images_per_second:.1f} img/s)", flush=True)
            assert result is not None
            e = result.epochs[-1]
            rows.append((name, epochs, e.images_per_second, e.val))
    lines = [f"# Detector candidates: {args.minutes:g} min of training each on {len(train)} frames of "
             f"{args.data}, scored on {len(val)} val frames (`python -m benchmarks.compare_detectors`)\n",
             "| family | epochs | train img/s | robot AP50 | robot F1@0.5 | robot mIoU | person AP50 | person F1@0.5 |",
             "|---|---|---|---|---|---|---|---|"]
    for name, epochs, ips, v in rows:
        lines.append(f"| {name} | {epochs} | {ips:.1f} | {v['robot.ap_50']:.3f} | {v['robot.f1_0.5']:.3f} | "
                     f"{v['robot.miou']:.3f} | {v['person.ap_50']:.3f} | {v['person.f1_0.5']:.3f} |")
    publish(args.out, lines)


if __name__ == "__main__":
    main()
