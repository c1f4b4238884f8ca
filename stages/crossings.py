"""DVC stage `crossings`: data/tracks/cross_k, sequences where a second arm crosses the first (the tracker's
test: ropose/composite/crossing.py), from the composited and the green-screen seq_* splits."""

from __future__ import annotations

import time
from pathlib import Path

from pipeline.params import load_params
from pipeline.paths import COMPOSITE_DATA, SIM_DATA, TRACK_DATA, report_dir
from pipeline.stage import write_metrics
from pipeline.tracking import stage_run
from ropose.composite.crossing import pairs, write_crossing
from ropose.composite.runner import sample_frames
from ropose.dataset import open_split
from ropose.draw import contact_sheet, draw_label
from ropose.errors import DataError
from ropose.io import write_png
from ropose.lock import folder_lock
from ropose.structures import Category

STAGE = "crossings"


def run(params_file: Path, root: Path, out_dir: Path | None = None) -> dict[str, float]:
    params = load_params(params_file)
    cfg = params.crossings.model_copy(update={"seed": params.run.seed})
    composited = [open_split(p) for p in sorted((root / COMPOSITE_DATA).glob("seq_*"))]
    greenscreen = {p.name: open_split(p) for p in sorted((root / SIM_DATA).glob("seq_*"))}
    if cfg.sequences and not composited:
        raise DataError(root / COMPOSITE_DATA, "no seq_* splits to add a crossing arm to (sim.sequences.count)")
    out = out_dir or root / TRACK_DATA
    report = report_dir(STAGE, root) if out_dir is None else out / "report"
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile,
                   {"crossings": cfg.model_dump(mode="json")}, params_file=params_file) as mlf, \
            folder_lock(out, STAGE):
        start = time.perf_counter()
        frames = 0
        metrics: dict[str, float] = {}
        for k, pair in enumerate(pairs(composited, greenscreen, cfg.sequences)):
            split = out / f"cross_{k}"
            frames += write_crossing(pair, split, cfg, k)
            reader = open_split(split)
            picks = sample_frames(split, 8)
            write_png(report / "sheets" / f"cross_{k}.png", contact_sheet([draw_label(f.rgb(), f.label) for f in picks],
                                                                          4, 320))
            two = sum(1 for f in reader if len(f.label.instances_of(Category.ROBOT)) >= 2)
            metrics[f"cross_{k}.frames"] = len(reader)
            metrics[f"cross_{k}.frames_with_two_robots"] = two
        metrics |= {"frames": frames, "seconds": round(time.perf_counter() - start, 2)}
        write_metrics(mlf, metrics, report / "metrics.json")
    return metrics
