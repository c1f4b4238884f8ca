"""DVC stage `domain`: the finetune's new domain, sequences rendered and composited with `finetune.domain`'s
settings over the pipeline's -> data/domain/{sim,composite}/seq_*."""

from __future__ import annotations

import time
from pathlib import Path

from pipeline.params import load_params
from pipeline.paths import DOMAIN_DATA, report_dir
from pipeline.progress import tqdm_progress
from pipeline.stage import write_metrics
from pipeline.tracking import stage_run
from ropose.composite.runner import composite_dataset, sample_frames
from ropose.draw import contact_sheet, draw_label
from ropose.io import write_png
from ropose.sim.recorder import generate

STAGE = "domain"


def run(params_file: Path, root: Path, out_dir: Path | None = None) -> dict[str, float]:
    params = load_params(params_file)
    sim_cfg, composite_cfg = params.domain_configs()
    out = out_dir or root / DOMAIN_DATA
    report = report_dir(STAGE, root) if out_dir is None else out / "report"
    logged = {"sim": sim_cfg.model_dump(mode="json"), "composite": composite_cfg.model_dump(mode="json"),
              "mining_sequences": params.finetune.domain.mining_sequences}
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile, logged, params_file=params_file) as mlf:
        start = time.perf_counter()
        rendered = generate(sim_cfg, out / "sim", progress=tqdm_progress)
        composited = composite_dataset(composite_cfg, out / "sim", out / "composite", root=root,
                                       progress=tqdm_progress)
        metrics: dict[str, float] = {"seconds": round(time.perf_counter() - start, 2),
                                     "frames": sum(r.rendered for r in composited),
                                     "sequences": len(composited)}
        for r in rendered:
            metrics.update({f"sim.{k}": v for k, v in r.counts().items()})
        for r in composited:
            frames = sample_frames(r.path, 8)
            write_png(report / "sheets" / f"{r.name}.png",
                      contact_sheet([draw_label(f.rgb(), f.label) for f in frames], 4, 320))
        write_metrics(mlf, metrics, report / "metrics.json")
        mlf.log_artifacts(str(report / "sheets"), artifact_path="sheets")
    return metrics
