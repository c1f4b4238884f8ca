"""What `ropose run` writes: JSON lines, an annotated video (or images), a Rerun recording.

Each sink takes one `FrameResult` at a time and is closed once, also after an error or Ctrl-C, so what
was written so far stays usable: every JSON line is complete and flushed, the video's index is
written on release, the recording is flushed. The JSON lines are the application's record (one line
per frame: boxes, keypoints with scores, track ids, where each box came from, per-stage timings);
`records_to_instances` reads them back, which is how the evaluation scores what the command wrote.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Protocol

import cv2
import numpy as np

from ropose.app.overlay import AXIS_COLOURS, BaseFrame
from ropose.app.stream import FrameResult
from ropose.draw import _BOX_COLOURS, _pt
from ropose.errors import DataError
from ropose.instances import Instances
from ropose.io import json_safe
from ropose.skeleton import get_skeleton

CLASS_IDS = {"robot": 1, "person": 2}


class Sink(Protocol):
    def write(self, result: FrameResult) -> None: ...

    def close(self) -> None: ...


def frame_record(result: FrameResult) -> dict[str, Any]:
    """One frame as a JSON-lines record."""
    f = result.frame
    rec: dict[str, Any] = {"frame": f.index, "name": f.name, "stream": f.stream, "timestamp": f.timestamp}
    if f.error is not None:
        return {**rec, "error": f.error, "instances": []}
    size = result.size
    instances = []
    for category, inst in result.instances.items():
        origins = result.from_tracker.get(category, np.zeros(len(inst), bool))
        for item, tracked in zip(inst.to_json(), origins.tolist(), strict=True):
            if item.get("keypoints") == []:  # a category without a pose network: boxes only
                item.pop("keypoints")
            instances.append({**item, "source": "tracker" if tracked else "detector"})
    return {**rec, "width": size[0] if size else None, "height": size[1] if size else None,
            "detected": result.detected, "instances": instances,
            "ms": {k: round(v * 1000, 3) for k, v in result.seconds.items()}}


@dataclass
class JsonLinesSink:
    """One line per frame, flushed as written: a stream cut short leaves a valid file."""

    path: Path
    handle: IO[str] = field(init=False)

    def __post_init__(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.handle = self.path.open("w", encoding="utf-8")

    def write(self, result: FrameResult) -> None:
        # a NaN keypoint (a network's non-finite output) is written as null, not left to end the run
        self.handle.write(json.dumps(json_safe(frame_record(result)), allow_nan=False) + "\n")
        self.handle.flush()

    def close(self) -> None:
        self.handle.close()


def read_records(path: Path) -> Iterator[dict[str, Any]]:
    with path.open(encoding="utf-8") as handle:
        for line in handle:
            if line.strip():
                yield json.loads(line)


def records_to_instances(record: Mapping[str, Any], category: str) -> Instances:
    """A record's instances of one category as `Instances` (keypoints where the record has them)."""
    items = [i for i in record["instances"] if i["category"] == category]
    kps = [i.get("keypoints") for i in items]
    keypoints = np.array(kps, dtype=np.float64) if items and all(k is not None for k in kps) else None
    return Instances(np.array([i["box"] for i in items], dtype=np.float64).reshape(-1, 4),
                     np.array([i["score"] for i in items]), np.array([category] * len(items), dtype="<U16"),
                     keypoints, np.array([i.get("track_id", -1) for i in items], dtype=np.int64))


