"""DVC stage `sim`: simulated UR10 frames on a green screen -> data/sim/<split>/."""

from __future__ import annotations

import time
from pathlib import Path

from pipeline.params import load_params
from pipeline.paths import ADHOC_REPORT, SIM_DATA, report_dir
from pipeline.progress import tqdm_progress
from pipeline.stage import write_metrics
from pipeline.tracking import stage_run
from ropose.sim.recorder import generate

STAGE = "sim"


def run(params_file: Path, root: Path, out_dir: Path | None = None, workers: int | None = None) -> dict[str, float]:
    params = load_params(params_file)
    config = params.sim_config()
    if workers is not None:
        config = config.model_copy(update={"workers": workers})
    out = out_dir or root / SIM_DATA
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile, {"sim": config.model_dump()},
                   params_file=params_file) as mlf:
        start = time.perf_counter()
        results = generate(config, out, progress=tqdm_progress)
        seconds = time.perf_counter() - start
        rendered = sum(r.rendered for r in results)
        metrics: dict[str, float] = {"seconds": round(seconds, 2), "frames_rendered": rendered,
                                     "frames_per_second": round(rendered / seconds, 3) if rendered else 0.0}
        for r in results:
            metrics.update(r.counts())
        # an ad hoc run into another --out must not overwrite the pipeline's DVC-tracked report
        report = report_dir(STAGE, root) if out_dir is None else out / ADHOC_REPORT
        write_metrics(mlf, metrics, report / "metrics.json")
        mlf.set_tag("renderer", _renderer(out, [r.name for r in results]))
    return metrics


def _renderer(out: Path, splits: list[str]) -> str:
    from ropose.dataset import open_split

    return open_split(out / splits[0]).metadata.renderer or "unknown" if splits else "none"
