"""Evaluating a keypoint network on a dataset: every decoding method of thesis table 5.5 from one
forward pass, and the baselines a trained model must beat (an untrained network, the mean pose)."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.optimize import linear_sum_assignment
from torch.utils.data import DataLoader

from ropose.dataset.frame import SplitReader
from ropose.metrics.boxes import iou_matrix
from ropose.metrics.keypoints import THRESHOLDS, KeypointErrors
from ropose.metrics.oks import PredictedPose, TruePose, oks_ap
from ropose.pose.config import DecodeConfig, PoseDataConfig
from ropose.pose.crop import crop_transform, enlarge_box, keypoint_box
from ropose.pose.data import PoseDataset, in_image_count, index_frames
from ropose.pose.predict import PoseEstimator, facing_accuracy, input_to_image
from ropose.structures import Box, Detection, FrameKey

# Thesis table 5.5: where the maps are upsampled before the peak search, plus sub-pixel refinement.
METHODS: dict[str, DecodeConfig] = {
    "A_argmax_heatmap": DecodeConfig(upsample="none", refine="none"),
    "B_bilinear_input": DecodeConfig(upsample="bilinear", upsample_to="input", refine="none"),
    "C_bicubic_input": DecodeConfig(upsample="bicubic", upsample_to="input", refine="none"),
    "D_bilinear_crop": DecodeConfig(upsample="bilinear", upsample_to="crop", refine="none"),
    "E_bicubic_crop": DecodeConfig(upsample="bicubic", upsample_to="crop", refine="none"),
    "A_quarter_offset": DecodeConfig(upsample="none", refine="quarter"),
    "A_dark": DecodeConfig(upsample="none", refine="dark"),
    "C_bicubic_input_quarter": DecodeConfig(upsample="bicubic", upsample_to="input", refine="quarter"),
    # not in the thesis: the same, on the maps averaged with the mirrored crop's
    "C_bicubic_input_quarter_flip": DecodeConfig(upsample="bicubic", upsample_to="input", refine="quarter",
                                                 flip_test=True),
    "C_bicubic_input_dark_flip": DecodeConfig(upsample="bicubic", upsample_to="input", refine="dark",
                                              dark_blur_sigma=1.0, flip_test=True),
}


@dataclass(frozen=True)
class PoseEvaluation:
    errors: dict[str, KeypointErrors]  # per decoding method
    scores: dict[str, np.ndarray]  # (N, K) peak values per method
    loss: float
    pred: dict[str, np.ndarray]  # (N, K, 2) image pixels per method
    index: np.ndarray  # (N,) the dataset item of each row
    gt: np.ndarray  # (N, K, 2) image pixels
    valid: np.ndarray  # (N, K) bool: the joint is labelled in the image
    facing: dict[str, float] = field(default_factory=dict)  # facing.accuracy where the network has a facing map


def evaluate_model(estimator: PoseEstimator, dataset: PoseDataset, methods: dict[str, DecodeConfig],
                   workers: int = 0) -> PoseEvaluation:
    """The estimator on every instance of ``dataset`` (its crops), decoded with each method."""
    loader = DataLoader(dataset, batch_size=estimator.batch_size, num_workers=workers)
    raw = estimator.predict_batches(loader, methods)
    errors = {name: KeypointErrors.compute(raw[f"pred/{name}"], raw["gt"], raw["valid"], raw["ref"])
              for name in methods}
    return PoseEvaluation(errors, {n: raw[f"score/{n}"] for n in methods}, float(raw["loss"]),
                          {n: raw[f"pred/{n}"] for n in methods}, raw["index"], raw["gt"], raw["valid"].astype(bool),
                          facing_accuracy(raw))


# a pair predicted closer together than this share of its true distance is one point: both joints on one spot
COLLAPSED = 0.3


def left_right(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, pairs: Sequence[tuple[int, int]],
               names: Sequence[str]) -> dict[str, float]:
    """How a network tells left from right, per left/right pair with both joints labelled: the share of
    instances whose two predictions fall on one spot (``collapsed``: a network that cannot tell the front of a
    person from the back predicts the same map for both), and of the rest the share that fit the truth
    better swapped (``swapped``)."""
    out: dict[str, float] = {}
    totals = np.zeros(3)
    for a, b in pairs:
        ok = valid[:, a] & valid[:, b]
        if not ok.any():
            continue
        pa, pb, ga, gb = pred[ok, a], pred[ok, b], gt[ok, a], gt[ok, b]
        apart = np.linalg.norm(pa - pb, axis=-1) >= COLLAPSED * np.linalg.norm(ga - gb, axis=-1)
        keep = np.linalg.norm(pa - ga, axis=-1) + np.linalg.norm(pb - gb, axis=-1)
        swap = np.linalg.norm(pa - gb, axis=-1) + np.linalg.norm(pb - ga, axis=-1)
        swapped = apart & (swap < keep)
        pair = names[a].removeprefix("right_").removeprefix("left_")
        out[f"lr.{pair}.collapsed"] = round(float(np.mean(~apart)), 5)
        out[f"lr.{pair}.swapped"] = round(float(swapped.sum() / max(apart.sum(), 1)), 5)
        totals += (int(ok.sum()), int((~apart).sum()), int(swapped.sum()))
    if totals[0]:
        out["lr.collapsed"] = round(float(totals[1] / totals[0]), 5)
        out["lr.swapped"] = round(float(totals[2] / max(totals[0] - totals[1], 1)), 5)
    return out


@dataclass(frozen=True)
class FrameTruth:
    image: int  # the frame's id in the OKS evaluation
    poses: dict[int, TruePose]  # by the instance's position in the frame's label


def true_poses(readers: Sequence[SplitReader], category: str, min_visible: int) -> dict[FrameKey, FrameTruth]:
    """Every instance of ``category`` in every frame, as OKS ground truth keyed by its position in the
    label: the scale is its mask's area (COCO's segment area; the box's where no mask was written or nothing of
    it shows), and one with fewer than ``min_visible`` joints in the image is ignored (COCO's crowd), as the
    pose sets skip it."""
    out: dict[FrameKey, FrameTruth] = {}
    for r, reader in enumerate(readers):
        for camera in reader.cameras:
            size = reader.metadata.cameras[camera]
            for index in reader.indices(camera):
                frame = reader.frame(camera, index)
                key = (r, camera, index)
                image = len(out)
                found = {pos: inst for pos, inst in enumerate(frame.label.instances) if inst.category == category}
                mask = frame.mask() if found else None
                poses = {}
                for pos, inst in found.items():
                    box = inst.box or keypoint_box(inst, size.width, size.height)
                    xyxy = box.as_xyxy() if box is not None else (0.0, 0.0, 0.0, 0.0)
                    box_area = float((xyxy[2] - xyxy[0]) * (xyxy[3] - xyxy[1]))
                    area = float((mask == inst.instance_id).sum()) if mask is not None else box_area
                    area = area if area >= 1 else box_area  # wholly hidden (clutter over it): OKS needs a scale
                    poses[pos] = TruePose(image, inst.uv(), inst.visibility(), xyxy, area,
                                          ignore=in_image_count(inst) < min_visible or box is None)
                out[key] = FrameTruth(image, poses)
    return out


def oks_with_boxes(evaluation: PoseEvaluation, method: str, dataset: PoseDataset,
                   truths: Mapping[FrameKey, FrameTruth], sigmas: np.ndarray) -> dict[str, float]:
    """OKS AP of the instances ``dataset`` cropped (one prediction each, scored by its mean peak): how well
    the poses are placed when the boxes are right."""
    true, predicted = [], []
    for row, item in enumerate(evaluation.index.tolist()):
        r, camera, frame_index, pos = dataset.index[item]
        t = truths[(r, camera, frame_index)].poses[pos]
        true.append(t)
        predicted.append(PredictedPose(t.image, evaluation.pred[method][row],
                                       float(np.mean(evaluation.scores[method][row]))))
    return oks_ap(true, predicted, sigmas)


def oks_end_to_end(estimator: PoseEstimator, readers: Sequence[SplitReader],
                   detections: Mapping[FrameKey, Sequence[Detection]],
                   truths: Mapping[FrameKey, FrameTruth], sigmas: np.ndarray) -> dict[str, float]:
    """OKS AP of the pose network on every detection of its category in every frame, as COCO scores a
    top-down system: a pose's score is its box's times its mean peak; missed people and poses on false
    boxes both count."""
    predicted = []
    for key, truth in truths.items():
        mine = [d for d in detections.get(key, ()) if d.category == estimator.category]
        if not mine:
            continue
        r, camera, frame_index = key
        image = readers[r].frame(camera, frame_index).rgb()
        found = estimator.keypoints([image], [np.array([d.box.as_xyxy() for d in mine])])[0]
        predicted += [PredictedPose(truth.image, kp[:, :2], d.score * float(kp[:, 2].mean()))
                      for d, kp in zip(mine, found, strict=True)]
    all_true = [t for truth in truths.values() for t in truth.poses.values()]
    return oks_ap(all_true, predicted, sigmas)


def _instance_transforms(readers: Sequence[SplitReader], cfg: PoseDataConfig):  # type: ignore[no-untyped-def]
    """(input-space keypoints, visibility, crop transform) of every usable instance, unaugmented."""
    refs, frames, _ = index_frames(readers, cfg.category, cfg.min_visible)  # labels read once
    for r, cam, frame_index, pos in refs:
        frame = frames[(r, cam, frame_index)]
        inst = frame.label.instances[pos]
        w, h = frame.intrinsics.width, frame.intrinsics.height
        box = keypoint_box(inst, w, h)
        assert box is not None  # index_frames keeps only instances with a box
        t = crop_transform(enlarge_box(box, cfg.box_enlarge, w, h), cfg.input_size)
        yield t.to_input(inst.uv()), inst.visibility(), t


def mean_pose(readers: Sequence[SplitReader], cfg: PoseDataConfig) -> np.ndarray:
    """Mean keypoint position (K,2) in network-input pixels over the training instances' crops."""
    total, count = None, None
    for uv, vis, _ in _instance_transforms(readers, cfg):
        ok = (vis > 0)[:, None]
        total = np.where(ok, uv, 0.0) + (0.0 if total is None else total)
        count = ok.astype(float) + (0.0 if count is None else count)
    assert total is not None and count is not None
    return total / np.maximum(count, 1.0)


def mean_pose_evaluation(mean_input: np.ndarray, dataset: PoseDataset) -> PoseEvaluation:
    """The mean pose placed in every test crop, mapped back to image pixels (as method "primary", every
    peak 1: it has no confidence to rank by)."""
    preds, gts, valid, refs, index = [], [], [], [], []
    for item in DataLoader(dataset, batch_size=64, num_workers=0):
        m = item["matrix"]
        n = m.shape[0]
        guess = torch.as_tensor(mean_input, dtype=torch.float64).expand(n, -1, -1)
        preds.append(input_to_image(guess, m).numpy())
        gts.append(input_to_image(item["keypoints"], m).numpy())
        valid.append((item["visibility"] > 0).numpy())
        refs.append(item["ref_length"].numpy())
        index.append(item["index"].numpy())
    pred, gt, ok = np.concatenate(preds), np.concatenate(gts), np.concatenate(valid)
    errors = KeypointErrors.compute(pred, gt, ok, np.concatenate(refs))
    return PoseEvaluation({"primary": errors}, {"primary": np.ones(ok.shape)}, float("nan"), {"primary": pred},
                          np.concatenate(index), gt, ok)


def match_detections(dataset: PoseDataset, detections: Mapping[FrameKey, Sequence[Detection]],
                     min_iou: float = 0.1) -> list[Box | None]:
    """The detection that crops each instance of ``dataset``: per frame, a maximum-IoU one-to-one
    assignment of the category's detections to the instances' label boxes (IoU >= ``min_iou``);
    None where the detector missed the instance."""
    out: list[Box | None] = [None] * len(dataset.index)
    by_frame: dict[FrameKey, list[int]] = {}
    for i, (r, camera, frame_index, _) in enumerate(dataset.index):
        by_frame.setdefault((r, camera, frame_index), []).append(i)
    for key, items in by_frame.items():
        dets = [d for d in detections.get(key, ()) if d.category == dataset.category]
        labels = dataset.frames[key].label.instances
        gt = [labels[dataset.index[i][3]].box for i in items]
        if not dets or all(b is None for b in gt):
            continue
        gt_xyxy = np.array([b.as_xyxy() if b is not None else (0, 0, 0, 0) for b in gt], dtype=np.float64)
        iou = iou_matrix(gt_xyxy, np.array([d.box.as_xyxy() for d in dets]))
        for row, col in zip(*linear_sum_assignment(-iou), strict=True):
            if iou[row, col] >= min_iou:
                out[items[row]] = dets[col].box
    return out


def pck_by_reference(errors: KeypointErrors, alphas: Sequence[float] = (0.2, 0.5, 0.8), bins: int = 4
                     ) -> list[dict[str, float]]:
    """PCK in quantile bins of the reference length, shortest first. The robot's base segment J0-J1 is
    12.7 cm on a UR10 and foreshortened in views from above, so alpha x reference can be a pixel or two:
    this shows how much of a PCK figure is the resolution limit of short references."""
    ref = errors.ref_length
    counted = (~np.isnan(errors.distance)).any(axis=1) & (ref > 0)
    if not counted.any():
        return []
    edges = np.quantile(ref[counted], np.linspace(0.0, 1.0, bins + 1))
    rows = []
    for i, (lo, hi) in enumerate(itertools.pairwise(edges)):
        sel = counted & (ref >= lo) & ((ref < hi) if i < bins - 1 else (ref <= hi))
        part = KeypointErrors(errors.distance[sel], ref[sel])
        row = {"ref_min_px": float(lo), "ref_max_px": float(hi), "instances": int(sel.sum()),
               "px_median": float(part.pixel_stats()["all_median"]) if sel.any() else float("nan")}
        rows.append(row | {f"pck_{a}": part.pck(a)[1] if sel.any() else float("nan") for a in alphas})
    return rows


def end_to_end(estimator: PoseEstimator, test_set: PoseDataset, detections: Mapping[FrameKey, Sequence[Detection]],
               gt_errors: KeypointErrors, workers: int = 0) -> dict[str, float]:
    """The pose network on the detector's boxes. A robot the detector missed counts all its joints as wrong
    in ``e2e.pck_*`` (``gt_errors``, on the ground-truth boxes, says which joints count); ``e2e.found.*``
    covers only the robots it found."""
    boxes = match_detections(test_set, detections)
    found = np.array([b is not None for b in boxes])
    missed_joints = int((~np.isnan(gt_errors.distance[~found])).sum())
    out: dict[str, float] = {"e2e.found_fraction": round(float(found.mean()), 5) if len(found) else 0.0}
    if not found.any():
        return out | {f"e2e.pck_{alpha}": 0.0 for alpha in THRESHOLDS}
    errors = evaluate_model(estimator, test_set.with_boxes(boxes), {"primary": estimator.card.decode},
                            workers).errors["primary"]
    n = errors.counted()
    for alpha in THRESHOLDS:
        hits = float(np.nansum(errors.correct(alpha)))
        out[f"e2e.pck_{alpha}"] = round(hits / max(n + missed_joints, 1), 5)
        out[f"e2e.found.pck_{alpha}"] = round(errors.pck(alpha)[1], 5)
    out["e2e.found.px_median"] = round(float(errors.pixel_stats()["all_median"]), 3)
    return out
