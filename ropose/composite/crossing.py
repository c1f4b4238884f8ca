"""Sequences for the tracker: a second moving robot crossing the first one's, leaving the view and coming back.

The simulator renders one arm per scene, so a tracker would never have to tell two apart. Here a
composited sequence gets a second arm, cut frame by frame from another green-screen sequence (or the
same one, half a sequence later, when there is only one) and pasted with the composite stage's own
`paste`: it sweeps across the image and back, passing in front of the first arm in one split and
behind it in the next, and beyond both image borders (it leaves and re-enters). Occlusion is labelled
as `paste` labels it: covered keypoints OCCLUDED, boxes shrunk to what stays visible, an instance
with no pixel left absent from that frame. Its instance id is the same in every frame, so the labels
carry ground-truth track ids.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import Field

from ropose import __version__
from ropose.composite.clutter import Placement, cut_instance, paste
from ropose.dataset.frame import SplitReader
from ropose.dataset.schema import MANIFEST_FILE, METADATA_FILE, DatasetMetadata
from ropose.dataset.writer import SplitWriter
from ropose.errors import DataError
from ropose.fingerprint import combine
from ropose.io import read_model
from ropose.structures import Category, FrameLabel, Interval, Strict

GENERATOR = "ropose.composite.crossing"


class CrossingConfig(Strict):
    """`params.yaml: crossings`."""

    sequences: int = Field(2, ge=0, description="cross_k splits written (front and behind alternate)")
    scale: Interval = Field((0.8, 1.0), description="the second arm's size against its own render")
    sweeps: float = Field(1.0, gt=0, description="left-right-left sweeps over a sequence")
    margin: float = Field(0.35, ge=0, description="how far beyond each border (x image width) a sweep reaches")
    seed: int = 0

    def fingerprint(self) -> str:
        return combine(GENERATOR, self.model_dump_json())


@dataclass(frozen=True)
class Pair:
    """Which composited sequence is the base and which green-screen one (and how far ahead) gives the arm."""

    base: SplitReader
    source: SplitReader
    offset: int
    front: bool


def pairs(composited: list[SplitReader], greenscreen: dict[str, SplitReader], count: int) -> list[Pair]:
    """cross_k: base seq k (mod n), arm from seq k + 1 (mod n); with one sequence, itself half a sequence on."""
    if not composited:
        return []
    out = []
    for k in range(count):
        base = composited[k % len(composited)]
        name = composited[(k + 1) % len(composited)].root.name
        if name not in greenscreen:
            raise DataError(base.root.parent, f"no green-screen split {name} to cut the second arm from")
        cam = base.cameras[0]
        offset = len(base.indices(cam)) // 2 if len(composited) == 1 else 0
        out.append(Pair(base, greenscreen[name], offset, front=k % 2 == 0))
    return out


def sweep_x(t: int, frames: int, width: int, cfg: CrossingConfig) -> float:
    """The pasted arm's centre column at frame t: a triangle wave from beyond the left border to beyond the
    right one and back, ``sweeps`` times over the sequence."""
    phase = (t / max(frames - 1, 1)) * cfg.sweeps % 1.0
    tri = 1.0 - abs(2.0 * phase - 1.0)  # 0 -> 1 -> 0
    lo, hi = -cfg.margin * width, (1.0 + cfg.margin) * width
    return lo + (hi - lo) * tri


def crossing_frame(pair: Pair, t: int, frames: int, scale: float, cfg: CrossingConfig, pasted_id: int, name: str
                   ) -> tuple[np.ndarray, np.ndarray, FrameLabel]:
    """Frame t of a crossing: the base frame with the other arm pasted at its place in the sweep."""
    cam = pair.base.cameras[0]
    base = pair.base.frame(cam, pair.base.indices(cam)[t])
    image, mask = base.rgb(), base.mask()
    if mask is None:
        raise DataError(base.image_path, "the crossing needs the base sequence's instance masks")
    src_cam = pair.source.cameras[0]
    src_indices = pair.source.indices(src_cam)
    src = pair.source.frame(src_cam, src_indices[(t + pair.offset) % len(src_indices)])
    label = base.label.model_copy(update={"sequence": name})
    robots = [i for i in src.label.instances_of(Category.ROBOT) if i.box is not None]
    src_mask = src.mask()
    if not robots or src_mask is None:
        return image, mask, label
    cut = cut_instance(src.rgb(), src_mask, robots[0], f"{pair.source.root.name}/{src.label.frame}")
    if cut is None:
        return image, mask, label
    cx = sweep_x(t, frames, mask.shape[1], cfg)
    ch, cw = cut.alpha.shape
    # the arm's bottom row stays where its render had it: it stands on the same floor line, scaled
    bottom = robots[0].box.y0 + ch  # type: ignore[union-attr]
    placement = Placement(scale, cx - cw * scale / 2, bottom - ch * scale, pair.front)
    # the crossing arm keeps one id over the sequence (ids are track ids); an arm with no pixels on this frame
    # (past the border, hidden) is left out and leaves every other id alone
    return paste(image, mask, label, cut, placement, instance_id=pasted_id)


def write_crossing(pair: Pair, out: Path, cfg: CrossingConfig, k: int) -> int:
    """The split ``out`` (rewritten unless a finished one of these settings is there); its frame count."""
    rng = np.random.default_rng([cfg.seed, k])
    scale = float(rng.uniform(*cfg.scale))
    cam = pair.base.cameras[0]
    frames = len(pair.base.indices(cam))
    meta = crossing_metadata(pair, cfg, k)
    finished = (out / MANIFEST_FILE).is_file() and (out / METADATA_FILE).is_file()
    if finished and read_model(out / METADATA_FILE, DatasetMetadata).config_hash == meta.config_hash:
        return frames
    if out.exists():
        shutil.rmtree(out)
    writer = SplitWriter(out, meta)
    writer.write_metadata()
    pasted_id = 1 + max((i.instance_id for f in pair.base for i in f.label.instances), default=0)
    labels = []
    for t in range(frames):
        image, mask, label = crossing_frame(pair, t, frames, scale, cfg, pasted_id, f"cross_{k}")
        writer.write_frame(label, image, mask)
        labels.append(label)
    writer.write_manifest(labels)
    return frames


def crossing_metadata(pair: Pair, cfg: CrossingConfig, k: int) -> DatasetMetadata:
    base = pair.base.metadata
    cam = pair.base.cameras[0]
    return base.model_copy(update={
        "generator": GENERATOR, "generator_version": __version__, "seed": cfg.seed,
        "cameras": {cam: base.cameras[cam]},
        "config_hash": combine(base.config_hash or "", pair.source.metadata.config_hash or "", cfg.fingerprint(),
                               str(k)),
        "settings": {**base.settings, "split": f"cross_{k}", "crossing": {
            **cfg.model_dump(mode="json"), "base": pair.base.root.name, "source": pair.source.root.name,
            "offset": pair.offset, "front": pair.front}}})
