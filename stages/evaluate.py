"""DVC stage `evaluate@robot` / `evaluate@person`: a pose network on the held-out test split, with
ground-truth boxes and, where a detector is trained, end to end with the detector's boxes.

PCK (per joint, combined, curves), COCO keypoint AP (OKS, pycocotools), pixel errors, the decoding
comparison of thesis table 5.5, and the baselines the model must beat: the same network untrained,
and the mean training pose.
`ropose evaluate --data DIR --model FILE` runs the same report on any dataset folder (this
project's format or the original RoPose format).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from pipeline.params import load_params
from pipeline.paths import COMPOSITE_DATA, DETECTOR_MODEL, MODEL_FILE, POSE_MODELS, report_dir
from pipeline.stage import run_tag, write_headline, write_metrics
from pipeline.tracking import stage_run
from ropose.dataset import open_split
from ropose.detect.predict import Detector
from ropose.errors import DataError
from ropose.evaluate import plots
from ropose.evaluate.pose import (
    METHODS,
    PoseEvaluation,
    end_to_end,
    evaluate_model,
    left_right,
    mean_pose,
    mean_pose_evaluation,
    oks_end_to_end,
    oks_with_boxes,
    pck_by_reference,
    true_poses,
)
from ropose.evaluate.tables import markdown_table
from ropose.io import atomic_write_json, atomic_write_text
from ropose.metrics.keypoints import THRESHOLDS, KeypointErrors, summary
from ropose.metrics.oks import sigmas_for
from ropose.pose.data import PoseDataset
from ropose.pose.model import build_pose_model
from ropose.pose.predict import PoseEstimator

STAGE = "evaluate"
HEADLINE = ("pck_0.2", "pck_0.5", "pck_0.8", "px_median", "oks.AP", "e2e.found_fraction", "e2e.pck_0.5", "e2e.oks.AP",
            "baseline.untrained.pck_0.5", "baseline.mean_pose.pck_0.5", "baseline.untrained.oks.AP",
            "baseline.mean_pose.oks.AP", "lr.collapsed", "lr.swapped", "facing.accuracy")
REFERENCE = {"robot": "J0-J1", "person": "the longer torso diagonal, shoulder to the other hip"}
ALPHAS = np.round(np.linspace(0.0, 1.0, 41), 3)


def run(params_file: Path, root: Path, data: Path | None = None, model_file: Path | None = None,
        out_dir: Path | None = None, train_data: Path | None = None, detector_file: Path | None = None,
        category: str = "robot") -> dict[str, float]:
    params = load_params(params_file)
    model_cfg, data_cfg, train_cfg = params.pose_configs(category)
    decode = params.pose_params(category).decode
    test_dir = data or root / COMPOSITE_DATA / "test"
    train_dir = train_data or root / COMPOSITE_DATA / "train"
    report = out_dir or report_dir(STAGE, root, category)
    model_file = model_file or root / POSE_MODELS[category] / MODEL_FILE
    # the decoding params.yaml asks for, whatever the model card says: this stage depends on pose.decode
    estimator = PoseEstimator.load(model_file, train_cfg.device, train_cfg.bf16, train_cfg.batch_size, decode=decode,
                                   expected=model_cfg)
    if estimator.category != category:
        raise DataError(model_file, f"card.category: this is a {estimator.category} network, asked for {category}")
    model_cfg = estimator.cfg
    # the crops the model was trained and ships with (its card), not params.yaml's: a shipped or finetuned model
    # of other enlargements is scored on its own crops, and e2e PCK and e2e OKS crop alike
    data_cfg = data_cfg.model_copy(update={"input_size": model_cfg.input_size,
                                           "box_enlarge": estimator.card.box_enlarge,
                                           "detection_enlarge": estimator.card.detection_enlarge})
    test_reader = open_split(test_dir)
    skeleton = estimator.card.skeleton_def()  # the data must be labelled with it: PoseDataset refuses others
    test_set = PoseDataset([test_reader], data_cfg, skeleton, train=False, seed=train_cfg.seed)
    sigmas = sigmas_for(skeleton.name, skeleton.num_keypoints)
    truths = true_poses([test_reader], category, data_cfg.min_visible)
    methods = {"primary": decode, **METHODS}
    logged = {"data": str(test_dir), "pose.decode": decode.model_dump(mode="json"), "category": category,
              "test_instances": len(test_set), "skipped_instances": test_set.skipped}
    with stage_run(run_tag(f"{STAGE}@{category}", data, root), root, params.mlflow.experiment, params.run.profile,
                   logged, params_file=params_file) as mlf:
        trained = evaluate_model(estimator, test_set, methods, train_cfg.workers)
        torch.manual_seed(train_cfg.seed)
        untrained = PoseEstimator.of(build_pose_model(model_cfg.without_start_weights()), model_cfg, estimator.card,
                                     train_cfg.device, train_cfg.bf16, train_cfg.batch_size)
        untrained = evaluate_model(untrained, test_set, {"primary": decode}, train_cfg.workers)
        baselines: dict[str, PoseEvaluation] = {"untrained": untrained}
        if train_dir.is_dir():
            baselines["mean_pose"] = mean_pose_evaluation(mean_pose([open_split(train_dir)], data_cfg), test_set)
        primary = trained.errors["primary"]
        metrics = summary(primary, skeleton.keypoints)
        metrics["test_instances"] = len(test_set)
        metrics["skipped_instances"] = test_set.skipped
        metrics["loss"] = round(trained.loss, 7)
        metrics["baseline.untrained.loss"] = round(untrained.loss, 7)
        metrics |= {f"oks.{k}": round(v, 5) for k, v in oks_with_boxes(trained, "primary", test_set, truths,
                                                                       sigmas).items()}
        if skeleton.flip_pairs:  # left and right told apart, or one spot for both (docs/stages/evaluate.md)
            metrics |= left_right(trained.pred["primary"], trained.gt, trained.valid, skeleton.flip_pairs,
                                  skeleton.keypoints)
        metrics |= {k: round(v, 5) for k, v in trained.facing.items()}
        for name, evaluation in baselines.items():
            errors = evaluation.errors["primary"]
            for alpha in THRESHOLDS:
                metrics[f"baseline.{name}.pck_{alpha}"] = round(errors.pck(alpha)[1], 5)
            metrics[f"baseline.{name}.px_median"] = round(float(errors.pixel_stats()["all_median"]), 3)
            metrics[f"baseline.{name}.oks.AP"] = round(oks_with_boxes(evaluation, "primary", test_set, truths,
                                                                      sigmas)["AP"], 5)
        comparison = {m: {f"pck_{a}": e.pck(a)[1] for a in THRESHOLDS} | {"px_median": float(
            e.pixel_stats()["all_median"])} for m, e in trained.errors.items()}
        for m, row in comparison.items():
            for k, v in row.items():
                metrics[f"method.{m}.{k}"] = round(v, 5)
        by_ref = pck_by_reference(primary, THRESHOLDS)
        metrics["ref_px_median"] = round(float(np.median(primary.ref_length[primary.ref_length > 0])), 3)
        for i, row in enumerate(by_ref):
            metrics |= {f"ref_bin{i}.{k}": round(v, 5) for k, v in row.items()}
        detector_file = detector_file or root / DETECTOR_MODEL / MODEL_FILE
        if detector_file.is_file():
            detector = Detector.load(detector_file, train_cfg.device, train_cfg.bf16, train_cfg.batch_size)
            detections = detector.frames(test_set.readers)
            metrics |= end_to_end(estimator, test_set, detections, primary, train_cfg.workers)
            metrics |= {f"e2e.oks.{k}": round(v, 5) for k, v in oks_end_to_end(estimator, test_set.readers,
                                                                               detections, truths, sigmas).items()}
        _plots(report, primary, comparison, skeleton.keypoints, {n: e.errors["primary"] for n, e in baselines.items()},
               "torso diagonal" if category == "person" else "base segment J0-J1")
        keys = (*tuple(f"pck_{a}" for a in THRESHOLDS), "px_median")
        atomic_write_text(report / "methods.md", "# Decoding methods (thesis table 5.5), test split\n\n"
                          + markdown_table(comparison, keys))
        bins = markdown_table({f"bin {i}": r for i, r in enumerate(by_ref)},
                              ("ref_min_px", "ref_max_px", "instances", *keys))
        atomic_write_text(report / "reference_bins.md", f"# PCK by reference length ({REFERENCE[category]}, in "
                          "pixels; quartiles of the test instances, primary decoding)\n\n" + bins)
        write_metrics(mlf, metrics, report / "metrics.json")
        write_headline(report / "headline.json", metrics, HEADLINE)
        mlf.log_artifacts(str(report / "plots"), artifact_path="plots")
        mlf.log_artifact(str(report / "methods.md"))
        mlf.log_artifact(str(report / "reference_bins.md"))
    return metrics


def _plots(report: Path, primary: KeypointErrors, comparison: dict[str, dict[str, float]],
           names: tuple[str, ...], baselines: dict[str, KeypointErrors], reference: str) -> None:
    out = report / "plots"
    per_joint, combined = primary.pck_curve(ALPHAS)
    plots.pck_curves(ALPHAS, per_joint, combined, names, out / "pck_curves.png", "PCK over alpha (test, GT boxes)",
                     reference)
    rows = [{"alpha": float(a), "combined": float(c), **{n: float(v) for n, v in zip(names, pj, strict=True)}}
            for a, c, pj in zip(ALPHAS, combined, per_joint, strict=True)]
    for name, errors in baselines.items():
        _, base = errors.pck_curve(ALPHAS)
        for row, value in zip(rows, base, strict=True):
            row[f"baseline_{name}"] = float(value)
    atomic_write_json(out / "pck_curve.json", rows)
    plots.error_violins(primary.distance, names, out / "pixel_errors.png", "absolute pixel error per joint")
    plots.method_bars({m: {k: v for k, v in r.items() if k.startswith("pck")} for m, r in comparison.items()},
                      tuple(f"pck_{a}" for a in THRESHOLDS), out / "methods.png", "decoding methods (table 5.5)")
