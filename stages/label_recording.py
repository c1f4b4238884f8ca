"""`ropose label-recording SOURCE`: a recording of a real robot (images or a video) plus its controller's joint
log, a camera's intrinsics and its calibration -> a labelled dataset split, with a contact sheet to check the
labels by eye (not a DVC stage: a tool for the user's own data; the library: ropose/calib/recording.py)."""

from __future__ import annotations

from pathlib import Path

from ropose.app.source import open_source
from ropose.calib.config import CameraCalibration, LabelConfig
from ropose.calib.recording import (
    LabelSummary,
    RecordingLabeller,
    check_calibration,
    label_recording,
    read_intrinsics,
    read_joint_log,
)
from ropose.composite.runner import sample_frames
from ropose.draw import contact_sheet, draw_label
from ropose.io import atomic_write_json, read_model, write_png

SHEET = "label_sheet.png"  # beside the split's metadata: what a person checks
SUMMARY = "label_summary.json"


def run(source: str, joints: Path, intrinsics: Path, calibration: Path, out: Path, cfg: LabelConfig,
        start: float = 0.0, fps: float | None = None, progress: bool = True, allow_flagged: bool = False
        ) -> LabelSummary:
    k = read_intrinsics(intrinsics)
    cal = read_model(calibration, CameraCalibration)
    check_calibration(cal, calibration, k, intrinsics, allow_flagged)
    camera_from_base = cal.matrix(calibration)
    stream = open_source(source)
    labeller = RecordingLabeller(k, camera_from_base, cfg)
    try:
        log = read_joint_log(joints, labeller.dof)
        summary = label_recording(stream, log, labeller, out, start, fps or stream.fps, intrinsics, progress)
    finally:
        labeller.close()
    atomic_write_json(out / SUMMARY, summary.as_metrics())
    if summary.labelled:
        picks = sample_frames(out, 16)
        write_png(out / SHEET, contact_sheet([draw_label(f.rgb(), f.label) for f in picks], 4, 320))
    return summary
