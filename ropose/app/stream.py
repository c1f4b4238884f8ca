"""The streaming application's per-frame work: detect, add the tracker's boxes, pose, track (thesis 4.1).

Per frame: the detector's boxes (one pass, at its single-view cuts, unless asked for its test-time
views); where tracking is on, the boxes the tracker predicts that no detection covers (thesis 4.2:
the detector's misses); every category's crops batched through its pose network; a predicted box is
kept only where the network then finds at least ``min_joints`` joints (and, with ``refit_enlarge`` set,
takes the box of the joints it found); then the tracker gives ids.

Tracking-first (thesis chapter 6's way to more frames per second) skips the detector while every
track is confident: the tracker's predicted boxes go straight to the pose networks, and the detector
runs again every ``redetect_every`` frames, and at once on a frame where a track's mean keypoint
score falls under ``track_confidence`` or its pose is lost.

With ``pipeline``, the detector runs on the next frame (the caller passes it as ``upcoming``) on the app's
worker thread while this frame's poses and tracks are found: the networks release the interpreter while
they run, so two cores work at once. Nothing the detector reads depends on the frame before, so the results
are those of the sequential loop.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ropose.app.config import AppConfig, Views
from ropose.app.referee import taken_for
from ropose.app.source import SourceFrame
from ropose.detect.config import CLASSES
from ropose.detect.predict import Detector
from ropose.exported import ExportedNet, exported_nets
from ropose.instances import NO_TRACK, Instances
from ropose.pose.config import DecodeConfig
from ropose.pose.crop import joints_boxes
from ropose.pose.predict import PoseEstimator
from ropose.quantize import CheckedSession, to_int8
from ropose.runtime import EXPORTED_RUNTIMES, resolve_runtime
from ropose.structures import Category
from ropose.track.config import TrackerConfig
from ropose.track.descriptor import mean_scores, visible_joints
from ropose.track.tracker import Tracker, uncovered

STAGES = ("detect", "pose", "track")


@dataclass(frozen=True)
class FrameResult:
    """What the application found in one frame: per category its instances (keypoints, track ids),
    which of them came from the tracker instead of the detector, whether the detector ran, and the
    seconds each stage took."""

    frame: SourceFrame
    instances: dict[str, Instances]
    from_tracker: dict[str, np.ndarray]
    detected: bool
    seconds: dict[str, float]
    # per category, the (N, 4) boxes the tracker predicted whose pose was too weak to keep (not in instances):
    # an instance may be there all the same, which mining must not teach as background
    weak: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def size(self) -> tuple[int, int] | None:
        return None if self.frame.image is None else (self.frame.image.shape[1], self.frame.image.shape[0])


@dataclass(frozen=True)
class Models:
    """The networks the application runs: a detector and one pose network per category."""

    detector: Detector
    poses: Mapping[str, PoseEstimator]

    @classmethod
    def load(cls, detector: Path, poses: list[Path], cfg: AppConfig, device: str = "auto") -> Models:
        """Load each once; a pose network's category (robot, person) comes from its own model card, and two
        for one category are refused."""
        if cfg.int8 and (runtime := resolve_runtime(cfg.runtime, device)) not in EXPORTED_RUNTIMES:
            raise ValueError(f"app.int8 needs an exported runtime (app.runtime onnx or openvino), not {runtime}")
        det = Detector.load(detector, device, cfg.bf16, single_view=cfg.detector_views == Views.SINGLE,
                            runtime=cfg.runtime).with_min_scores(cfg.min_scores)
        found: dict[str, PoseEstimator] = {}
        for path in poses:
            est = load_pose_network(path, cfg, device)
            if est.category in found:
                raise ValueError(f"{path}: a second pose network for '{est.category}'")
            found[est.category] = est
        return cls(det, found)

    def exported(self) -> list[ExportedNet]:
        """The exported networks (the detector's, then each pose network's)."""
        return [n for m in (self.detector.model, *(p.model for p in self.poses.values())) for n in exported_nets(m)]

    def categories(self) -> list[str]:
        return [c.value for c in CLASSES]

    def joints(self) -> dict[str, int]:
        """Keypoints per instance of every category the detector finds (0 where no pose network runs)."""
        return {c: self.poses[c].cfg.num_joints if c in self.poses else 0 for c in self.categories()}


def single_view(decode: DecodeConfig) -> DecodeConfig:
    return decode.model_copy(update={"flip_test": False, "rotate_test": False})


def load_pose_network(path: Path, cfg: AppConfig, device: str = "auto") -> PoseEstimator:
    """A pose network as the application runs it: its runtime, precision and views from ``cfg``."""
    est = PoseEstimator.load(path, device, cfg.bf16, runtime=cfg.runtime)
    if cfg.pose_views == Views.SINGLE:
        est.card = est.card.model_copy(update={"decode": single_view(est.card.decode)})
    return est


@dataclass
class StreamApp:
    """Runs `Models` (and a tracker) over a stream's frames, one `process` call per frame."""

    models: Models
    cfg: AppConfig
    track_cfg: TrackerConfig
    tracker: Tracker | None = None
    stream: tuple[str, tuple[int, int]] | None = None  # the current stream and image size: tracks live in it
    since_detect: int = 0
    resets: int = 0  # trackers restarted on a new stream or image size
    counts: dict[str, int] = field(default_factory=lambda: {"frames": 0, "detector_runs": 0, "failed": 0,
                                                            "refereed": 0})
    calibrating: list[ExportedNet] | None = None  # int8: the networks still recording their calibration inputs
    recalibrating: list[ExportedNet] = field(default_factory=list)  # int8: drifted from fp32, recording again
    int8_files: list[Path] = field(default_factory=list)
    int8_events: list[str] = field(default_factory=list)  # int8: each calibration and drift, said at the end
    _ahead: tuple[SourceFrame, Future[tuple[Instances, float]]] | None = None  # pipeline: the next detection
    _worker: ThreadPoolExecutor | None = None
    _detector_nets: list[ExportedNet] = field(default_factory=list)  # int8: the detector's, found once
    _nets: list[ExportedNet] = field(default_factory=list)  # int8: every exported network, found once
    _recalibrations: Counter[ExportedNet] = field(default_factory=Counter)

    def _start_calibration(self) -> None:
        """int8: every exported network not quantised before (models reused by another app stay) records."""
        self._detector_nets, self._nets = exported_nets(self.models.detector.model), self.models.exported()
        self.calibrating = [n for n in self._nets if not n.int8]
        for net in self.calibrating:
            net.record(self.cfg.calibration_frames)

    def _quantise_calibrated(self) -> None:
        """int8: quantise each network that has recorded enough inputs."""
        assert self.calibrating is not None
        for waiting in (self.calibrating, self.recalibrating):
            for net in [n for n in waiting if n.session.full]:
                inputs = len(net.session.inputs)
                self.int8_files.append(to_int8(net, self.cfg.int8_check_every, self.cfg.int8_drift))
                self.int8_events.append(f"int8: {net.fp32_path.name} calibrated on {inputs} inputs: {net.path}")
                waiting.remove(net)

    def _check_int8(self) -> None:
        """int8: a network whose int8 outputs drifted from fp32's (`CheckedSession`) records again, after the
        inputs it was calibrated on, and is quantised anew on all of them; one that has been recalibrated
        ``int8_recalibrations`` times runs fp32 from then on."""
        for net in self._nets:
            checked = net.session
            if not isinstance(checked, CheckedSession) or not checked.drifted:
                continue
            said = f"int8: {net.path.name} drifted from fp32 ({checked.errors[-1]:.3f} of the box, limit " \
                   f"{checked.tolerance:.3f})"
            if self._recalibrations[net] < self.cfg.int8_recalibrations:
                self._recalibrations[net] += 1
                net.record(self.cfg.calibration_frames)
                self.recalibrating.append(net)
                self.int8_events.append(f"{said}: calibrating again, on its {len(net.calibration)} inputs and "
                                        f"the next {self.cfg.calibration_frames}")
            else:
                net.run_fp32()
                self.int8_events.append(f"{said} after {self._recalibrations[net]} recalibrations: fp32 from now on")

    def _tracker_for(self, frame: SourceFrame, size: tuple[int, int]) -> Tracker | None:
        if not self.cfg.tracking:
            return None
        if self.tracker is None or self.stream != (frame.stream, size):
            self.resets += self.tracker is not None
            # ids go on counting: an id names one object in the whole output, not one per stream
            self.tracker = Tracker(self.track_cfg, self.models.joints(),
                                   next_id=self.tracker.next_id if self.tracker is not None else 1)
            self.since_detect = 0
        self.stream = (frame.stream, size)
        return self.tracker

    @property
    def warming(self) -> bool:
        """Whether the next frame still warms up: the first (exports, kernels chosen) or, with ``int8``, one
        while a network still calibrates (its quantisation runs after such a frame)."""
        return self.counts["frames"] == 0 or (self.cfg.int8 and self._calibrating_now())

    def _calibrating_now(self) -> bool:
        """int8: whether a network is on its way to int8: the detector's until it has (it runs on every frame),
        a pose network's once its category has shown up (one whose category never does holds nothing up)."""
        if self.calibrating is None:
            return True
        return self._detector_calibrating() or any(n.session.recorded > 0 for n in self.calibrating)

    def _detector_calibrating(self) -> bool:
        """int8: whether the detector's network still records, or records again (asked twice a frame: no module
        walk)."""
        return self.calibrating is None or any(n in self._detector_nets
                                               for n in (*self.calibrating, *self.recalibrating))

    def process(self, frame: SourceFrame, upcoming: SourceFrame | None = None) -> FrameResult:
        """One frame's instances; an unreadable frame gives an empty result (counted, the tracks kept). With
        ``int8``, the networks run in fp32 and record their inputs until each has enough to be quantised, and
        then are checked against fp32 (`_check_int8`). ``upcoming``: the frame the next call will get; with
        ``pipeline`` its detector starts as soon as this frame's detections are in."""
        if self.cfg.int8 and self.calibrating is None:
            self._start_calibration()
        result = self._process(frame, upcoming)
        if self.cfg.int8:
            self._check_int8()
            self._quantise_calibrated()
        return result

    def close(self) -> None:
        """Wait for a detection still running ahead (its frame will not come) and stop the worker thread."""
        ahead, self._ahead = self._ahead, None
        if ahead is not None:
            ahead[1].exception()  # waited for; what it raised belongs to a frame nobody asks for
        if self._worker is not None:
            self._worker.shutdown()
            self._worker = None

    @property
    def _looks_ahead(self) -> bool:
        """Whether the detector may run ahead: with ``pipeline``, once the detector's network is no longer
        calibrating for int8 (it is swapped for its int8 one between two frames, never while it runs ahead; the
        pose networks run on this thread, so theirs may be swapped while it does)."""
        if not self.cfg.pipeline or not self.cfg.int8:
            return self.cfg.pipeline
        return not self._detector_calibrating()

    def _detect(self, image: np.ndarray) -> tuple[Instances, float]:
        t0 = time.perf_counter()
        found = self.models.detector.predict([image])[0]
        return found, time.perf_counter() - t0

    def _detections(self, frame: SourceFrame, upcoming: SourceFrame | None) -> tuple[Instances, float]:
        """This frame's detections and the seconds this frame spent on them: running the detector, or, where it
        ran ahead on the worker thread, waiting for it (so the stages' times add up to the frame's); then, with
        the pipeline, ``upcoming``'s detector started on the worker thread."""
        assert frame.image is not None
        t0 = time.perf_counter()
        ahead, self._ahead = self._ahead, None
        if ahead is not None and ahead[0] is not frame:
            ahead[1].exception()  # a caller that skipped the frame it announced: that detection is dropped
            ahead = None
        found = (ahead[1].result() if ahead is not None else self._detect(frame.image))[0], time.perf_counter() - t0
        if upcoming is not None and upcoming.image is not None and self._looks_ahead:
            if self._worker is None:
                self._worker = ThreadPoolExecutor(1, thread_name_prefix="ropose-detect")
            self._ahead = (upcoming, self._worker.submit(self._detect, upcoming.image))
        return found

    def _process(self, frame: SourceFrame, upcoming: SourceFrame | None = None) -> FrameResult:
        self.counts["frames"] += 1
        if frame.image is None:
            self.counts["failed"] += 1
            return FrameResult(frame, {}, {}, False, {})
        image = frame.image
        size = (image.shape[1], image.shape[0])
        tracker = self._tracker_for(frame, size)
        seconds = dict.fromkeys(STAGES, 0.0)
        predicted = tracker.predict(frame.index, size) if tracker is not None else Instances.empty()
        tried: dict[str, Instances] | None = None  # the tracker's boxes posed already, on a frame tracked first
        if self.cfg.tracking_first and tracker is not None and len(predicted) and \
                self.since_detect + 1 < self.cfg.redetect_every:
            tried, extra, weak = self._pose(image, Instances.empty(), predicted, seconds)
            if self._confident(tried, extra, predicted):
                self.since_detect += 1
                return self._track(frame, tracker, tried, extra, False, seconds, weak)
        detections, seconds["detect"] = self._detections(frame, upcoming)
        self.counts["detector_runs"] += 1
        self.since_detect = 0
        rois = uncovered(predicted, detections, self.cfg.cover_iou) if tracker is not None else Instances.empty()
        posed, extra, weak = self._pose(image, detections, rois, seconds, tried)
        return self._track(frame, tracker, posed, extra, True, seconds, weak)

    def _pose(self, image: np.ndarray, detections: Instances, rois: Instances, seconds: dict[str, float],
              tried: dict[str, Instances] | None = None
              ) -> tuple[dict[str, Instances], dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Per category with a pose network: its detections and tracker boxes with keypoints, the tracker
        boxes kept only where their pose has ``min_joints`` joints; which rows came from the tracker; and the
        boxes of the tracker's rows left out for a weak pose.
        ``tried``: the tracker's boxes as posed already this frame (their poses are reused, not rerun)."""
        t0 = time.perf_counter()
        posed, extra, weak = {}, {}, {}
        for category in self.models.categories():
            det, roi = detections.of(category), rois.of(category)
            est = self.models.poses.get(category)
            if est is None:  # no pose network for it: its detections as boxes, tracked by position
                posed[category], extra[category] = det.with_keypoints(np.zeros((len(det), 0, 3))), np.zeros(
                    len(det), bool)
                continue
            both = Instances.cat([det.with_track_ids(np.full(len(det), -1)), roi if tried is None else roi[:0]])
            both = est.predict([image], [both])[0] if len(both) else both.with_keypoints(
                np.zeros((0, est.cfg.num_joints, 3)))
            if tried is not None:  # those of the tracker's boxes no detection covers, as posed before
                done = tried[category]
                both = Instances.cat([both, done[np.isin(done.track_ids, roi.track_ids)]])  # type: ignore[arg-type]
            from_tracker = np.arange(len(both)) >= len(det)
            seen = visible_joints(both.keypoints, self.track_cfg.keypoint_score)  # type: ignore[arg-type]
            keep = ~from_tracker | ((seen.sum(axis=1) >= self.cfg.min_joints)
                                    & (mean_scores(both.keypoints) >= self.cfg.min_pose_score))  # type: ignore[arg-type]
            both = self._refit(both, from_tracker & keep, seen, image)
            posed[category], extra[category] = both[keep], from_tracker[keep]
            weak[category] = both.boxes[from_tracker & ~keep]
        self._referee(image, posed, extra)
        seconds["pose"] += time.perf_counter() - t0
        return posed, extra, weak

    def _referee(self, image: np.ndarray, posed: dict[str, Instances], extra: dict[str, np.ndarray]) -> None:
        """With ``referee_joints`` set and a person network loaded, leave out the robots it calls people (in place):
        their detections start no track, their tracker boxes keep none alive."""
        judge, robot = self.models.poses.get(Category.PERSON.value), posed.get(Category.ROBOT.value)
        if self.cfg.referee_joints is None or judge is None or robot is None or not len(robot):
            return
        wrong = taken_for(judge, image, robot, self.cfg.referee_joints, self.cfg.referee_margin,
                          self.track_cfg.keypoint_score)
        if wrong.any():
            posed[Category.ROBOT.value] = robot[~wrong]
            extra[Category.ROBOT.value] = extra[Category.ROBOT.value][~wrong]
            self.counts["refereed"] += int(wrong.sum())

    def _refit(self, posed: Instances, rows: np.ndarray, seen: np.ndarray, image: np.ndarray) -> Instances:
        """With ``refit_enlarge`` set, the ``rows`` (poses found in the tracker's boxes) take the box of their found
        joints, so a track living on its own boxes is not moved by its motion model alone."""
        if not rows.any() or self.cfg.refit_enlarge is None:
            return posed
        boxes = posed.boxes.copy()
        boxes[rows] = joints_boxes(posed.keypoints[rows], seen[rows], self.cfg.refit_enlarge,  # type: ignore[index]
                                   image.shape[1], image.shape[0])
        return replace(posed, boxes=boxes)

    def _confident(self, posed: dict[str, Instances], extra: dict[str, np.ndarray], predicted: Instances) -> bool:
        """Tracking-first may skip the detector: every predicted track is of a category with a pose network (a
        box-only track has nothing but the detector to confirm it), each kept its pose, and confidently: the
        mean score over all its joints (a joint not found counts 0) is at least ``track_confidence``."""
        if not np.isin(predicted.categories, list(self.models.poses)).all():
            return False
        if sum(int(e.sum()) for e in extra.values()) < len(predicted):
            return False
        for inst in posed.values():
            if len(inst) and inst.keypoints is not None and inst.keypoints.shape[1] and \
                    np.any(mean_scores(inst.keypoints) < self.cfg.track_confidence):
                return False
        return True

    def _track(self, frame: SourceFrame, tracker: Tracker | None, posed: dict[str, Instances],
               extra: dict[str, np.ndarray], detected: bool, seconds: dict[str, float],
               weak: dict[str, np.ndarray] | None = None) -> FrameResult:
        t0 = time.perf_counter()
        if tracker is not None and frame.image is not None:
            size = (frame.image.shape[1], frame.image.shape[0])
            tracked = dict(zip(posed, tracker.update(frame.index, list(posed.values()), size), strict=True))
            # a tracker's box that comes back without an id is not shown: no track took it back (its pose another
            # chain's, or its track claimed by a better pose) or its track is not confirmed yet (confirm_hits > 2)
            kept = {c: ~(extra[c] & (inst.track_ids == NO_TRACK)) for c, inst in tracked.items()}  # type: ignore[operator]
            posed = {c: inst[kept[c]] for c, inst in tracked.items()}
            extra = {c: extra[c][kept[c]] for c in extra}
        seconds["track"] = time.perf_counter() - t0
        return FrameResult(frame, posed, extra, detected, seconds, weak or {})