def draw_instances(rgb: np.ndarray, instances: Instances, skeleton: str | None, keypoint_score: float,
                   thickness: int = 2) -> np.ndarray:
    """Predictions in place: boxes with category, track id and score; the skeleton's edges and keypoints
    where the score reaches ``keypoint_score``."""
    sk = get_skeleton(skeleton) if skeleton else None
    for i in range(len(instances)):
        colour = _BOX_COLOURS.get(str(instances.categories[i]), (255, 255, 255))
        x0, y0, x1, y1 = (round(float(v)) for v in instances.boxes[i])
        cv2.rectangle(rgb, (x0, y0), (x1, y1), colour, thickness)
        tid = "" if instances.track_ids is None or instances.track_ids[i] < 0 else f" #{instances.track_ids[i]}"
        cv2.putText(rgb, f"{instances.categories[i]}{tid} {instances.scores[i]:.2f}", (x0, max(12, y0 - 4)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA)
        if sk is None or instances.keypoints is None or instances.keypoints.shape[1] != sk.num_keypoints:
            continue
        kp = instances.keypoints[i]
        seen = np.isfinite(kp).all(axis=1) & (kp[:, 2] >= keypoint_score)
        for a, b in sk.edges:
            if seen[a] and seen[b]:
                cv2.line(rgb, _pt(kp[a]), _pt(kp[b]), colour, thickness, cv2.LINE_AA)
        for j in np.flatnonzero(seen):
            cv2.circle(rgb, _pt(kp[j]), 2 + thickness, sk.colors[j] if sk.colors else colour, -1, cv2.LINE_AA)
    return rgb


def annotate(result: FrameResult, skeletons: Mapping[str, str], keypoint_score: float,
             overlay: BaseFrame | None = None) -> np.ndarray | None:
    """The frame with every instance drawn, and the calibrated base frame where given (None for an unreadable
    frame)."""
    if result.frame.image is None:
        return None
    canvas = result.frame.image.copy()
    if overlay is not None:
        overlay.draw(canvas)
    for category, inst in result.instances.items():
        draw_instances(canvas, inst, skeletons.get(category), keypoint_score)
    return canvas


@dataclass
class VideoSink:
    """The annotated frames as a video (mp4v); frames of another size are letterboxed into the first's."""

    path: Path
    fps: float
    skeletons: Mapping[str, str]
    keypoint_score: float
    overlay: BaseFrame | None = None
    writer: cv2.VideoWriter | None = None
    size: tuple[int, int] | None = None

    def write(self, result: FrameResult) -> None:
        image = annotate(result, self.skeletons, self.keypoint_score, self.overlay)
        if image is None:
            return
        if self.writer is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.size = (image.shape[1], image.shape[0])
            self.writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, self.size)
            if not self.writer.isOpened():
                raise OSError(f"{self.path}: cannot write a video here")
        assert self.size is not None
        if (image.shape[1], image.shape[0]) != self.size:
            image = letterbox(image, self.size)
        self.writer.write(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        if self.writer is not None:
            self.writer.release()


def letterbox(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` scaled to fit (width, height) ``size``, aspect kept, on black."""
    w, h = size
    scale = min(w / image.shape[1], h / image.shape[0])
    resized = cv2.resize(image, (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale))))
    out = np.zeros((h, w, 3), np.uint8)
    y, x = (h - resized.shape[0]) // 2, (w - resized.shape[1]) // 2
    out[y:y + resized.shape[0], x:x + resized.shape[1]] = resized
    return out


@dataclass
class ImagesSink:
    """The annotated frames as JPEG files named by frame index and frame name (two folders' ``x.png`` and
    ``x.jpg`` stay apart)."""

    folder: Path
    skeletons: Mapping[str, str]
    keypoint_score: float
    overlay: BaseFrame | None = None

    def write(self, result: FrameResult) -> None:
        image = annotate(result, self.skeletons, self.keypoint_score, self.overlay)
        if image is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
            name = Path(result.frame.name.replace("/", "_").replace(" ", "_")).stem
            path = self.folder / f"{result.frame.index:06d}_{name}.jpg"
            if not cv2.imwrite(str(path), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
                raise DataError(path, "could not write the annotated frame (disk full or not writable?)")

    def close(self) -> None:
        pass


@dataclass
class RerunSink:
    """A Rerun recording: the image, every category's boxes, one entity per track for its skeleton (the
    track id is the instance's key: it keeps its entity and colour), per-stage timings as scalars.
    Skeleton edges come from an AnnotationContext built from the skeleton registry."""

    path: Path | None
    skeletons: Mapping[str, str]
    keypoint_score: float
    spawn: bool = False
    serve: bool = False
    overlay: BaseFrame | None = None
    jpeg_quality: int = 85
    recording: Any = None
    shown: set[str] = field(default_factory=set)

    def __post_init__(self) -> None:
        import rerun as rr

        self.rr = rr
        self.recording = rr.RecordingStream("ropose")
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.recording.save(str(self.path))
        if self.spawn:
            self.recording.spawn()
        if self.serve:
            self.recording.serve_grpc()
        classes = []
        for category, class_id in CLASS_IDS.items():
            name = self.skeletons.get(category)
            sk = get_skeleton(name) if name else None
            classes.append(rr.ClassDescription(
                info=rr.AnnotationInfo(id=class_id, label=category, color=_BOX_COLOURS[category]),
                keypoint_annotations=[rr.AnnotationInfo(id=i, label=k) for i, k in enumerate(sk.keypoints)] if sk
                else [], keypoint_connections=list(sk.edges) if sk else []))
        self.recording.log("camera", rr.AnnotationContext(classes), static=True)
        self.base_frame = self.overlay.segments() if self.overlay is not None else None
        self.base_shown = False

    def _log_base_frame(self, image: np.ndarray) -> None:
        """The calibrated base frame, logged when the images start to fit its camera and cleared when they stop
        (a recording of several cameras or sizes): it holds in between, as the camera is static."""
        if self.base_frame is None or self.overlay is None:
            return
        fits = self.overlay.fits(image)
        if fits and not self.base_shown:
            self.recording.log("camera/base_frame", self.rr.LineStrips2D(self.base_frame, colors=list(AXIS_COLOURS),
                                                                          labels=["x", "y", "z"]))
        elif self.base_shown and not fits:
            self.recording.log("camera/base_frame", self.rr.Clear(recursive=False))
        self.base_shown = fits

    def write(self, result: FrameResult) -> None:
        rr, rec, f = self.rr, self.recording, result.frame
        rec.set_time("frame", sequence=f.index)
        if f.image is None:
            rec.log("log", rr.TextLog(f.error or "unreadable frame", level="WARN"))
            return
        ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(f.image, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if ok:
            rec.log("camera/image", rr.EncodedImage(contents=jpg.tobytes(), media_type="image/jpeg"))
        self._log_base_frame(f.image)
        now: set[str] = set()
        for category, inst in result.instances.items():
            class_id = CLASS_IDS.get(category, 0)
            ids = inst.track_ids if inst.track_ids is not None else np.full(len(inst), -1)
            labels = [f"{category} #{t}" if t >= 0 else category for t in ids.tolist()]
            rec.log(f"camera/{category}/boxes", rr.Boxes2D(array=inst.boxes, array_format=rr.Box2DFormat.XYXY,
                                                           class_ids=[class_id] * len(inst), labels=labels))
            if inst.keypoints is None or inst.keypoints.shape[1] == 0:
                continue
            for i, t in enumerate(ids.tolist()):
                entity = f"camera/{category}/{'track_' + str(t) if t >= 0 else 'untracked_' + str(i)}"
                kp = inst.keypoints[i]
                seen = np.flatnonzero(np.isfinite(kp).all(axis=1) & (kp[:, 2] >= self.keypoint_score))
                rec.log(entity, rr.Points2D(kp[seen, :2], keypoint_ids=seen, class_ids=class_id, radii=3.0))
                now.add(entity)
        for gone in self.shown - now:  # an ended track's skeleton leaves the view
            rec.log(gone, rr.Clear(recursive=False))
        self.shown = now
        for stage, seconds in result.seconds.items():
            rec.log(f"timings/{stage}_ms", rr.Scalars(seconds * 1000))

    def close(self) -> None:
        self.recording.flush()
        self.recording.disconnect()
