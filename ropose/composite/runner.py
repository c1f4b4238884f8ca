"""Composite simulated green-screen splits into training-ready ones, in worker processes.

Per frame: the foreground (from the exact instance mask, or the chroma key as on real
recordings), a background, other robots pasted behind or in front, then 2D photometric effects.
Every choice is seeded by (seed, split, camera[, frame]); a `seq_*` split keeps one background
and one clutter layout for all its frames (a video's scene does not change), with photometric
effects per frame. Resumable and atomic like the sim stage.
"""

from __future__ import annotations

import multiprocessing as mp
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from multiprocessing.pool import Pool
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from ropose import __version__
from ropose.composite.backgrounds import (
    BackgroundConfig,
    BackgroundSource,
    FolderBackgrounds,
    MixedBackgrounds,
    make_backgrounds,
)
from ropose.composite.camera_effects import CameraEffectsConfig, apply_backlight, apply_overexposure, blur_moving
from ropose.composite.chroma import (
    ChromaKeyConfig,
    check_key_keeps_foreground,
    composite_over,
    despill,
    key_alpha,
    mask_iou,
)
from ropose.composite.clutter import ClutterConfig, Cutout, cut_instance, paste, sample_placement
from ropose.composite.photometric import PhotometricConfig, apply_photometric
from ropose.dataset.reader import Frame, SplitReader, looks_like_split, open_split
from ropose.dataset.resume import SplitResult, check_writable, done_labels, prepare_split
from ropose.dataset.schema import METADATA_FILE, DatasetMetadata, mask_relpath, rgb_relpath
from ropose.dataset.writer import SplitWriter
from ropose.errors import ConfigError, DataError, RoposeError
from ropose.fingerprint import closure_hash, combine
from ropose.io import read_rgb
from ropose.lock import folder_lock
from ropose.structures import Box, Category, FrameLabel, Strict, Visibility

GENERATOR = "ropose.composite"
Progress = Callable[[Iterable[FrameLabel], int, str], Iterable[FrameLabel]]


class CompositeConfig(Strict):
    seed: int = 0
    workers: int = Field(default=2, ge=1)
    foreground: Literal["mask", "chroma"] = Field(default="mask", description="exact sim mask, or the chroma key")
    chroma: ChromaKeyConfig = ChromaKeyConfig()
    backgrounds: BackgroundConfig = BackgroundConfig()
    clutter: ClutterConfig = ClutterConfig()
    photometric: PhotometricConfig = PhotometricConfig()
    camera: CameraEffectsConfig = Field(default_factory=CameraEffectsConfig, description="over-exposure, "
                                        "backlight, motion blur (each off by default)")
    sheet_frames: int = Field(default=16, ge=1, description="frames per split on the contact sheet")

    def fingerprint(self) -> str:
        return combine(self.model_dump_json(exclude={"workers", "sheet_frames"}), closure_hash(__name__))


def _stream(seed: int, *names: str | int) -> np.random.Generator:
    parts = [seed, *(zlib.crc32(n.encode()) if isinstance(n, str) else n for n in names)]
    return np.random.default_rng(np.random.SeedSequence(parts))


# --- one frame -------------------------------------------------------------------------------------
def foreground(rgb: np.ndarray, mask: np.ndarray, cfg: CompositeConfig) -> tuple[np.ndarray, np.ndarray]:
    """Foreground pixels and alpha: the exact mask, or the chroma key (despilled) as on real footage."""
    if cfg.foreground == "mask":
        return rgb, (mask > 0).astype(np.float32)
    alpha = key_alpha(rgb, cfg.chroma)
    return (despill(rgb, alpha) if cfg.chroma.despill else rgb), alpha


SEQUENCE_CLUTTER_ID = 200  # a sequence's k-th pasted robot is id 200 + k in every frame: above any simulated one


def _cutouts(reader: SplitReader, camera: str, index: int, rng: np.random.Generator,
             cfg: CompositeConfig, sequence: bool = False) -> list[Cutout]:
    # a sequence draws its donors once for all its frames (the scene's stream): from every frame, so the draw
    # does not depend on which frame is being made; a random split's never from the frame itself
    indices = list(reader.indices(camera)) if sequence else [i for i in reader.indices(camera) if i != index]
    if not indices or rng.random() >= cfg.clutter.probability_for(reader.root.name):
        return []
    cuts = []
    for _ in range(int(rng.integers(cfg.clutter.count[0], cfg.clutter.count[1] + 1))):
        donor = reader.frame(camera, indices[int(rng.integers(len(indices)))])
        rgb = donor.rgb()
        mask = mask_of(donor, rgb, cfg)
        robot = next(i for i in donor.label.instances if i.category == Category.ROBOT)
        robot = robot.model_copy(update={"box": Box.from_mask(mask == robot.instance_id)})
        cut = cut_instance(rgb, mask, robot, f"{reader.root.name}/{camera}/{donor.label.frame}")
        if cut is not None:
            cuts.append(cut)
    return cuts


