"""Training and evaluation samples: one instance per item, cropped, augmented and turned into targets.

The index holds labels only; images are read in `__getitem__`, so the dataset is cheap to copy
into DataLoader workers. Every item carries the crop's affine matrix, so a prediction in input
pixels maps back to the image exactly (`CropTransform.to_image`).

Augmentation is deterministic: item i of epoch e draws from ``default_rng([seed, e, i])``,
whatever worker loads it. Call `set_epoch` before iterating a DataLoader; workers copy the
dataset when an epoch starts, so with ``persistent_workers=True`` they would keep the old epoch.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import torch

from ropose.composite.photometric import apply_photometric
from ropose.dataset.cache import FrameCache
from ropose.dataset.frame import Frame, SplitReader
from ropose.errors import DataError, RoposeError
from ropose.pose.config import PoseDataConfig
from ropose.pose.crop import (
    CropTransform,
    augmented_transform,
    crop_transform,
    enlarge_box,
    flip_keypoints,
    input_to_heatmap,
    keypoint_box,
)
from ropose.pose.targets import facing_cosine, facing_target, pose_targets
from ropose.skeleton import Skeleton
from ropose.structures import Box, Category, FrameKey, InstanceLabel, Visibility

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)
PERSON_REFERENCE = (("left_shoulder", "right_hip"), ("right_shoulder", "left_hip"))  # the torso's diagonals

InstanceRef = tuple[int, str, int, int]  # reader index, camera, frame index, position in label.instances


def in_image_count(instance: InstanceLabel) -> int:
    return int((instance.visibility() != Visibility.OUTSIDE).sum())


class InstanceIndex(NamedTuple):
    refs: list[InstanceRef]
    frames: dict[FrameKey, Frame]  # the labels of the frames the refs point into, read once
    skipped: int  # instances of the category with fewer than min_visible joints in the image (or no box)


def index_instances(
    readers: Sequence[SplitReader], category: Category | str, min_visible: int = 2
) -> list[InstanceRef]:
    """Every instance of ``category`` with at least ``min_visible`` joints in the image (labels only)."""
    return index_frames(readers, category, min_visible).refs


def index_frames(readers: Sequence[SplitReader], category: Category | str, min_visible: int = 2) -> InstanceIndex:
    """`index_instances` with the frames (labels) they were found in, read once, and the count left out."""
    category = Category(category)
    out: list[InstanceRef] = []
    frames: dict[FrameKey, Frame] = {}
    skipped = 0
    for r, reader in enumerate(readers):
        for camera in reader.cameras:
            size = reader.metadata.cameras[camera]
            for index in reader.indices(camera):
                frame = reader.frame(camera, index)
                refs, mine = [], 0
                for pos, inst in enumerate(frame.label.instances):
                    if inst.category != category:
                        continue
                    mine += 1
                    if in_image_count(inst) >= min_visible and keypoint_box(inst, size.width, size.height) is not None:
                        refs.append((r, camera, index, pos))
                skipped += mine - len(refs)
                if refs:
                    out += refs
                    frames[(r, camera, index)] = frame
    if not out:
        folders = ", ".join(str(r.root) for r in readers) or "(no folders)"
        raise RoposeError(f"no usable {category} instances (>= {min_visible} joints in the image) in: {folders}")
    return InstanceIndex(out, frames, skipped)


def reference_length(instance: InstanceLabel, category: Category, skeleton: Skeleton, width: int,
                     height: int) -> float:
    """PCK's reference length in image pixels: J0-J1 for a robot; for a person the torso, the longer of its
    two diagonals (shoulder to the other side's hip: unlike the shoulder width it keeps its length when the
    person is seen from the side). The box diagonal where either end is not a real projection (`_projected`:
    outside the image and behind the camera)."""
    names = skeleton.keypoints
    if category == Category.PERSON:
        pairs = [(names.index(a), names.index(b)) for a, b in PERSON_REFERENCE if a in names and b in names]
    else:
        pairs = [(0, 1)] if len(names) >= 2 else []
    uv = instance.uv()
    lengths = [float(np.linalg.norm(uv[a] - uv[b])) for a, b in pairs
               if _projected(instance, a) and _projected(instance, b)]
    length = max((v for v in lengths if math.isfinite(v)), default=0.0)
    if length > 0:
        return length
    box = instance.box or keypoint_box(instance, width, height)
    return 0.0 if box is None else math.hypot(box.width, box.height)


def _projected(instance: InstanceLabel, i: int) -> bool:
    """Whether keypoint i's 2D label is a real projection: in the image, in front of the camera, or, for an
    instance with no 3D of its own (a robot composite pasted in: only its 2D label is true), a finite one."""
    kp = instance.keypoints[i]
    if kp.visibility != Visibility.OUTSIDE:
        return True
    if kp.camera is not None:
        return kp.camera[2] > 0
    return math.isfinite(kp.u) and math.isfinite(kp.v)


def normalise(rgb: np.ndarray) -> torch.Tensor:
    """uint8 (H, W, 3) -> float32 (3, H, W), ImageNet mean/std normalised."""
    x = (rgb.astype(np.float32) / np.float32(255.0) - IMAGENET_MEAN) / IMAGENET_STD
    return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))


def inside_input(uv: np.ndarray, input_size: tuple[int, int]) -> np.ndarray:
    """(N,) bool: the point lies on the input's pixels (centre convention: [-0.5, W - 0.5))."""
    h, w = input_size
    x, y = uv[:, 0], uv[:, 1]
    return np.isfinite(uv).all(axis=1) & (x >= -0.5) & (x < w - 0.5) & (y >= -0.5) & (y < h - 0.5)


