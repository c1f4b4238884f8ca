"""Mined frames written as a dataset split in the project's format, every label with its provenance, so the
detector's own data loader trains on them and a person can look at what the system taught itself.

The split is written into a temporary folder and moved into place at the end: an interrupted run never
leaves a half-written split that looks complete. A user's video has no known camera: the intrinsics
are a placeholder (focal length = the image's longer side, the centre) and the camera pose the
identity, both flagged in the metadata's settings; the detector reads neither.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import numpy as np

from ropose import __version__
from ropose.dataset.schema import DatasetMetadata
from ropose.dataset.writer import SplitWriter, frame_paths
from ropose.finetune.mine import MinedFrame, MinedInstance
from ropose.skeleton import get_skeleton
from ropose.structures import CameraIntrinsics, FrameLabel, InstanceLabel, KeypointLabel, Pose, Visibility
from ropose.track.descriptor import visible_joints

GENERATOR = "ropose.finetune"
IDENTITY = Pose(rotation=[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translation=[0.0, 0.0, 0.0])


def placeholder_intrinsics(width: int, height: int) -> CameraIntrinsics:
    f = float(max(width, height))
    return CameraIntrinsics(width=width, height=height, fx=f, fy=f, cx=(width - 1) / 2, cy=(height - 1) / 2)


def camera_name(stream: str) -> str:
    """A stream as a camera folder name (a dataset's camera, a video's index)."""
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in f"s_{stream}")


def _keypoints(inst: MinedInstance, skeletons: dict[str, str], min_score: float) -> list[KeypointLabel]:
    if inst.category not in skeletons or not len(inst.keypoints):
        return []
    names = get_skeleton(skeletons[inst.category]).keypoints
    seen = visible_joints(inst.keypoints[None], min_score)[0]  # a NaN coordinate is not seen, whatever its score
    uv = np.nan_to_num(inst.keypoints[:, :2])
    return [KeypointLabel(name=n, u=float(x), v=float(y), visibility=Visibility.VISIBLE if s else Visibility.OUTSIDE)
            for n, (x, y), s in zip(names, uv, seen, strict=True)]


def frame_label(frame: MinedFrame, frame_index: int, skeletons: dict[str, str], min_score: float,
                lineage: dict[str, Any]) -> FrameLabel:
    image, _ = frame_paths(frame_index, with_mask=False)
    instances = [InstanceLabel(instance_id=k + 1, category=i.category, model="mined",
                               skeleton=skeletons[i.category], box=i.box,
                               keypoints=_keypoints(i, skeletons, min_score))
                 for k, i in enumerate(frame.instances)]
    provenance = {"source": frame.stream, "frame": frame.name, "index": frame.index, **lineage,
                  "instances": [{"rule": i.rule, "score": round(i.score, 4), "joints": i.joints}
                                for i in frame.instances]}
    return FrameLabel(frame=frame_index, camera=camera_name(frame.stream), image=image, sequence=frame.stream,
                      camera_pose=IDENTITY, instances=instances, provenance=provenance)


def write_mined(frames: list[MinedFrame], out: Path, robot_type: str, skeletons: dict[str, str], min_score: float,
                lineage: dict[str, Any], config_hash: str) -> int:
    """Write ``frames`` as the split ``out`` (replacing what is there); the frames written. ``skeletons``:
    every category's skeleton name (a category without one is refused by name)."""
    missing = sorted({i.category for f in frames for i in f.instances} - set(skeletons))
    if missing:
        raise ValueError(f"write_mined: no skeleton named for {missing} (known: {sorted(skeletons)})")
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    cameras = {camera_name(f.stream): placeholder_intrinsics(f.image.shape[1], f.image.shape[0]) for f in frames}
    meta = DatasetMetadata(robot_type=robot_type, simulated=False, greenscreened=False, generator=GENERATOR,
                           generator_version=__version__, cameras=cameras or {"none": placeholder_intrinsics(1, 1)},
                           skeletons=skeletons, occlusion_labelled=False, config_hash=config_hash,
                           settings={**lineage, "intrinsics": "placeholder", "camera_pose": "unknown"})
    writer = SplitWriter(tmp, meta)
    writer.write_metadata()
    labels = []
    for k, f in enumerate(frames):
        label = frame_label(f, k, skeletons, min_score, lineage)
        writer.write_frame(label, f.image, None)
        labels.append(label)
    writer.write_manifest(labels)
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)
    return len(frames)