def mask_of(frame: Frame, rgb: np.ndarray, cfg: CompositeConfig) -> np.ndarray:
    """The frame's instance mask; a keyed recording without one (the original RoPose sets) gets
    the chroma key's foreground as the mask of its robot."""
    mask = frame.mask()
    if mask is not None:
        return mask
    if cfg.foreground != "chroma":
        raise DataError(frame.image_path, "no instance mask beside the image: use composite.foreground: chroma",
                        field="mask")
    robot = next((i for i in frame.label.instances if i.category == Category.ROBOT), None)
    keyed = key_alpha(rgb, cfg.chroma) >= 0.5
    return (keyed * (robot.instance_id if robot else 1)).astype(np.uint8)


def composite_frame(reader: SplitReader, frame: Frame, backgrounds: BackgroundSource,
                    cfg: CompositeConfig) -> tuple[np.ndarray, np.ndarray, FrameLabel]:
    split, cam, index = reader.root.name, frame.label.camera, frame.label.frame
    sequence = split.startswith("seq_")
    scene_rng = _stream(cfg.seed, split, cam) if sequence else _stream(cfg.seed, split, cam, index)
    frame_rng = _stream(cfg.seed, split, cam, index, 1)
    rgb = frame.rgb()
    mask = mask_of(frame, rgb, cfg)
    h, w = mask.shape
    fg, alpha = foreground(rgb, mask, cfg)
    effects_rng = _stream(cfg.seed, split, cam, index, 2)  # the camera effects' own: off, nothing else moves
    fg, alpha, effects = blur_moving(fg, alpha, mask, _velocities(reader, frame) if sequence and
                                     cfg.camera.motion_blur.p > 0 else {}, effects_rng, cfg.camera.motion_blur)
    image, bg_record = backgrounds.sample(scene_rng, w, h)
    label = frame.label.model_copy(update={
        "image": rgb_relpath(index), "mask": mask_relpath(index),
        "provenance": {**frame.label.provenance, "source": f"{split}/{cam}/{index}", "background": bg_record}})
    cuts = [(c, sample_placement(scene_rng, c, w, h, cfg.clutter), SEQUENCE_CLUTTER_ID + k if sequence else None)
            for k, c in enumerate(_cutouts(reader, cam, index, scene_rng, cfg, sequence))]
    for cut, place, ident in cuts:  # behind the frame's own instances: pasted into the background
        if not place.front:
            image, mask, label = paste(image, mask, label, cut, place, ident)
    image = composite_over(fg, alpha, image)
    for cut, place, ident in cuts:
        if place.front:
            image, mask, label = paste(image, mask, label, cut, place, ident)
    image, over = apply_overexposure(image, effects_rng, cfg.camera.overexposure)
    image, back = apply_backlight(image, effects_rng, cfg.camera.backlight, mask)
    effects |= over | back
    image, photo = apply_photometric(image, frame_rng, cfg.photometric)
    provenance = {**label.provenance, "photometric": photo} | ({"camera_effects": effects} if effects else {})
    label = label.model_copy(update={"provenance": provenance})
    return image, mask, label


def _velocities(reader: SplitReader, frame: Frame) -> dict[int, tuple[float, float]]:
    """Per instance of a sequence frame, its image velocity (px per frame): the mean move of its keypoints seen in
    the frames before and after it, halved (the central difference)."""
    cam, index = frame.label.camera, frame.label.frame
    indices = set(reader.indices(cam))
    if index - 1 not in indices or index + 1 not in indices:
        return {}
    before = {i.instance_id: i for i in reader.frame(cam, index - 1).label.instances}
    after = {i.instance_id: i for i in reader.frame(cam, index + 1).label.instances}
    out = {}
    for inst in frame.label.instances:
        if inst.instance_id not in before or inst.instance_id not in after:
            continue
        a, b = before[inst.instance_id], after[inst.instance_id]
        seen = (a.visibility() != Visibility.OUTSIDE) & (b.visibility() != Visibility.OUTSIDE)
        if seen.any():
            dx, dy = ((b.uv()[seen] - a.uv()[seen]) / 2).mean(axis=0)
            out[inst.instance_id] = (float(dx), float(dy))
    return out


