"""What telling left from right is worth to the person network: the test split decoded as `evaluate` decodes
it, then each left/right pair decoded again from the union of its two maps (its two peaks: a network that cannot
tell a person's front from the back puts both joints' mass on both spots) with the peaks given sides by an
oracle, by the labelled facing, by the network's facing map, or by a facing that is right a given share of the
time. The first row against the oracle rows is what the confusion costs (PCK, OKS AP); the facing rows say
how good a facing estimate must be before two peaks beat the plain decode. Not a test.

    python -m benchmarks.left_right [--model models/pose_person/model.pt] [--data data/composite/test] [--out F]
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from benchmarks.report import publish
from pipeline.params import load_params
from ropose.dataset import open_split
from ropose.evaluate.pose import PoseEvaluation, left_right, oks_with_boxes, true_poses
from ropose.metrics.keypoints import KeypointErrors
from ropose.metrics.oks import sigmas_for
from ropose.pose.config import DecodeConfig
from ropose.pose.data import PoseDataset
from ropose.pose.decode import decode_heatmaps
from ropose.pose.predict import PoseEstimator, input_to_image, to_body_sides, view_maps
from ropose.skeleton import Skeleton

FACING_JOINTS = ("pelvis", "neck", "right_shoulder", "left_shoulder")
SIMULATED = (0.6, 0.7, 0.8, 0.9, 0.95)


@dataclass
class Crops:
    """The network's joint maps of every test instance, with what decoding and scoring them needs."""
    maps: torch.Tensor  # (N, K, h, w), the decode's views averaged, body sides
    matrix: torch.Tensor  # (N, 2, 3) image -> input
    crop_size: torch.Tensor  # (N, 2)
    gt: np.ndarray  # (N, K, 2) image pixels
    valid: np.ndarray  # (N, K)
    ref: np.ndarray  # (N,)
    index: np.ndarray  # (N,) dataset items
    front: np.ndarray  # (N,) the labels' facing: True toward the camera
    clear: np.ndarray  # (N,) not side on (the facing target's weight)
    facing: np.ndarray | None  # (N,) the network's facing map, mean (None: it has none)


def collect(est: PoseEstimator, dataset: PoseDataset, decode: DecodeConfig) -> Crops:
    parts: dict[str, list] = {}
    k = est.cfg.num_joints
    for batch in DataLoader(dataset, batch_size=est.batch_size):
        x = batch["image"].to(est.device).contiguous(memory_format=torch.channels_last)
        maps, plain = view_maps(est.model, x, est.device, est.bf16, [decode.views()], k, est.flip_permutation)
        if est.cfg.sides == "viewer":
            maps = to_body_sides(maps, plain, est.flip_permutation)
        values = {"maps": maps[decode.views()], "matrix": batch["matrix"], "crop_size": batch["crop_size"],
                  "gt": input_to_image(batch["keypoints"], batch["matrix"]), "valid": batch["visibility"] > 0,
                  "ref": batch["ref_length"], "index": batch["index"], "front": batch["target"][:, -1, 0, 0] > 0.5,
                  "clear": batch["facing_weight"] > 0}
        if est.cfg.facing_map:
            values["facing"] = plain[:, -1].mean(dim=(1, 2)).cpu()
        for name, value in values.items():
            parts.setdefault(name, []).append(value)
    cat = {name: torch.cat(v) for name, v in parts.items()}
    arrays = {n: cat[n].numpy() for n in ("gt", "valid", "ref", "index", "front", "clear")}
    return Crops(cat["maps"], cat["matrix"], cat["crop_size"], **arrays,
                 facing=cat["facing"].numpy() if "facing" in cat else None)


