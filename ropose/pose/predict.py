"""Running a trained keypoint network: on a dataset's crops (validation, evaluation) and on plain
images with boxes (`PoseEstimator`, what calibration, tracking and the streaming app use).

Both paths crop, normalise, run the network (bf16 + channels_last where supported, test-time views
averaged) and decode the same way, so a box given to `PoseEstimator.predict` yields the keypoints
the evaluation measures for it.
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ropose.instances import Instances
from ropose.pose.config import DecodeConfig, PoseModelConfig
from ropose.pose.crop import crop_transform, enlarge_box
from ropose.pose.data import normalise
from ropose.pose.decode import decode_heatmaps
from ropose.pose.loss import heatmap_loss
from ropose.pose.model import PoseCard, load_pose_checkpoint, pose_model_from_state
from ropose.runtime import EXPORTED_RUNTIMES, autocast, bf16_supported, resolve_device, resolve_runtime
from ropose.shipped import POSE_ROBOT, shipped_model
from ropose.structures import Box

View = tuple[int, ...]  # the input dims a test-time view flips (`DecodeConfig.views`)


def input_to_image(coords: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor:
    """Map (B,K,2) network-input points back to image pixels through each sample's (B,2,3) affine."""
    a, t = matrix[:, :, :2].double(), matrix[:, :, 2].double()
    return torch.linalg.solve(a, (coords.double() - t[:, None, :]).transpose(1, 2)).transpose(1, 2)


def weights_dtype(model: nn.Module) -> torch.dtype:
    return next((p.dtype for p in model.parameters()), torch.float32)


@torch.no_grad()
def forward_maps(model: nn.Module, x: torch.Tensor, device: torch.device, bf16: bool, flipped: View = (),
                 flip_permutation: Sequence[int] | None = None) -> torch.Tensor:
    """The network's float32 maps of a batch; ``flipped``: of the inputs flipped along those dims, flipped
    back. No shift is needed after a flip: map pixel j and input pixel x flip together (decode.py's
    convention). A left-right mirror swaps left and right joints: ``flip_permutation`` (the skeleton's)
    puts each joint's map back in its channel; a robot's chain has no pairs to swap."""
    x = x.flip(flipped) if flipped else x
    if weights_dtype(model) == torch.bfloat16:  # an inference copy in bf16: no per-call weight casts
        out = model(x.to(torch.bfloat16))
    else:
        with autocast(device, bf16):
            out = model(x)
    out = out.float()
    if not flipped:
        return out
    out = out.flip(flipped)
    if flip_permutation is not None and len(flipped) % 2:  # a mirror, not a turn
        k = len(flip_permutation)
        out = torch.cat([out[:, list(flip_permutation)], out[:, k:]], dim=1)
    return out


@torch.no_grad()
def view_maps(model: nn.Module, x: torch.Tensor, device: torch.device, bf16: bool, views: Iterable[tuple[View, ...]],
              joints: int, flip_permutation: Sequence[int] | None = None
              ) -> tuple[dict[tuple[View, ...], torch.Tensor], torch.Tensor]:
    """Per set of views, the joint maps (B, K, h, w) averaged over its views (each view runs once), and the
    plain view's maps with the background."""
    views = set(views)
    heat = {(): forward_maps(model, x, device, bf16)}
    for flipped in sorted({f for v in views for f in v} - {()}):
        heat[flipped] = forward_maps(model, x, device, bf16, flipped, flip_permutation)
    return {v: torch.stack([heat[f][:, :joints] for f in v]).mean(0).cpu() for v in views}, heat[()]


def to_body_sides(maps: dict[tuple[View, ...], torch.Tensor], plain: torch.Tensor,
                  flip_permutation: Sequence[int]) -> dict[tuple[View, ...], torch.Tensor]:
    """A viewer-sided network's joint maps in the body's channels: swapped where its facing map (the last of
    ``plain``, averaged) says the person turns their back."""
    back = (plain[:, -1].mean(dim=(1, 2)) < 0.5).cpu()
    perm = list(flip_permutation)
    return {v: torch.where(back[:, None, None, None], m[:, perm], m) for v, m in maps.items()}


