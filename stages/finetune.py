"""DVC stage `finetune`: mine the new domain's first sequences with the detector, tracker and pose network,
finetune the detector's heads on what was mined, and measure before and after on the domain's held-out
sequences and the original test split -> data/finetune/mined, models/detector_finetuned, reports/finetune."""

from __future__ import annotations

import shutil
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from pipeline.params import Params, load_params
from pipeline.paths import (
    CHECKPOINTS,
    COMPOSITE_DATA,
    DETECTOR_MODEL,
    DETECTOR_REGISTERED,
    DOMAIN_DATA,
    FINETUNED_MODEL,
    MINED_DATA,
    MODEL_FILE,
    PERSON_MODEL,
    POSE_MODEL,
    report_dir,
)
from pipeline.stage import log_epoch, write_headline, write_metrics
from pipeline.tracking import log_registered_model, stage_run
from ropose.app.source import SourceFrame, open_source
from ropose.app.stream import Models, StreamApp, load_pose_network
from ropose.dataset import open_split
from ropose.detect.data import DetectionDataset
from ropose.detect.model import load_detector
from ropose.detect.thresholds import export_detector
from ropose.errors import DataError
from ropose.evaluate.tables import rows_table
from ropose.finetune.evaluate import detector_report, single_view_cuts
from ropose.finetune.mine import Audit, MinedFrame, MiningCounts, Referee, audit, mine_stream
from ropose.finetune.plots import curve_plot, mined_sheet
from ropose.finetune.samples import write_mined
from ropose.finetune.train import MixedDataset, finetune_detector, original_share, parent_config
from ropose.fingerprint import combine, file_hash
from ropose.instances import Instances
from ropose.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from ropose.lock import folder_lock
from ropose.structures import FrameLabel

STAGE = "finetune"
HEADLINE = ("mining.admitted", "self_supervision.precision_0.5", "self_supervision.labels_precision_0.5",
            "before.domain.robot.recall_0.5", "after.domain.robot.recall_0.5", "gain.domain.robot.recall_0.5",
            "gain.original.robot.ap_50")
TABLE_KEYS = ("ap_50", "coco_AP", "f1_0.2", "f1_0.5", "f1_0.8", "recall_0.5", "miou")


def domain_splits(root: Path, mining: int) -> tuple[list[Path], list[Path]]:
    """(mined, held out) seq_* splits of the new domain's composited data."""
    folder = root / DOMAIN_DATA / "composite"
    splits = sorted(folder.glob("seq_*"), key=lambda p: int(p.name.split("_")[1]))
    if not splits:
        raise DataError(folder, "no seq_* splits to mine (run `ropose domain`; finetune.domain.sim.sequences)")
    if len(splits) <= mining:
        raise DataError(folder, f"{len(splits)} sequences, but finetune.domain.mining_sequences is {mining}: "
                        "no held-out part is left", field="finetune.domain.mining_sequences")
    return splits[:mining], splits[mining:]


def mine(params: Params, models: Models, splits: list[Path], referee: Referee | None = None
         ) -> tuple[list[MinedFrame], MiningCounts, Audit]:
    """Every mining split streamed through the application (a fresh tracker each), the admitted frames named
    by split and camera; and, where the splits are labelled (simulated), how right the mined boxes are."""
    cfg = params.app.model_copy(update={"tracking": True, "tracking_first": False})
    counts, mined = MiningCounts(), []
    truth: dict[tuple[str, str], Instances] = {}
    for split in splits:
        def frames(split: Path = split) -> Iterator[SourceFrame]:
            for f in open_source(split):
                if f.label is not None:
                    truth[(f"{split.name}/{f.stream}", f.name)] = _truth(f.label)
                yield f

        found = mine_stream(StreamApp(models, cfg, params.track), frames(), params.finetune.mining, counts, referee)
        mined += [replace(f, stream=f"{split.name}/{f.stream}") for f in found]
        print(f"mined {split.name}: {len(found)} frames admitted ({counts.admitted} of {counts.frames} so far)")
    return mined, counts, audit(mined, truth)


def _truth(label: FrameLabel) -> Instances:
    return Instances.from_labels([i for i in label.instances if i.box is not None])


def _dotless(metrics: dict[str, float]) -> dict[str, float]:
    """DVC reads a dotted field of a plot as a path."""
    return {k.replace(".", "_"): v for k, v in metrics.items()}


