"""DVC stage `shift`: the look-shift benchmark's test split, the pipeline's test split rendered again with looks
and backgrounds the training data never uses (`shift` over the sim and composite settings) ->
data/shift/{sim,composite}/test, with contact sheets of both splits' first frames side by side."""

from __future__ import annotations

import time
from pathlib import Path

from pipeline.params import load_params
from pipeline.paths import COMPOSITE_DATA, SHIFT_DATA, report_dir
from pipeline.progress import tqdm_progress
from pipeline.stage import write_metrics
from pipeline.tracking import stage_run
from ropose.composite.photos import copy_package_photos
from ropose.composite.runner import composite_dataset
from ropose.dataset import open_split
from ropose.draw import contact_sheet, draw_label
from ropose.io import write_png
from ropose.sim.recorder import generate

STAGE = "shift"
SHEET_FRAMES = 8


def run(params_file: Path, root: Path, out_dir: Path | None = None) -> dict[str, float]:
    params = load_params(params_file)
    out = out_dir or root / SHIFT_DATA
    photos = copy_package_photos(out / "photos")
    sim_cfg, composite_cfg = params.shift_configs(out / "photos")
    report = report_dir(STAGE, root) if out_dir is None else out / "report"
    logged = {"sim": sim_cfg.model_dump(mode="json"), "composite": composite_cfg.model_dump(mode="json"),
              "photos": [p.name for p in photos]}
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile, logged, params_file=params_file) as mlf:
        start = time.perf_counter()
        generate(sim_cfg, out / "sim", progress=tqdm_progress)
        (result,) = composite_dataset(composite_cfg, out / "sim", out / "composite", root=root, progress=tqdm_progress)
        metrics: dict[str, float] = {"seconds": round(time.perf_counter() - start, 2),
                                     "frames": result.rendered + result.reused,
                                     "photos": len(photos)}
        shifted, normal = open_split(result.path), root / COMPOSITE_DATA / "test"
        frames = [f for _, f in zip(range(SHEET_FRAMES), shifted, strict=False)]
        images = [draw_label(f.rgb(), f.label) for f in frames]
        if normal.is_dir():  # the same frames as the training data looks, row under row
            images += [draw_label(f.rgb(), f.label) for _, f in zip(range(SHEET_FRAMES), open_split(normal),
                                                                    strict=False)]
        write_png(report / "sheet.png", contact_sheet(images, SHEET_FRAMES // 2, 320))
        write_metrics(mlf, metrics, report / "metrics.json")
        mlf.log_artifact(str(report / "sheet.png"))
    return metrics