@torch.no_grad()
def predict_batches(model: nn.Module, loader: Iterable[dict[str, torch.Tensor]], device: torch.device, bf16: bool,
                    channels_last: bool, decodes: dict[str, DecodeConfig], input_size: tuple[int, int],
                    flip_permutation: Sequence[int] | None = None, viewer_sides: bool = False
                    ) -> dict[str, np.ndarray]:
    """Run the model once over a `PoseDataset` loader and decode with every given method.

    Returns ground truth and, per method name, predictions in image pixels (``pred/<name>``,
    ``score/<name>``), plus the mean loss.
    """
    model.eval()
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("gt", "valid", "ref", "index")}
    for name in decodes:
        out[f"pred/{name}"], out[f"score/{name}"] = [], []
    losses = []
    views = {d.views() for d in decodes.values()}
    for batch in loader:
        x = batch["image"].to(device)
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        k = batch["keypoints"].shape[1]  # joint maps only, not the background
        maps, plain = view_maps(model, x, device, bf16, views, k, flip_permutation)
        if viewer_sides and flip_permutation is not None:
            maps = to_body_sides(maps, plain, flip_permutation)
        facing = batch.get("facing_weight")
        losses.append(float(heatmap_loss(plain, batch["target"].to(device), batch["target_weight"].to(device),
                                         facing_weight=None if facing is None else facing.to(device))))
        if facing is not None:  # the last map: the plain view's mean, and what the label says
            out.setdefault("facing", []).append(plain[:, -1].mean(dim=(1, 2)).cpu().numpy())
            out.setdefault("facing_target", []).append(batch["target"][:, -1, 0, 0].numpy())
            out.setdefault("facing_weight", []).append(facing.numpy())
        matrix = batch["matrix"]
        for name, decode in decodes.items():
            coords, scores, _ = decode_heatmaps(maps[decode.views()], decode, input_size,
                                                crop_sizes=batch["crop_size"])
            out[f"pred/{name}"].append(input_to_image(coords, matrix).numpy())
            out[f"score/{name}"].append(scores.numpy())
        out["gt"].append(input_to_image(batch["keypoints"], matrix).numpy())
        out["valid"].append((batch["visibility"] > 0).numpy())
        out["ref"].append(batch["ref_length"].numpy())
        out["index"].append(batch["index"].numpy())
    result = {k: np.concatenate(v) for k, v in out.items()}
    result["loss"] = np.array(float(np.mean(losses)) if losses else float("nan"))
    return result


def facing_accuracy(result: dict[str, np.ndarray]) -> dict[str, float]:
    """Of the instances not side on, the share whose facing map (mean over the map, cut at 0.5) says front or
    back as the label does; {} for a network without a facing map."""
    if "facing" not in result:
        return {}
    taught = result["facing_weight"] > 0
    right = (result["facing"][taught] > 0.5) == (result["facing_target"][taught] > 0.5)
    return {"facing.accuracy": float(right.mean()) if taught.any() else float("nan"),
            "facing.instances": float(taught.sum())}


