"""DVC stage `composite`: green-screen sim splits -> training-ready data/composite/<split>/."""

from __future__ import annotations

import time
from pathlib import Path

from pipeline.params import load_params
from pipeline.paths import ADHOC_REPORT, COMPOSITE_DATA, SIM_DATA, report_dir
from pipeline.progress import tqdm_progress
from pipeline.stage import write_metrics
from pipeline.tracking import stage_run
from ropose.composite.runner import chroma_agreement, composite_dataset, sample_frames
from ropose.dataset import open_split
from ropose.draw import contact_sheet, draw_label
from ropose.io import write_png

STAGE = "composite"
AGREEMENT_SPLIT = "test"


def run(params_file: Path, root: Path, in_dir: Path | None = None, out_dir: Path | None = None,
        workers: int | None = None) -> dict[str, float]:
    params = load_params(params_file)
    config = params.composite_config()
    if workers is not None:
        config = config.model_copy(update={"workers": workers})
    source, out = in_dir or root / SIM_DATA, out_dir or root / COMPOSITE_DATA
    # an ad hoc run into another --out must not overwrite the pipeline's DVC-tracked report
    report = report_dir(STAGE, root) if out_dir is None else out / ADHOC_REPORT
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile,
                   {"composite": config.model_dump(mode="json")}, params_file=params_file) as mlf:
        start = time.perf_counter()
        results = composite_dataset(config, source, out, root=root, progress=tqdm_progress)
        seconds = time.perf_counter() - start
        done = sum(r.rendered for r in results)
        metrics: dict[str, float] = {"seconds": round(seconds, 2), "images_composited": done,
                                     "images_per_second": round(done / seconds, 3) if done else 0.0}
        for r in results:
            metrics.update(r.counts())
        agreement_dir = source / AGREEMENT_SPLIT
        if agreement_dir.is_dir() and open_split(agreement_dir).metadata.greenscreened:
            agreement = chroma_agreement(open_split(agreement_dir), config.chroma)
            metrics["chroma_key_iou"] = round(agreement["iou"], 5)
            metrics["chroma_key_worst_frame_iou"] = round(agreement["worst_frame_iou"], 5)
        sheets = report / "sheets"
        for r in results:
            frames = sample_frames(r.path, config.sheet_frames)
            write_png(sheets / f"{r.name}.png", contact_sheet([draw_label(f.rgb(), f.label) for f in frames], 4, 320))
        write_metrics(mlf, metrics, report / "metrics.json")
        mlf.log_artifacts(str(sheets), artifact_path="sheets")
    return metrics