class PoseDataset(torch.utils.data.Dataset):
    """One cropped instance per item; ``train`` switches augmentation and photometric effects on."""

    def __init__(self, readers: Sequence[SplitReader], cfg: PoseDataConfig, skeleton: Skeleton, train: bool,
                 seed: int) -> None:
        self.readers = list(readers)
        self.cfg = cfg
        self.skeleton = skeleton
        self.train = train
        self.seed = seed
        self.epoch = 0
        self.category = Category(cfg.category)
        for reader in self.readers:
            name = self.category.value
            labelled = reader.metadata.skeletons.get(name, skeleton.name)
            if labelled != skeleton.name:
                raise DataError(reader.root, f"metadata.skeletons.{name}: the data's {name} instances are labelled "
                                f"'{labelled}', this network's skeleton is '{skeleton.name}'")
        # the labels stay in memory: an item must not re-read its frame's JSON
        self.index, self.frames, self.skipped = index_frames(self.readers, self.category, cfg.min_visible)
        self.cache = FrameCache()
        self.boxes: list[Box] | None = None  # detector boxes replacing the labels' boxes, aligned with index
        self.facing = _joint_indices(skeleton, cfg.facing_joints) if cfg.facing_map else None

    def with_boxes(self, boxes: Sequence[Box | None]) -> PoseDataset:
        """A copy that crops the given boxes (one per item, e.g. the detector's), unaugmented; items
        without a box are left out."""
        if len(boxes) != len(self.index):
            raise ValueError(f"{len(boxes)} boxes for {len(self.index)} instances")
        out = copy.copy(self)
        out.train = False
        out.index = [ref for ref, b in zip(self.index, boxes, strict=True) if b is not None]
        out.boxes = [b for b in boxes if b is not None]
        return out

    def preload(self, max_bytes: int, threads: int = 2) -> bool:
        """Decode every frame into memory once if they fit in ``max_bytes`` (see `FrameCache`); call it
        before a DataLoader starts its workers. With ``skip_unreadable`` the frames whose image cannot be
        read are found here (decoded once, if they did not fit) and left out (``unreadable``); without it
        a preload stops at the first, naming it, before epoch 0."""
        keys = {(r, c, i) for r, c, i, _ in self.index}
        loaded = self.cache.load(self.readers, keys, max_bytes, threads, skip_unreadable=self.cfg.skip_unreadable)
        if self.cfg.skip_unreadable:
            bad = self.cache.unreadable if loaded else self.cache.scan(self.readers, keys, threads)
            self.index = [ref for ref in self.index if ref[:3] not in bad]
            if not self.index:
                raise RoposeError(f"every frame of {', '.join(str(r.root) for r in self.readers)} is unreadable")
        return loaded

    @property
    def unreadable(self) -> dict[FrameKey, str]:
        """Frames left out because their image could not be read (``skip_unreadable``), with the error."""
        return self.cache.unreadable

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.index)

    def _maps(self, keypoints: np.ndarray, visibility: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
        """The joint maps (and background) of input-pixel keypoints in channel order, and which joints have one."""
        cfg = self.cfg
        valid = (visibility != Visibility.OUTSIDE) & inside_input(keypoints, cfg.input_size)
        # a joint off the input has no target; its coordinates must still be finite for the maps
        on_map = input_to_heatmap(keypoints, cfg.stride)
        points = np.where(valid[:, None], on_map, 0.0)
        # the background map's segments run to every projected joint, on the crop or not: a link cut by the
        # image border or the crop is still robot up to the edge
        drawn = np.isfinite(on_map).all(axis=1)
        chain = (torch.from_numpy(np.where(drawn[:, None], on_map, 0.0)).float(), torch.from_numpy(drawn))
        target = pose_targets(torch.from_numpy(points).float(), torch.from_numpy(valid), self.skeleton.edges,
                              cfg.heatmap_size, cfg.sigma, cfg.background_map, chain)
        return target, valid

    def _instance(self, i: int) -> tuple[np.ndarray, InstanceLabel, int, int]:
        r, camera, frame_index, pos = self.index[i]
        frame = self.frames[(r, camera, frame_index)]
        inst = frame.label.instances[pos]
        if len(inst.keypoints) != self.skeleton.num_keypoints:
            raise DataError(frame.image_path, f"instance {inst.instance_id} has {len(inst.keypoints)} keypoints, "
                            f"skeleton {self.skeleton.name} has {self.skeleton.num_keypoints}")
        cached = self.cache.get((r, camera, frame_index))
        rgb = cached if cached is not None else frame.rgb()
        return rgb, inst, frame.intrinsics.width, frame.intrinsics.height

    def transform(self, inst: InstanceLabel, width: int, height: int,
                  rng: np.random.Generator | None, given: Box | None = None) -> tuple[CropTransform, bool]:
        """The crop of one instance: the enlarged keypoint box, augmented when an rng is given, or
        the enlarged ``given`` box (a detector's)."""
        if given is not None:
            return crop_transform(enlarge_box(given, self.cfg.detection_enlarge, width, height),
                                  self.cfg.input_size), False
        box = keypoint_box(inst, width, height)
        if box is None:  # the index only holds instances with a box
            raise RoposeError(f"instance {inst.instance_id} has no box to crop")
        if rng is None:
            return crop_transform(enlarge_box(box, self.cfg.box_enlarge, width, height), self.cfg.input_size), False
        uv = inst.uv()
        inside = (inst.visibility() != Visibility.OUTSIDE) & np.isfinite(uv).all(axis=1)
        return augmented_transform(enlarge_box(box, self.cfg.box_enlarge, width, height), self.cfg.input_size, rng,
                                   self.cfg.augment, points=uv[inside], enlarge=self.cfg.box_enlarge)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor | int | float]:
        cfg = self.cfg
        rgb, inst, width, height = self._instance(i)
        rng = np.random.default_rng([self.seed, self.epoch, i]) if self.train else None
        tf, flipped = self.transform(inst, width, height, rng, self.boxes[i] if self.boxes is not None else None)
        crop = tf.warp(rgb)
        if rng is not None and cfg.photometric is not None:
            crop, _ = apply_photometric(crop, rng, cfg.photometric)
        keypoints, visibility = tf.to_input(inst.uv()), inst.visibility()
        if flipped:
            keypoints, visibility = flip_keypoints(keypoints, visibility, self.skeleton)
        channels, facing, maps = (keypoints, visibility), {}, []  # channels: in the network's order
        if self.facing is not None:  # a mirror or a turn keeps a front a front: no change under augmentation
            cos = facing_cosine(_camera_joints(inst), self.facing)
            value, weight = facing_target(cos, cfg.facing_margin)
            facing = {"facing_weight": torch.tensor(weight, dtype=torch.float32)}
            maps = [torch.full((1, *cfg.heatmap_size), value)]
            if cfg.sides == "viewer" and cos is not None and cos < 0:  # the back turned: the viewer's sides swap
                channels = flip_keypoints(keypoints, visibility, self.skeleton)
        target, valid = self._maps(*channels)
        target = torch.cat([target, *maps])
        return {
            **facing,
            "image": normalise(crop),
            "target": target,
            "target_weight": torch.from_numpy(valid.astype(np.float32)),
            "keypoints": torch.from_numpy(keypoints.astype(np.float64)),
            "visibility": torch.from_numpy(visibility.astype(np.int64)),
            "matrix": torch.tensor(tf.matrix, dtype=torch.float64),
            "crop_size": torch.tensor(tf.crop_size, dtype=torch.float64),
            "ref_length": reference_length(inst, self.category, self.skeleton, width, height),
            "flipped": flipped,
            "index": i,
        }


def _joint_indices(skeleton: Skeleton, names: tuple[str, ...] | None) -> tuple[int, int, int, int]:
    missing = [n for n in names or () if n not in skeleton.keypoints]
    if names is None or len(names) != 4 or missing:
        raise RoposeError(f"facing_joints {names}: four joints of skeleton '{skeleton.name}' are needed "
                          f"(not found: {missing})")
    a, b, c, d = (skeleton.index(n) for n in names)
    return a, b, c, d


def _camera_joints(inst: InstanceLabel) -> np.ndarray | None:
    """(K, 3) camera-frame joints, or None where the label has none (a pasted robot, a real recording)."""
    if any(k.camera is None for k in inst.keypoints):
        return None
    return inst.joints_camera()