@dataclass
class PoseEstimator:
    """A trained keypoint network with what it runs at (`PoseCard`: skeleton, crop, decoding). Load it once,
    then `predict` keypoints for the boxes of its category on plain RGB images of any size."""

    model: nn.Module
    cfg: PoseModelConfig
    card: PoseCard
    device: torch.device
    bf16: bool = True
    batch_size: int = 32
    flip_permutation: list[int] = field(init=False)  # the skeleton's left/right swap for mirrored views

    def __post_init__(self) -> None:
        self.flip_permutation = self.card.skeleton_def().flip_permutation()

    @classmethod
    def load(cls, path: Path | str | None = None, device: str = "auto", bf16: bool = True, batch_size: int = 32,
             decode: DecodeConfig | None = None, expected: PoseModelConfig | None = None,
             runtime: str = "torch") -> PoseEstimator:
        """``path`` None: the robot network that ships with the package (the person's:
        ``ropose.shipped.shipped_model("pose_person")``). ``decode`` overrides the model card's decoding (e.g. one
        view for a live stream); a checkpoint of another architecture than ``expected`` is refused by name.
        ``runtime`` "onnx" / "openvino": the network exported (to the user's cache) on first use, on ONNX Runtime
        (CPU, fp32) or OpenVINO (CPU; bf16 where ``bf16`` and the CPU has it); "auto": `resolve_runtime`."""
        path = shipped_model(POSE_ROBOT) if path is None else Path(path)
        state = load_pose_checkpoint(path, expected)
        model, cfg = pose_model_from_state(state)
        card = PoseCard.model_validate(state.get("card") or {})
        if decode is not None:
            card = card.model_copy(update={"decode": decode})
        runtime = resolve_runtime(runtime, device)
        if runtime in EXPORTED_RUNTIMES:
            from ropose.exported import onnx_pose_model

            low = bf16 and bf16_supported(torch.device("cpu"))
            return cls(onnx_pose_model(model.eval(), cfg.input_size, path, runtime, low, cfg.num_joints), cfg, card,
                       torch.device("cpu"), False, batch_size)
        return cls.of(model, cfg, card, device, bf16, batch_size)

    @classmethod
    def of(cls, model: nn.Module, cfg: PoseModelConfig, card: PoseCard | None = None, device: str = "auto",
           bf16: bool = True, batch_size: int = 32) -> PoseEstimator:
        """A network in memory (e.g. an untrained baseline) as an estimator, moved to the device (channels_last:
        its inputs are made so too). With ``bf16`` on a CPU that has it, the estimator keeps its own bf16 copy
        of the weights: autocast would cast every weight on every call (1.2-1.6x slower at a live stream's
        batch sizes: docs/experiments.md), and the keypoints are the same to a hundredth of a pixel (median)."""
        dev = resolve_device(device)
        model = model.to(dev).to(memory_format=torch.channels_last)
        if bf16 and dev.type == "cpu" and bf16_supported(dev):
            model = copy.deepcopy(model).to(torch.bfloat16)
        return cls(model.eval(), cfg, card or PoseCard(), dev, bf16, batch_size)

    @property
    def category(self) -> str:
        return self.card.category

    def crop(self, image: np.ndarray, box: Box) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One box's network input (3, H, W), its (2, 3) image-to-input affine and crop size (w, h)."""
        h, w = image.shape[:2]
        tf = crop_transform(enlarge_box(box, self.card.detection_enlarge, w, h), self.cfg.input_size)
        return (normalise(tf.warp(image)), torch.tensor(tf.matrix, dtype=torch.float64),
                torch.tensor(tf.crop_size, dtype=torch.float64))

    def keypoints(self, images: Sequence[np.ndarray], boxes: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Per image, (N, K, 3) x, y, score in image pixels for its (N, 4) xyxy boxes; crops of all the images
        run through the network together, ``batch_size`` at a time."""
        per_image = [np.asarray(bs, dtype=np.float64).reshape(-1, 4) for bs in boxes]
        jobs = [(i, Box(x0=b[0], y0=b[1], x1=b[2], y1=b[3])) for i, bs in enumerate(per_image) for b in bs.tolist()]
        k = self.cfg.num_joints
        found = np.zeros((len(jobs), k, 3))
        decode = self.card.decode
        for start in range(0, len(jobs), self.batch_size):
            chunk = [self.crop(images[i], box) for i, box in jobs[start : start + self.batch_size]]
            x = torch.stack([c[0] for c in chunk]).to(self.device).contiguous(memory_format=torch.channels_last)
            maps, plain = view_maps(self.model, x, self.device, self.bf16, [decode.views()], k,
                                    self.flip_permutation)
            if self.cfg.sides == "viewer":
                maps = to_body_sides(maps, plain, self.flip_permutation)
            coords, scores, _ = decode_heatmaps(maps[decode.views()], decode, self.cfg.input_size,
                                                crop_sizes=torch.stack([c[2] for c in chunk]))
            uv = input_to_image(coords, torch.stack([c[1] for c in chunk])).numpy()
            found[start : start + len(chunk)] = np.concatenate([uv, scores.numpy()[..., None]], axis=2)
        counts = np.cumsum([0, *(len(b) for b in per_image)])
        return [found[a:b] for a, b in itertools.pairwise(counts)]

    def predict(self, images: Sequence[np.ndarray], instances: Sequence[Instances]) -> list[Instances]:
        """Per image, its instances of this model's category with keypoints (N, K, 3) filled in."""
        if len(images) != len(instances):
            raise ValueError(f"{len(images)} images but {len(instances)} sets of instances")
        mine = [inst.of(self.category) for inst in instances]
        return [m.with_keypoints(kp) for m, kp in zip(mine, self.keypoints(images, [m.boxes for m in mine]),
                                                         strict=True)]

    def predict_batches(self, loader: Iterable[dict[str, torch.Tensor]], decodes: dict[str, DecodeConfig]
                        ) -> dict[str, np.ndarray]:
        """A `PoseDataset` loader's crops, decoded with each method (see `predict_batches`)."""
        return predict_batches(self.model, loader, self.device, self.bf16, True, decodes,
                               self.cfg.input_size, self.flip_permutation, self.cfg.sides == "viewer")