def _before_after(before: dict[str, float], after: dict[str, float]) -> dict[str, float]:
    return {**{f"before.{k}": v for k, v in before.items()}, **{f"after.{k}": v for k, v in after.items()},
            **{f"gain.{k}": round(after[k] - v, 5) for k, v in before.items() if k in after}}


def report_markdown(metrics: dict[str, float], reason: str) -> str:
    """Before and after per set and metric, and how right the mining was (where it could be checked)."""
    lines = ["# Finetune: before and after", ""]
    if reason:
        lines += [f"**{reason}.**", ""]
    rows = [[f"{name} {k}", metrics.get(f"before.{name}.robot.{k}"), metrics.get(f"after.{name}.robot.{k}"),
             metrics.get(f"gain.{name}.robot.{k}")] for name in ("domain", "original") for k in TABLE_KEYS]
    lines += ["Robot boxes, one pass at the parent's single-view cuts (domain: its held-out sequences; original: the "
              "test split).", "", rows_table(["measure", "before", "after", "gain"], rows), "",
              "Mining and its own precision (mined boxes against the simulator's boxes, IoU >= 0.5):", "",
              rows_table(["measure", "value"], [[k, v] for k, v in metrics.items()
                                                 if k.startswith(("mining.", "self_supervision."))])]
    return "\n".join(lines) + "\n"