def union_peaks(maps: torch.Tensor, pairs: list[tuple[int, int]], radius: float, rel: float
                ) -> tuple[np.ndarray, torch.Tensor]:
    """Per pair, the two peaks of the union of its maps ((N, P, 2, 2) map pixels x, y; the second is the first
    where it holds under ``rel`` of its height: one spot) and each peak's part of the union (N, P, 2, h, w)."""
    n, _, h, w = maps.shape
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    peaks = np.zeros((n, len(pairs), 2, 2))
    parts = torch.zeros(n, len(pairs), 2, h, w)
    for j, (a, b) in enumerate(pairs):
        union = maps[:, a] + maps[:, b]
        first = union.flatten(1).argmax(1)
        d1 = (xx - (first % w)[:, None, None]) ** 2 + (yy - (first // w)[:, None, None]) ** 2
        rest = torch.where(d1 <= radius**2, torch.zeros_like(union), union)
        second = rest.flatten(1).argmax(1)
        two = rest.flatten(1).amax(1) >= rel * union.flatten(1).amax(1)
        second = torch.where(two, second, first)
        d2 = (xx - (second % w)[:, None, None]) ** 2 + (yy - (second // w)[:, None, None]) ** 2
        near1 = (d1 <= radius**2) & ((d1 <= d2) | ~two[:, None, None])
        near2 = (d2 <= radius**2) & ((d2 < d1) | ~two[:, None, None])
        parts[:, j, 0] = torch.where(near1, union, torch.zeros_like(union))
        parts[:, j, 1] = torch.where(near2, union, torch.zeros_like(union))
        for s, idx in enumerate((first, second)):
            peaks[:, j, s] = np.stack([(idx % w).numpy(), (idx // w).numpy()], axis=-1)
    return peaks, parts


def with_sides(maps: torch.Tensor, pairs: list[tuple[int, int]], parts: torch.Tensor, right: np.ndarray
               ) -> torch.Tensor:
    """The maps with each pair's channels replaced by its peaks' parts; ``right`` (N, P): which peak (0 or 1) is
    the right joint."""
    out = maps.clone()
    for j, (a, b) in enumerate(pairs):
        second = torch.as_tensor(right[:, j] == 1)[:, None, None]
        out[:, a] = torch.where(second, parts[:, j, 1], parts[:, j, 0])
        out[:, b] = torch.where(second, parts[:, j, 0], parts[:, j, 1])
    return out


def side_of(up: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Sign of the 2D cross product up x offset: which side of the body's up axis an offset points to."""
    return np.sign(up[..., 0] * offset[..., 1] - up[..., 1] * offset[..., 0])


def by_body_axis(peaks: np.ndarray, up: np.ndarray, right_side: np.ndarray) -> np.ndarray:
    """Which peak is the right joint, per pair: the one on ``right_side`` (N,) of the up axis (N, 2)."""
    first_side = side_of(up[:, None, :], peaks[:, :, 0] - peaks[:, :, 1])
    return (first_side != right_side[:, None]).astype(int)


def chained(plain: np.ndarray, first: np.ndarray, second: np.ndarray,
            chain: list[tuple[tuple[int, int], tuple[int, int]]]) -> np.ndarray:
    """The plain decode (N, K, 2) with each chained pair ((right, left) child, (right, left) parent: the knees
    after the hips, then the ankles after the knees) taken from its two peaks as in ``first`` or in ``second``
    (the same peaks swapped), whichever puts the children nearer their parents as already decided."""
    out = plain.copy()
    for (ra, la), (rp, lp) in chain:
        reach = [np.linalg.norm(c[:, ra] - out[:, rp], axis=-1) + np.linalg.norm(c[:, la] - out[:, lp], axis=-1)
                 for c in (first, second)]
        take = (reach[1] < reach[0])[:, None]
        for j in (ra, la):
            out[:, j] = np.where(take, second[:, j], first[:, j])
    return out


def best_of(candidates: list[np.ndarray], crops: Crops, pairs: list[tuple[int, int]]) -> np.ndarray:
    """Per instance and pair, the candidate prediction (N, K, 2) nearest the truth: the oracle's choice."""
    out = candidates[0].copy()
    for a, b in pairs:
        errs = [np.where(crops.valid[:, [a, b]], np.linalg.norm(c[:, [a, b]] - crops.gt[:, [a, b]], axis=-1), 0)
                .sum(1) for c in candidates]
        pick = np.argmin(np.stack(errs), axis=0)
        for i, c in enumerate(candidates):
            sel = pick == i
            out[np.ix_(sel, [a, b])] = c[np.ix_(sel, [a, b])]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--model", type=Path, default=Path("models/pose_person/model.pt"))
    ap.add_argument("--data", type=Path, default=Path("data/composite/test"))
    ap.add_argument("--radius", type=float, default=2.5, help="peaks nearer than this many sigmas are one spot")
    ap.add_argument("--rel", type=float, default=0.25, help="a second peak under this share of the first: none")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--about", default="", help="a line on which network this is (printed under the title)")
    ap.add_argument("--out", type=Path, default=Path("reports/bench/left_right.md"))
    args = ap.parse_args()
    params = load_params(args.params)
    model_cfg, data_cfg, train_cfg = params.pose_configs("person")
    decode = params.pose_params("person").decode
    est = PoseEstimator.load(args.model, train_cfg.device, train_cfg.bf16, train_cfg.batch_size, decode=decode,
                             expected=model_cfg)
    # the crops evaluate makes, plus the facing target from the 3D labels whatever the network was trained on
    data_cfg = data_cfg.model_copy(update={
        "input_size": est.cfg.input_size, "box_enlarge": est.card.box_enlarge,
        "detection_enlarge": est.card.detection_enlarge, "facing_map": True,
        "facing_joints": list(data_cfg.facing_joints or FACING_JOINTS)})
    reader = open_split(args.data)
    skeleton: Skeleton = est.card.skeleton_def()
    dataset = PoseDataset([reader], data_cfg, skeleton, train=False, seed=train_cfg.seed)
    truths = true_poses([reader], "person", data_cfg.min_visible)
    sigmas = sigmas_for(skeleton.name, skeleton.num_keypoints)
    pairs = list(skeleton.flip_pairs)
    torch.manual_seed(args.seed)
    crops = collect(est, dataset, decode)

    def to_input(maps: torch.Tensor) -> torch.Tensor:
        return decode_heatmaps(maps, decode, est.cfg.input_size, crop_sizes=crops.crop_size)[0]

    def to_image(maps: torch.Tensor) -> np.ndarray:
        return input_to_image(to_input(maps), crops.matrix).numpy()

    plain_coords, plain_scores, _ = decode_heatmaps(crops.maps, decode, est.cfg.input_size,
                                                    crop_sizes=crops.crop_size)  # once: points and scores
    scores, plain_input = plain_scores.numpy(), plain_coords.numpy()

    def row(name: str, pred: np.ndarray) -> str:
        errors = KeypointErrors.compute(pred, crops.gt, crops.valid, crops.ref)
        evaluation = PoseEvaluation({"p": errors}, {"p": scores}, 0.0, {"p": pred}, crops.index, crops.gt,
                                    crops.valid)
        oks = oks_with_boxes(evaluation, "p", dataset, truths, sigmas)
        lr = left_right(pred, crops.gt, crops.valid, pairs, skeleton.keypoints)
        return (f"| {name} | {errors.pck(0.2)[1]:.3f} | {errors.pck(0.5)[1]:.3f} | {errors.pck(0.8)[1]:.3f} | "
                f"{oks['AP']:.3f} | {oks['AP75']:.3f} | {lr['lr.collapsed']:.3f} | {lr['lr.swapped']:.3f} |")

    plain = input_to_image(plain_coords, crops.matrix).numpy()
    rows = [row("plain decode (what `evaluate` reports)", plain)]
    rows.append(row("plain, each pair's sides by the oracle", best_of([plain, plain[:, est.flip_permutation]],
                                                                      crops, pairs)))
    peaks, parts = union_peaks(crops.maps, pairs, args.radius * data_cfg.sigma, args.rel)
    n = len(crops.gt)
    first = to_image(with_sides(crops.maps, pairs, parts, np.zeros((n, len(pairs)), dtype=int)))
    second = to_image(with_sides(crops.maps, pairs, parts, np.ones((n, len(pairs)), dtype=int)))
    rows.append(row("two peaks, sides by the oracle (the ceiling)", best_of([first, second], crops, pairs)))
    # the limbs' far joints from their two peaks, each following the joint above it on its limb
    def pair(joint: str) -> tuple[int, int]:
        return skeleton.index(f"right_{joint}"), skeleton.index(f"left_{joint}")

    limbs = {"legs": [("knee", "hip"), ("ankle", "knee")], "limbs": [("knee", "hip"), ("ankle", "knee"),
                                                                    ("elbow", "shoulder"), ("wrist", "elbow")]}
    for name, links in limbs.items():
        chain = [(pair(child), pair(parent)) for child, parent in links]
        far = [p for p, _ in chain]
        joints = [j for p in far for j in p]
        mixed = [plain.copy() for _ in range(2)]
        for m, c in zip(mixed, (first, second), strict=True):
            m[:, joints] = c[:, joints]
        rows.append(row(f"two peaks on the {name}, sides by the oracle", best_of(mixed, crops, far)))
        rows.append(row(f"two peaks on the {name}, each joint after the one above it", chained(plain, first, second,
                                                                                               chain)))
    # which side of the body's up axis (pelvis -> neck) the right joints lie on when a person faces the camera,
    # from the labels; the plain decode's pelvis and neck (no pair) give the axis of each prediction
    pelvis, neck = skeleton.index("pelvis"), skeleton.index("neck")
    rights, lefts = [a for a, _ in pairs], [b for _, b in pairs]
    label_side = side_of(crops.gt[:, neck] - crops.gt[:, pelvis],
                         crops.gt[:, rights].mean(1) - crops.gt[:, lefts].mean(1))
    front_clear = crops.clear & crops.front
    front_side = 1.0 if np.mean(label_side[front_clear] > 0) > 0.5 else -1.0
    agree = float(np.mean(np.where(crops.front, front_side, -front_side)[crops.clear] == label_side[crops.clear]))
    up = plain_input[:, neck] - plain_input[:, pelvis]
    h, w = crops.maps.shape[-2:]
    peaks_input = peaks * np.array([est.cfg.input_size[1] / w, est.cfg.input_size[0] / h])  # offsets only

    def sided(front: np.ndarray) -> np.ndarray:
        right = by_body_axis(peaks_input, up, np.where(front, front_side, -front_side))
        return to_image(with_sides(crops.maps, pairs, parts, right))

    rows.append(row("two peaks, sides by the labelled facing", sided(crops.front)))
    if crops.facing is not None:
        rows.append(row("two peaks, sides by the network's facing map", sided(crops.facing >= 0.5)))
    rng = np.random.default_rng(args.seed)
    for p in SIMULATED:
        rows.append(row(f"two peaks, a facing right {p:.0%} of the time", sided(np.where(rng.random(n) < p,
                                                                                        crops.front, ~crops.front))))
    facing_acc = ("no facing map" if crops.facing is None else
                  f"the facing map right on {np.mean(((crops.facing >= 0.5) == crops.front)[crops.clear]):.3f} of them")
    lines = [f"# What telling left from right is worth: {args.model} (`python -m benchmarks.left_right`)", "",
             *([args.about, ""] if args.about else []),
             f"{n} test instances of {args.data} ({int(crops.clear.sum())} not side on: {facing_acc}); decode "
             f"{decode.model_dump(mode='json')}. Two peaks: a pair's union map, peaks nearer than {args.radius} "
             f"sigmas one spot, a second under {args.rel} of the first none. Sides by a facing: the right joints on "
             f"the side of the pelvis-neck axis they lie on for a person facing the camera (the labels agree on "
             f"{agree:.3f} of the instances not side on). Simulated facings flip the label at random (seed "
             f"{args.seed}). Collapsed: a pair's joints predicted closer than 0.3x their true distance; swapped: of "
             f"the rest, nearer the truth swapped (`evaluate`'s lr.*).", "",
             "| sides from | PCK@0.2 | PCK@0.5 | PCK@0.8 | OKS AP | AP75 | pairs collapsed | swapped |",
             "|---|---|---|---|---|---|---|---|", *rows]
    publish(args.out, lines)


if __name__ == "__main__":
    main()