# --- workers ---------------------------------------------------------------------------------------
@dataclass
class _Context:
    cfg: CompositeConfig
    backgrounds: BackgroundSource
    out_dir: Path
    readers: dict[Path, SplitReader]

    def reader(self, split_dir: Path) -> SplitReader:
        if split_dir not in self.readers:
            self.readers[split_dir] = open_split(split_dir)
        return self.readers[split_dir]


_ctx: _Context | None = None


def _init_worker(cfg: CompositeConfig, root: Path | None, out_dir: Path) -> None:
    global _ctx
    _ctx = _Context(cfg, make_backgrounds(cfg.backgrounds, root), out_dir, {})


def _task(args: tuple[Path, str, int]) -> FrameLabel:
    assert _ctx is not None, "worker used before its initializer ran"
    return _do_frame(_ctx, *args)


def _do_frame(ctx: _Context, split_dir: Path, camera: str, index: int) -> FrameLabel:
    reader = ctx.reader(split_dir)
    image, mask, label = composite_frame(reader, reader.frame(camera, index), ctx.backgrounds, ctx.cfg)
    SplitWriter(ctx.out_dir / split_dir.name).write_frame(label, image, mask)
    return label


# --- splits ------------------------------------------------------------------------------------------
def validate_backgrounds(source: BackgroundSource) -> None:
    """Read every user background once before any work: a corrupt file fails now, naming itself."""
    sources = source.sources if isinstance(source, MixedBackgrounds) else [source]
    for s in sources:
        if isinstance(s, FolderBackgrounds):
            for name in s.files:
                read_rgb(s.folder / name)


def check_split_names(clutter: ClutterConfig, splits: list[str]) -> None:
    """A split_probability key that names no input split would silently change nothing (a typo)."""
    unknown = sorted(set(clutter.split_probability) - set(splits))
    if unknown:
        raise ConfigError(f"composite.clutter.split_probability names splits {unknown} that the input does not "
                          f"have (it has {sorted(splits)}); remove them, or set it to {{}}")


def check_key(reader: SplitReader, cfg: CompositeConfig, frames: int = 3) -> None:
    """Key a few frames first: a green range that removes the robot fails before any output."""
    if cfg.foreground != "chroma":
        return
    for cam in reader.cameras:
        for index in reader.indices(cam)[:frames]:
            frame = reader.frame(cam, index)
            rgb = frame.rgb()
            expected = frame.mask()
            if expected is None:  # no mask: the robot at least fills part of its box
                expected = np.zeros(rgb.shape[:2], np.uint8)
                for inst in frame.label.instances:
                    if inst.box is not None:
                        b = inst.box
                        expected[int(b.y0) : int(b.y1), int(b.x0) : int(b.x1)] = 1
            check_key_keeps_foreground(key_alpha(rgb, cfg.chroma), expected > 0, str(frame.image_path),
                                       min_fraction=0.05 if frame.mask() is not None else 0.01, cfg=cfg.chroma)


def inputs_fingerprint(reader: SplitReader, backgrounds: BackgroundSource) -> str:
    """What a frame's draws depend on beyond the settings: the source split's frames (the clutter donors' pool:
    the simulator's hash leaves the split sizes out) and the user's background files (names and sizes)."""
    sources = backgrounds.sources if isinstance(backgrounds, MixedBackgrounds) else [backgrounds]
    files = [f"{s.folder.name}/{n}:{(s.folder / n).stat().st_size}" for s in sources
             if isinstance(s, FolderBackgrounds) for n in s.files]
    frames = [f"{c}:{len(reader.indices(c))}" for c in reader.cameras]
    return combine(*frames, *files)


def output_metadata(source: DatasetMetadata, cfg: CompositeConfig, split: str, inputs: str = "") -> DatasetMetadata:
    return source.model_copy(update={
        "greenscreened": False,
        "generator": GENERATOR,
        "generator_version": __version__,
        "seed": cfg.seed,
        "config_hash": combine(source.config_hash or "", cfg.fingerprint(), inputs),
        "settings": {**source.settings, "split": split, "composite": cfg.model_dump(mode="json", exclude={"workers"})},
    })