def run(params_file: Path, root: Path) -> dict[str, float]:
    params = load_params(params_file)
    ft = params.finetune
    model_cfg, data_cfg, _ = params.detector_configs()
    train_cfg = ft.train.model_copy(update={"seed": params.run.seed, "device": params.run.device})
    ft = ft.model_copy(update={"train": train_cfg})
    parent = root / DETECTOR_MODEL / MODEL_FILE
    pose = root / POSE_MODEL / MODEL_FILE
    person = root / PERSON_MODEL / MODEL_FILE if ft.mining.referee_joints is not None else None  # the referee
    for path in (parent, pose, *([person] if person is not None else [])):
        if not path.is_file():
            raise DataError(path, "not found (the finetune mines with the pipeline's detector and pose networks; "
                            "finetune.mining.referee_joints null mines without the person network)")
    parent_cfg = parent_config(parent, model_cfg)
    mining_splits, held_out = domain_splits(root, ft.domain.mining_sequences)
    out, report, mined_dir = root / FINETUNED_MODEL, report_dir(STAGE, root), root / MINED_DATA
    lineage = {"parent_model": file_hash(parent), "pose_model": file_hash(pose),
               **({"referee_model": file_hash(person)} if person is not None else {})}
    logged: dict[str, Any] = {"finetune": ft.model_dump(mode="json"), **lineage,
                              "mining_splits": [p.name for p in mining_splits],
                              "held_out_splits": [p.name for p in held_out]}
    with stage_run(STAGE, root, params.mlflow.experiment, params.run.profile, logged, params_file=params_file) as mlf, \
            folder_lock(out, STAGE):
        start = time.perf_counter()
        # torch, whatever app.runtime says: its figures must not depend on the runtime a CPU picks
        app_cfg = params.app.model_copy(update={"runtime": "torch"})
        models = Models.load(parent, [pose], app_cfg, params.run.device)
        referee = Referee.from_config(load_pose_network(person, app_cfg, params.run.device), ft.mining) \
            if person is not None else None
        mined, counts, checked = mine(params, models, mining_splits, referee)
        # what decides the mined labels: the models, the mining rules, and the application and tracker around them
        config_hash = combine(*lineage.values(), ft.mining.model_dump_json(),
                              params.app.model_dump_json(), params.track.model_dump_json(),
                              *(open_split(s).metadata.config_hash or s.name for s in mining_splits))
        # every category's skeleton as the domain names it; a pose network's own where one runs
        skeletons = {**open_split(mining_splits[0]).metadata.skeletons,
                     **{c: est.card.skeleton for c, est in models.poses.items()}}
        write_mined(mined, mined_dir, open_split(mining_splits[0]).metadata.robot_type, skeletons,
                    ft.mining.keypoint_score, lineage, config_hash)
        # labels and pixels: the manifest holds no image hashes
        mined_hash = combine(*(f"{p.relative_to(mined_dir).as_posix()}:{file_hash(p)}"
                               for p in sorted(mined_dir.rglob("*")) if p.is_file()))
        metrics: dict[str, float] = {"mining_seconds": round(time.perf_counter() - start, 2),
                                     **{f"mining.{k}": v for k, v in counts.as_metrics().items()},
                                     **{f"self_supervision.{k}": round(v, 5) for k, v in checked.as_metrics().items()}}
        mined_sheet(mined, skeletons, ft.mining.keypoint_score, 16, report / "mined.png")
        datasets = {"domain": DetectionDataset([open_split(s) for s in held_out], data_cfg, parent_cfg.input_size,
                                               False, 0),
                    "original": DetectionDataset([open_split(root / COMPOSITE_DATA / "test")], data_cfg,
                                                 parent_cfg.input_size, False, 0)}
        before = detector_report(parent, datasets, train_cfg.device, train_cfg.bf16, train_cfg.batch_size)
        reports = [before]
        out.mkdir(parents=True, exist_ok=True)
        reason = ""
        if not mined:
            atomic_write_bytes(out / MODEL_FILE, parent.read_bytes())
            reason = "mining admitted no frame: the detector is left unchanged"
            print(f"finetune: {reason}")
            metrics |= {"finetuned": 0, **_before_after(before, before)}
            atomic_write_json(out / "card.json", {"finetuned": False, "reason": reason, **lineage})
        else:
            original = DetectionDataset([open_split(root / COMPOSITE_DATA / "train")], data_cfg, parent_cfg.input_size,
                                        True, train_cfg.seed)
            mined_set = DetectionDataset([open_split(mined_dir)], data_cfg, parent_cfg.input_size, True,
                                         train_cfg.seed)
            mix = original_share(original, len(mined_set), ft.original_share, train_cfg.seed)
            train_set = MixedDataset([mined_set, mix])
            done = finetune_detector(parent, parent_cfg, ft, train_set, out / CHECKPOINTS,
                                     on_epoch=lambda e, _: log_epoch(mlf, e))
            cuts = single_view_cuts(parent_cfg)
            reports += [detector_report(epoch, datasets, train_cfg.device, train_cfg.bf16, train_cfg.batch_size,
                                        cuts) for epoch in done.epochs]
            chosen = done.epochs[train_cfg.epochs - 1]
            export_detector(chosen, out / MODEL_FILE, parent_cfg.class_thresholds or
                            {c.value: t for c, t in parent_cfg.min_scores().items()}, parent_cfg,
                            parent_cfg.single_view_thresholds)
            after = reports[train_cfg.epochs]
            metrics |= {"finetuned": 1, "epochs": train_cfg.epochs, "mined_frames": len(mined_set),
                        "original_frames": len(mix), **_before_after(before, after)}
            atomic_write_json(out / "card.json", {
                "finetuned": True, **lineage, "mined_data": mined_hash, "epochs": train_cfg.epochs,
                "train": train_cfg.model_dump(mode="json"), "mining": ft.mining.model_dump(mode="json"),
                "history": [e.__dict__ for e in done.result.epochs]})
        metrics["seconds"] = round(time.perf_counter() - start, 2)
        rows = [{"epoch": k, **_dotless(r)} for k, r in enumerate(reports)]
        atomic_write_json(report / "curve.json", rows)
        curve_plot(rows, {"domain_robot_miou": "held-out domain mIoU", "domain_robot_recall_0_5": "held-out recall@0.5",
                          "domain_robot_ap_50": "held-out AP50", "original_robot_ap_50": "original test AP50"},
                   report / "curve.png", "robot boxes over finetune epochs (one pass, the parent's cuts)")
        write_metrics(mlf, metrics, report / "metrics.json")
        write_headline(report / "headline.json", metrics, HEADLINE)
        atomic_write_text(report / "report.md", report_markdown(metrics, reason))
        shutil.rmtree(out / CHECKPOINTS, ignore_errors=True)  # the epochs are measured; model.pt is the one kept
        mlf.log_artifact(str(report / "curve.png"))
        mlf.log_artifact(str(report / "report.md"))
        mlf.log_artifact(str(report / "mined.png"))
        if mined:
            model, _ = load_detector(out / MODEL_FILE)
            import mlflow.pytorch  # noqa: F401  (mlf.pytorch)

            version = log_registered_model(mlf, model, DETECTOR_REGISTERED, False, serialization_format="pickle")
            client = mlf.MlflowClient()
            for key, value in {**lineage, "mined_data": mined_hash, "lineage": "finetune"}.items():
                client.set_model_version_tag(DETECTOR_REGISTERED, version, key, value)
    return metrics
