"""int8 after a calibration the stream then leaves: what the int8 check reads (`ExportedNet.int8_error`, the
`app.int8_drift` scale: a fraction of the box) and what the drift does to the decoded boxes and keypoints.

The detector and the robot pose network are each calibrated on the first ``--calibration`` frames of a
sequence, once as they are and once at ``--dim`` of their brightness (a dark start), then run in int8 and in
fp32 on the frames after; the pose network on the labelled robots' boxes, so that both starts pose the same
crops. Writes reports/bench/int8_drift.md (or --out); not a test.

    python -m benchmarks.int8_drift [--data data/composite/seq_0] [--detector models/detector/model.pt]
        [--pose models/pose_robot/model.pt] [--calibration 16] [--dim 0.25] [--out F]
"""

from __future__ import annotations

import argparse
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment

from benchmarks.machine import describe
from benchmarks.report import publish
from pipeline.params import load_params
from ropose.dataset import open_split
from ropose.detect.predict import Detector
from ropose.exported import CACHE_ENV, ExportedNet, exported_nets
from ropose.metrics.boxes import iou_matrix
from ropose.pose.predict import PoseEstimator
from ropose.quantize import CheckedSession, to_int8
from ropose.runtime import configure_threads

Decoded = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (image, label boxes) -> boxes or keypoints


def frames(data: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each frame's image and its robots' labelled boxes."""
    out = []
    for frame in open_split(data):
        boxes = [i.box for i in frame.label.instances_of("robot") if i.box is not None]
        out.append((frame.rgb(), np.array([[b.x0, b.y0, b.x1, b.y1] for b in boxes], np.float32).reshape(-1, 4)))
    return out


def box_ious(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The IoU of each of ``b``'s boxes with its one-to-one match in ``a`` (0 where none is left)."""
    if not len(b):
        return np.zeros(0)
    if not len(a):
        return np.zeros(len(b))
    iou = iou_matrix(b, a)
    rows, cols = linear_sum_assignment(-iou)
    out = np.zeros(len(b))
    out[rows] = iou[rows, cols]
    return out


def keypoint_px(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per joint found in both, the distance in pixels."""
    d = np.hypot(*(a[..., :2] - b[..., :2]).reshape(-1, 2).T)
    return d[np.isfinite(d)]


def measure(net: ExportedNet, decoded: Decoded, calibration: list[tuple[np.ndarray, np.ndarray]],
            later: list[tuple[np.ndarray, np.ndarray]], tolerance: float, kind: str) -> dict[str, float]:
    """Calibrate ``net`` on ``calibration``, then on ``later`` read its check on every input and compare what
    ``decoded`` makes of its int8 and fp32 outputs."""
    net.run_fp32()
    net.calibration = []
    net.record(len(calibration))
    for image, boxes in calibration:
        decoded(image, boxes)
    to_int8(net, check_every=1, tolerance=tolerance)
    checked = net.session
    assert isinstance(checked, CheckedSession)
    flagged, errors = None, []
    for i, (image, boxes) in enumerate(later):
        int8 = decoded(image, boxes)
        flagged = i + 1 if flagged is None and checked.drifted else flagged
        net.session = net.fp32
        fp32 = decoded(image, boxes)
        net.session = checked
        errors.append(box_ious(int8, fp32) if kind == "boxes" else keypoint_px(int8, fp32))
    joined = np.concatenate(errors) if errors else np.zeros(0)
    return {"limit": checked.tolerance, "median": float(np.median(checked.errors)), "max": max(checked.errors),
            "min": min(checked.errors), "flagged": flagged or 0,
            "decoded": float(np.median(joined)) if len(joined) else float("nan"),
            "decoded_worst": float(np.percentile(joined, 5 if kind == "boxes" else 95)) if len(joined)
            else float("nan")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--data", type=Path, default=Path("data/composite/seq_0"))
    ap.add_argument("--detector", type=Path, default=Path("models/detector/model.pt"))
    ap.add_argument("--pose", type=Path, default=Path("models/pose_robot/model.pt"))
    ap.add_argument("--unrelated", type=Path, default=Path("data/composite/val"),
                    help="a split of unrelated frames, calibrated on and checked on the same way")
    ap.add_argument("--calibration", type=int, default=16, help="frames the networks calibrate on")
    ap.add_argument("--dim", type=float, default=0.25, help="the dark start's brightness")
    ap.add_argument("--out", type=Path, default=Path("reports/bench/int8_drift.md"))
    args = ap.parse_args()
    params = load_params(args.params)
    configure_threads(params.run.threads)
    tolerance = params.app.int8_drift
    seq = frames(args.data)
    first, later = seq[: args.calibration], seq[args.calibration :]
    if not later:
        raise SystemExit(f"{args.data}: {len(seq)} frames leave none after the {args.calibration} calibration ones")
    dark = [((image * args.dim).astype(np.uint8), boxes) for image, boxes in first]
    unrelated = frames(args.unrelated)
    starts = [("as they are", first, later), (f"at {args.dim:g} brightness", dark, later),
              (f"`{args.unrelated.name}`'s", unrelated[: args.calibration], unrelated[args.calibration :])]
    with tempfile.TemporaryDirectory() as cache:
        os.environ[CACHE_ENV] = cache  # a fresh export and int8 cache: nothing of another run
        detector = Detector.load(args.detector, "cpu", bf16=False, single_view=True, runtime="onnx")
        pose = PoseEstimator.load(args.pose, "cpu", bf16=False, runtime="onnx")
        nets: list[tuple[str, ExportedNet, Decoded, str]] = [
            ("detector", exported_nets(detector.model)[0], lambda im, _: detector.predict([im])[0].boxes, "boxes"),
            ("robot pose", exported_nets(pose.model)[0], lambda im, b: pose.keypoints([im], [b])[0], "keypoints")]
        rows = [(name, start, measure(net, decoded, calib, after, tolerance, kind))
                for name, net, decoded, kind in nets for start, calib, after in starts]
    lines = [f"# int8 against fp32 after a calibration the stream leaves ({describe(torch.device('cpu'))})", "",
             f"Profile `{params.run.profile}`'s `{args.detector}` and `{args.pose}`, calibrated on the first "
             f"{args.calibration} frames of "
             f"`{args.data}` (as they are, and dimmed: a dark start), then run in int8 and fp32 on its "
             f"{len(later)} frames after. The check (a fraction of the box; "
             "`docs/app.md`) read on every input, against its limit: `app.int8_drift` or twice the network's "
             "int8 error on its own calibration inputs, whichever is more; `flagged at`: the input after "
             "calibration at which two checks in a row were over the limit (0: never). The last rows calibrate "
             f"on the first {args.calibration} frames of `{args.unrelated}` and check its frames after: unrelated "
             "scenes, no stream, the hardest case for a check that must not fire. Decoded: the detector's boxes "
             "matched one-to-one to fp32's "
             "(IoU: the median and the worst 5 %'s best), the pose network's keypoints on the labelled boxes (px "
             "from fp32's: the median and the 95th percentile).", "",
             "| network | calibrated on frames | limit | check after: median | min | max "
             "| flagged at | decoded: median | worst 5 % |", "|---|---|---|---|---|---|---|---|---|"]
    for name, start, r in rows:
        unit = "IoU" if name == "detector" else "px"
        lines.append(f"| {name} | {start} | {r['limit']:.4f} | {r['median']:.4f} | {r['min']:.4f} | "
                     f"{r['max']:.4f} | {r['flagged']} | {r['decoded']:.3f} {unit} | {r['decoded_worst']:.3f} {unit} |")
    publish(args.out, lines)


if __name__ == "__main__":
    main()