def input_splits(in_dir: Path) -> list[Path]:
    """The splits below ``in_dir``, or ``in_dir`` itself if it is one (e.g. an original RoPose set)."""
    if (in_dir / METADATA_FILE).is_file():
        return [in_dir]
    folders = sorted(p for p in in_dir.iterdir() if p.is_dir()) if in_dir.is_dir() else []
    for p in folders:
        if not (p / METADATA_FILE).is_file() and looks_like_split(p):
            raise DataError(p / METADATA_FILE, "file is missing: the folder holds camera folders of a split, but "
                            "it cannot be opened without its metadata (rerun the stage that wrote it)")
    splits = [p for p in folders if (p / METADATA_FILE).is_file()]
    if not splits:
        raise RoposeError(f"no dataset splits in {in_dir} (run the sim stage first)")
    return splits


def _no_progress(it: Iterable[FrameLabel], total: int, desc: str) -> Iterable[FrameLabel]:
    return it


def composite_dataset(cfg: CompositeConfig, in_dir: Path, out_dir: Path, root: Path | None = None,
                      progress: Progress = _no_progress) -> list[SplitResult]:
    """Composite every split of ``in_dir`` into ``out_dir/<split>``."""
    readers = [open_split(p) for p in input_splits(in_dir)]
    check_split_names(cfg.clutter, [r.root.name for r in readers])
    backgrounds = make_backgrounds(cfg.backgrounds, root)  # fails now on an empty or missing folder
    validate_backgrounds(backgrounds)
    for reader in readers:
        check_key(reader, cfg)
    check_writable(out_dir)
    with folder_lock(out_dir, "composite"):
        return _composite_all(cfg, backgrounds, readers, out_dir, root, progress)


def _composite_all(cfg: CompositeConfig, backgrounds: BackgroundSource, readers: list[SplitReader], out_dir: Path,
                   root: Path | None, progress: Progress) -> list[SplitResult]:
    ctx = _Context(cfg, backgrounds, out_dir, {r.root: r for r in readers})
    pool: Pool | None = None
    if cfg.workers > 1:
        pool = mp.get_context("spawn").Pool(cfg.workers, _init_worker, (cfg, root, out_dir))
    try:
        return [_composite_split(ctx, pool, reader, progress) for reader in readers]
    finally:
        if pool:
            pool.terminate()


def _composite_split(ctx: _Context, pool: Pool | None, reader: SplitReader,
                     progress: Progress) -> SplitResult:
    name = reader.root.name
    split_dir = ctx.out_dir / name
    metadata = output_metadata(reader.metadata, ctx.cfg, name, inputs_fingerprint(reader, ctx.backgrounds))
    n = max((max(reader.indices(c), default=-1) for c in reader.cameras), default=-1) + 1
    prepare_split(split_dir, metadata, n)
    labels: dict[tuple[str, int], FrameLabel] = {}
    todo = []
    for cam in reader.cameras:
        for index in reader.indices(cam):
            done = done_labels(split_dir, [cam], index)
            if done is None:
                todo.append((reader.root, cam, index))
            else:
                labels[(cam, index)] = done[0]
    reused = len(labels)
    it = pool.imap_unordered(_task, todo) if pool else (_do_frame(ctx, *t) for t in todo)
    for label in progress(it, len(todo), name):
        labels[(label.camera, label.frame)] = label
    ordered = [labels[k] for k in sorted(labels)]
    manifest = SplitWriter(split_dir, metadata).write_manifest(ordered)
    return SplitResult(name, split_dir, manifest, len(todo), reused)


# --- evidence ----------------------------------------------------------------------------------------
def chroma_agreement(reader: SplitReader, cfg: ChromaKeyConfig) -> dict[str, float]:
    """How well the chroma key matches the exact mask on green-screen frames (pooled IoU, worst frame)."""
    inter = union = 0
    worst = 1.0
    for frame in reader:
        key = key_alpha(frame.rgb(), cfg) >= 0.5
        mask = frame.mask()
        if mask is None:
            raise DataError(frame.image_path, "chroma agreement needs the instance mask", field="mask")
        truth = mask > 0
        inter += int(np.count_nonzero(key & truth))
        union += int(np.count_nonzero(key | truth))
        worst = min(worst, mask_iou(key, truth))
    return {"iou": inter / union if union else 1.0, "worst_frame_iou": worst, "frames": float(len(reader))}


def sample_frames(split_dir: Path, n: int) -> list[Frame]:
    reader = open_split(split_dir)
    frames = [reader.frame(c, i) for c in reader.cameras for i in reader.indices(c)]
    step = max(1, len(frames) // n)
    return frames[::step][:n]
