"""Is the thesis's finetune optimiser (SGD, lr 1e-5, no momentum) right for this detector? The finetune stage's
own mined split and mix, finetuned at each learning rate and momentum of a grid from the same parent, measured
after every epoch on the new domain's held-out sequences and the original test split (one pass, the parent's
cuts). Run after `dvc repro finetune`; writes reports/bench/finetune_lr.md. Not a test.

    python -m benchmarks.finetune_lr [--lrs 1e-5 1e-4 1e-3 1e-2] [--momenta 0 0.9] [--epochs 5]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import torch

from benchmarks.machine import describe
from benchmarks.report import publish
from pipeline.params import load_params
from pipeline.paths import COMPOSITE_DATA, DETECTOR_MODEL, MINED_DATA, MODEL_FILE
from ropose.dataset import open_split
from ropose.detect.data import DetectionDataset
from ropose.finetune.evaluate import detector_report, single_view_cuts
from ropose.finetune.train import MixedDataset, finetune_detector, original_share, parent_config
from stages.finetune import domain_splits

KEYS = ("domain.robot.recall_0.5", "domain.robot.ap_50", "domain.robot.miou", "original.robot.ap_50")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--lrs", type=float, nargs="+", default=[1e-5, 1e-4, 1e-3, 1e-2])
    ap.add_argument("--momenta", type=float, nargs="+", default=[0.0, 0.9])
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--out", type=Path, default=Path("reports/bench/finetune_lr.md"))
    args = ap.parse_args()
    root = Path.cwd()
    params = load_params(args.params)
    ft = params.finetune
    model_cfg, data_cfg, _ = params.detector_configs()
    parent = root / DETECTOR_MODEL / MODEL_FILE
    cfg = parent_config(parent, model_cfg)
    _, held_out = domain_splits(root, ft.domain.mining_sequences)
    seed, device = params.run.seed, params.run.device
    mined = DetectionDataset([open_split(root / MINED_DATA)], data_cfg, cfg.input_size, True, seed)
    original = DetectionDataset([open_split(root / COMPOSITE_DATA / "train")], data_cfg, cfg.input_size, True, seed)
    train_set = MixedDataset([mined, original_share(original, len(mined), ft.original_share, seed)])
    sets = {"domain": DetectionDataset([open_split(s) for s in held_out], data_cfg, cfg.input_size, False, 0),
            "original": DetectionDataset([open_split(root / COMPOSITE_DATA / "test")], data_cfg, cfg.input_size,
                                         False, 0)}
    bf16, batch = ft.train.bf16, ft.train.batch_size
    before = detector_report(parent, sets, device, bf16, batch)
    rows = [["parent", "-", "0", *(f"{before[k]:.4f}" for k in KEYS), "-"]]
    for lr in args.lrs:
        for momentum in args.momenta:
            run_cfg = ft.model_copy(update={"curve_epochs": args.epochs, "train": ft.train.model_copy(update={
                "lr": lr, "momentum": momentum, "epochs": min(ft.train.epochs, args.epochs), "seed": seed,
                "device": device})})
            work = Path(tempfile.mkdtemp(prefix="finetune_lr_"))
            start = time.perf_counter()
            done = finetune_detector(parent, cfg, run_cfg, train_set, work, progress=False)
            seconds = time.perf_counter() - start
            for k, epoch in enumerate(done.epochs, start=1):
                got = detector_report(epoch, sets, device, bf16, batch, single_view_cuts(cfg))
                rows.append([f"{lr:g}", f"{momentum:g}", str(k), *(f"{got[key]:.4f}" for key in KEYS),
                             f"{seconds:.0f}" if k == len(done.epochs) else ""])
            shutil.rmtree(work, ignore_errors=True)
            print(f"lr {lr:g} momentum {momentum:g}: done in {seconds:.0f} s")
    lines = [f"# Finetune learning rate ({describe(torch.device('cpu'))}, profile {params.run.profile})", "",
             f"{len(mined)} mined frames + {len(train_set) - len(mined)} original ones; heads only, SGD, constant lr; "
             "held-out domain and original test at one pass and the parent's cuts.", "",
             "| lr | momentum | epochs | " + " | ".join(KEYS) + " | training s |", "|" + "---|" * (len(KEYS) + 4)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
