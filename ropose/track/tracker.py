"""Following robots and people through a stream by the shape of their kinematic chains (thesis 4.2.2).

Each frame, the instances of a category are matched to that category's tracks by `similarity` against
each track's pose as last seen and its box where `motion` predicts it now, greedily from the
highest similarity as the thesis does or by a Hungarian assignment; only pairs at or above the
threshold match. Confirmed tracks are matched first and tentative ones only to what they leave (ByteTrack's
order: a one-frame false positive never takes a confirmed track's instance). A track is born from an
unmatched instance, confirmed after ``confirm_hits`` matches (at once on the stream's first frame), and
lost after ``max_missed`` frames unseen; a lost track is kept ``reid_frames`` frames. What the passes leave
is offered, before any birth, to every track that has missed a frame, lost or not, so an instance that comes
back with the same chain shape gets its old id again (re-identification by pose alone: where it comes back
is not where it left; none where ``reid_frames`` is 0). Box overlap alone matches only where the poses
cannot be compared. Ids are unique over all categories.

Bad input never corrupts a track: a frame not after the last one is refused (its instances get no
ids and no track changes), NaN keypoints count as not found, and an instance with too few joints to
compare follows by its box alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import overload

import numpy as np
from scipy.optimize import linear_sum_assignment

from ropose.instances import NO_TRACK, Instances
from ropose.metrics.boxes import iou_matrix
from ropose.track.config import Assignment, Method, TrackerConfig
from ropose.track.descriptor import Descriptor, describe_visible, pose_similarity, similarity
from ropose.track.kernels import greedy_pairs, push_observations
from ropose.track.motion import corner_boxes, kalman_boxes, kalman_start, predict_boxes


@dataclass
class Tracks:
    """T tracks of one skeleton as arrays, histories newest first over S = H + 1 slots."""

    ids: np.ndarray  # (T,)
    keypoints: np.ndarray  # (T, S, K, 2)
    visible: np.ndarray  # (T, S, K)
    boxes: np.ndarray  # (T, S, 4)
    frames: np.ndarray  # (T, S), -1 where empty
    scores: np.ndarray  # (T,) the last match's detection score
    hits: np.ndarray  # (T,)
    lost: np.ndarray  # (T,) bool
    found: np.ndarray  # (T,) the last frame an instance it did not predict matched it
    kf_x: np.ndarray  # (T, 8) method C's box state (cx, cy, w, h, velocities) at the newest slot's frame
    kf_p: np.ndarray  # (T, 3, 4) its covariance, per axis (`kalman_start`)
    # the newest slot's pose descriptor (`describe` of what it holds), kept so no frame describes it again
    d_angles: np.ndarray  # (T, P)
    d_lengths: np.ndarray  # (T, P) over d_diagonal
    d_valid: np.ndarray  # (T, P)
    d_areas: np.ndarray  # (T,)
    d_diagonal: np.ndarray  # (T,) the image diagonal it was described in

    @classmethod
    def empty(cls, slots: int, joints: int) -> Tracks:
        pairs = joints * (joints - 1)
        return cls(np.zeros(0, np.int64), np.zeros((0, slots, joints, 2)), np.zeros((0, slots, joints), bool),
                   np.zeros((0, slots, 4)), np.zeros((0, slots), np.int64), np.zeros(0), np.zeros(0, np.int64),
                   np.zeros(0, bool), np.zeros(0, np.int64), np.zeros((0, 8)), np.zeros((0, 3, 4)),
                   np.zeros((0, pairs)), np.zeros((0, pairs)), np.zeros((0, pairs), bool), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def born(cls, ids: np.ndarray, frames: np.ndarray, keypoints: np.ndarray, visible: np.ndarray, boxes: np.ndarray,
             scores: np.ndarray, desc: Descriptor, slots: int, hits: int = 1) -> Tracks:
        """New tracks over ``slots`` slots, each with one observation (at its own frame) in its newest slot."""
        n, joints = visible.shape
        kp, vis, bx = np.zeros((n, slots, joints, 2)), np.zeros((n, slots, joints), bool), np.zeros((n, slots, 4))
        kp[:, 0], vis[:, 0], bx[:, 0] = keypoints[..., :2], visible, boxes
        hist = np.full((n, slots), -1, np.int64)
        hist[:, 0] = frames
        return cls(ids, kp, vis, bx, hist, scores, np.full(n, hits, np.int64), np.zeros(n, bool),
                   np.array(frames, np.int64), *kalman_start(np.asarray(boxes, dtype=np.float64).reshape(-1, 4)),
                   desc.angles, desc.lengths, desc.valid, desc.areas, np.full(n, desc.diagonal))

    def last_frame(self) -> np.ndarray:
        return self.frames[:, 0]

    def subset(self, keep: np.ndarray) -> Tracks:
        return Tracks(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))

    def descriptor(self, image_size: tuple[int, int]) -> Descriptor:
        """The descriptors of every track's pose as last described (extrapolating noisy joints amplifies their
        noise), in an image of ``image_size``: the tracks' own arrays, which `observe` rewrites row by row (each
        pass of an update reads only rows no earlier pass wrote), or their lengths rescaled to another diagonal."""
        diagonal = float(np.hypot(*image_size))
        lengths = self.d_lengths
        if not (self.d_diagonal == diagonal).all():  # lengths are in pixels over the diagonal they were found in
            lengths = self.d_lengths * (self.d_diagonal / diagonal)[:, None]
        return Descriptor(self.d_angles, lengths, self.d_valid, self.d_areas, diagonal)

    def _describe_newest(self, rows: np.ndarray, desc: Descriptor, min_pairs: int) -> None:
        """The descriptors of ``rows`` replaced where the new pose has ``min_pairs`` visible joint pairs: a pose
        found without joints keeps the chain last seen, which re-identification compares."""
        keep = desc.valid.sum(axis=1) >= min_pairs
        rows, desc = rows[keep], desc.take(np.flatnonzero(keep))
        self.d_angles[rows], self.d_lengths[rows], self.d_valid[rows] = desc.angles, desc.lengths, desc.valid
        self.d_areas[rows] = np.prod(self.boxes[rows, 0, 2:] - self.boxes[rows, 0, :2], axis=1)  # the box kept
        self.d_diagonal[rows] = desc.diagonal

    def observe(self, rows: np.ndarray, frame: int, keypoints: np.ndarray, visible: np.ndarray, boxes: np.ndarray,
                scores: np.ndarray, desc: Descriptor, image_size: tuple[int, int], min_pairs: int,
                predicted: bool = False) -> None:
        """Push a new newest slot onto the tracks at ``rows`` (``predicted``: found in the tracker's own box;
        ``desc``: the new slot's descriptors, kept where they have ``min_pairs`` joint pairs).
        Where an image border cuts the new box, its size and centre change by what the border hides, not by
        motion: the box filter starts again from it instead of learning that as velocity."""
        if not len(rows):
            return
        self.push(rows, np.full(len(rows), frame, np.int64), keypoints, visible, boxes, image_size)
        self._describe_newest(rows, desc, min_pairs)
        self.scores[rows] = scores
        self.hits[rows] += 1
        self.lost[rows] = False
        if not predicted:
            self.found[rows] = frame

    def push(self, rows: np.ndarray, frames: np.ndarray, keypoints: np.ndarray, visible: np.ndarray,
             boxes: np.ndarray, image_size: tuple[int, int]) -> None:
        """The history and box filter part of `observe`, each row at its own frame (the benchmark replays
        histories through it)."""
        w, h = image_size
        push_observations(rows, np.ascontiguousarray(frames, np.int64), np.asarray(keypoints, np.float64), visible,
                          np.ascontiguousarray(boxes, np.float64).reshape(-1, 4), float(w), float(h), BORDER_PX,
                          MIN_SIDE, self.keypoints, self.visible, self.boxes, self.frames, self.kf_x, self.kf_p)

    def append(self, ids: np.ndarray, frame: int, keypoints: np.ndarray, visible: np.ndarray, boxes: np.ndarray,
               scores: np.ndarray, desc: Descriptor, hits: int = 1) -> None:
        """New tracks, each with one observation in its newest slot (counted as ``hits`` matches)."""
        n, slots = len(ids), self.visible.shape[1]
        if not n:
            return
        born = Tracks.born(ids, np.full(n, frame, np.int64), keypoints, visible, boxes, scores, desc, slots, hits)
        for name in self.__dataclass_fields__:
            setattr(self, name, np.concatenate([getattr(self, name), getattr(born, name)]))


def assign(sim: np.ndarray, threshold: float, method: Assignment) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the matched pairs of an (R, C) similarity matrix, each at least
    ``threshold``: greedily from the highest similarity, or the assignment of the highest total."""
    if sim.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    if method == Assignment.HUNGARIAN:
        rows, cols = linear_sum_assignment(np.where(sim >= threshold, sim, 0.0), maximize=True)
        keep = sim[rows, cols] >= threshold
        return rows[keep].astype(np.int64), cols[keep].astype(np.int64)
    return greedy_pairs(np.ascontiguousarray(sim, dtype=np.float64), threshold)


BORDER_PX = 2.0  # a box this close to an image border is cut by it
MIN_SIDE = 2.0  # a box with a side under this many pixels is no box (found boxes are not learnt from, ROIs not shown)


def is_box(boxes: np.ndarray, min_side: float = MIN_SIDE) -> np.ndarray:
    """(N,) whether each xyxy box is one: finite, its sides at least ``min_side`` (`kernels.is_degenerate`, the
    filter's per-row test, says the same)."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    sides = np.minimum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1])
    return np.isfinite(boxes).all(axis=1) & (sides >= min_side)


def border_sides(boxes: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(N, 4) whether each xyxy box touches the image's left, top, right, bottom border."""
    w, h = image_size
    return np.stack([boxes[:, 0] <= BORDER_PX, boxes[:, 1] <= BORDER_PX, boxes[:, 2] >= w - BORDER_PX,
                     boxes[:, 3] >= h - BORDER_PX], axis=1)


def border_overlap(a: np.ndarray, b: np.ndarray, image_size: tuple[int, int]) -> np.ndarray:
    """(Na, Nb) IoU; where both boxes touch the same image border, the intersection over the smaller box
    instead: an arm entering or leaving shows a growing or shrinking part of itself, whose box lies inside
    its box of the frame before or after (by IoU a sliver never matches the larger part)."""
    iou = iou_matrix(a, b)
    if not iou.size:
        return iou
    shared = (border_sides(a, image_size)[:, None, :] & border_sides(b, image_size)[None, :, :]).any(axis=2)
    if not shared.any():
        return iou
    lt, rb = np.maximum(a[:, None, :2], b[None, :, :2]), np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=2)
    area = lambda x: np.prod(np.clip(x[:, 2:] - x[:, :2], 0, None), axis=1)  # noqa: E731
    smaller = np.minimum(area(a)[:, None], area(b)[None, :])
    return np.where(shared, np.maximum(iou, inter / np.maximum(smaller, 1e-9)), iou)


def _others(n: int, taken: np.ndarray) -> np.ndarray:
    """0..n-1 without ``taken``, in order (np.setdiff1d of a range)."""
    keep = np.ones(n, bool)
    keep[taken] = False
    return np.flatnonzero(keep)


def predict_tracks(cfg: TrackerConfig, t: Tracks, at: np.ndarray | int, image_size: tuple[int, int]) -> np.ndarray:
    """(T, 4) boxes of the tracks ``t`` at frame(s) ``at`` by ``cfg.method``, clipped to the image as found boxes
    are (what the tracker matches against and shows; the benchmark scores the same)."""
    if cfg.method == Method.CORNERS:
        boxes = corner_boxes(t.boxes, t.frames, at, cfg.decay)
    elif cfg.method == Method.KALMAN:
        boxes = kalman_boxes(t.kf_x, t.frames[:, 0].astype(np.float64), at)
    else:
        boxes, _ = predict_boxes(cfg.method, t.keypoints, t.visible, t.boxes, t.frames, at, cfg.decay,
                                 cfg.box_enlarge)
    w, h = image_size
    return np.clip(boxes, 0, [w, h, w, h])


@dataclass
class CategoryTracker:
    """The tracks of one category (one skeleton of ``joints`` keypoints)."""

    cfg: TrackerConfig
    joints: int
    tracks: Tracks = field(init=False)
    version: int = 0  # bumped at the end of every update: the cached prediction is of one state
    _cache: tuple[tuple[int, int, tuple[int, int]], np.ndarray] | None = None

    def __post_init__(self) -> None:
        self.tracks = Tracks.empty(self.cfg.history + 1, self.joints)

    def predicted(self, frame: int, image_size: tuple[int, int]) -> np.ndarray:
        """Every track's (T, 4) box at ``frame``, clipped to the image as found boxes are (computed once per frame
        and state: `Tracker.predict` and the next `update` ask for the same)."""
        key = (frame, self.version, image_size)
        if self._cache is None or self._cache[0] != key:
            self._cache = (key, predict_tracks(self.cfg, self.tracks, frame, image_size))
        return self._cache[1]

    def update(self, frame: int, found: Instances, image_size: tuple[int, int], next_id: int, first: bool = False
               ) -> tuple[np.ndarray, int]:
        """Match ``found`` (this category, keypoints (N, K, 3)) at ``frame``; their ids and the next free id.
        ``first``: the stream's first frame, whose instances are confirmed at once (nothing to confirm against).

        An instance that already carries a track id (the pose found in a box this tracker predicted) updates
        that track and no other (`_claims`); it never starts a track, and is left without an id if its track is
        gone."""
        cfg, t = self.cfg, self.tracks
        if not len(t) and not len(found):
            return np.zeros(0, np.int64), next_id
        kp = found.keypoints if found.keypoints is not None else np.zeros((len(found), self.joints, 3))
        desc, vis = describe_visible(kp, found.boxes, image_size, cfg.keypoint_score)  # every descriptor once
        ids = np.full(len(found), NO_TRACK, np.int64)
        tdesc = t.descriptor(image_size)  # read before any pass writes a row: each pass takes the rows it compares
        c, r, unmatched = self._claims(found, desc, tdesc)
        t.observe(r, frame, kp[c], vis[c], found.boxes[c], found.scores[c], desc.take(c), image_size, cfg.min_pairs,
                  predicted=True)
        ids[c] = t.ids[r]
        free_tracks = np.ones(len(t), bool)
        free_tracks[r] = False
        active = ~t.lost & free_tracks
        confirmed = t.hits >= cfg.confirm_hits
        for rows_now in (np.flatnonzero(active & confirmed), np.flatnonzero(active & ~confirmed)):
            if len(rows_now) and len(unmatched):
                unmatched = self._match(rows_now, frame, kp, vis, found, unmatched, ids, image_size, tdesc, desc)
        # re-identification by the chain's shape alone, for every track that has missed a frame (the passes above
        # leave those they matched at this frame): one back within max_missed, out of the gate, is no new robot
        missed = np.flatnonzero(free_tracks & (t.lost | (frame - t.last_frame() > 1)))
        if cfg.reid_frames and len(missed) and len(unmatched):
            unmatched = self._reidentify(missed, frame, kp, vis, found, unmatched, ids, image_size, tdesc, desc)
        # no track is born of no box (its filter would be 1x1), nor of a tracker's own box (a claim): only the
        # detector's finds start tracks, or a track's box judged another chain would breed a ghost where it was
        claimed = found.track_ids[unmatched] >= 0 if found.track_ids is not None else np.zeros(len(unmatched), bool)
        unmatched = unmatched[is_box(found.boxes[unmatched]) & ~claimed]
        new_ids = np.arange(next_id, next_id + len(unmatched), dtype=np.int64)
        t.append(new_ids, frame, kp[unmatched], vis[unmatched], found.boxes[unmatched], found.scores[unmatched],
                 desc.take(unmatched), cfg.confirm_hits if first else 1)
        ids[unmatched] = new_ids
        self._age(frame)
        self.version += 1
        confirmed = self.tracks.ids[self.tracks.hits >= cfg.confirm_hits]
        shown = (ids[:, None] == confirmed[None, :]).any(axis=1)  # np.isin, without its overhead at these sizes
        return np.where(shown, ids, NO_TRACK), next_id + len(unmatched)

    def _claims(self, found: Instances, desc: Descriptor, tdesc: Descriptor
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The instances whose claimed track id stands, their track rows, and the instances to match like any
        detection (a freed claim may match another track, never start one: `update`). A claim stands where its
        track exists, its pose is not judged another (a pose similarity to the track under the threshold, where
        both have the joint pairs to compare) and no higher-scored instance claims the same track; the losers of
        that last rule get no id (their track is taken)."""
        n = len(found)
        claims = found.track_ids if found.track_ids is not None else np.full(n, NO_TRACK, np.int64)
        rows = {int(i): r for r, i in enumerate(self.tracks.ids.tolist())}
        c = np.array([i for i, k in enumerate(claims.tolist()) if k >= 0 and int(k) in rows], np.int64)
        r = np.array([rows[int(k)] for k in claims[c]], np.int64)
        free = claims < 0
        if len(c):
            pose, enough = pose_similarity(tdesc.take(r), desc.take(c), self.cfg.weights(), np.eye(len(c), dtype=bool))
            other = np.diag(enough) & (np.diag(pose) < self.cfg.similarity_threshold)
            free[c[other]] = True
            c, r = c[~other], r[~other]
            c, r = self._best_per_track(c, r, found.scores)
        return c, r, np.flatnonzero(free)

    @staticmethod
    def _best_per_track(c: np.ndarray, r: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Of instances ``c`` claiming track rows ``r``, the highest-scored per track (ties: the first)."""
        order = np.lexsort((-scores[c], r))  # by track, then by falling score; stable
        c, r = c[order], r[order]
        first = np.ones(len(c), bool)
        first[1:] = r[1:] != r[:-1]
        return c[first], r[first]

    def _reidentify(self, rows: np.ndarray, frame: int, kp: np.ndarray, vis: np.ndarray, found: Instances,
                    unmatched: np.ndarray, ids: np.ndarray, image_size: tuple[int, int], tdesc: Descriptor,
                    desc: Descriptor) -> np.ndarray:
        """Give the tracks at ``rows`` the ``unmatched`` instances whose pose alone is at least ``reid_threshold``
        like theirs (wherever they are), set those ``ids`` and return the instances still unmatched."""
        cfg = self.cfg
        pose, enough = pose_similarity(tdesc.take(rows), desc.take(unmatched), cfg.weights())
        r, c = assign(np.where(enough, pose, 0.0), max(cfg.reid_threshold, 1e-9), cfg.assignment)
        hit = unmatched[c]
        self.tracks.observe(rows[r], frame, kp[hit], vis[hit], found.boxes[hit], found.scores[hit], desc.take(hit),
                            image_size, cfg.min_pairs)
        ids[hit] = self.tracks.ids[rows[r]]
        return np.delete(unmatched, c)

    def _match(self, rows: np.ndarray, frame: int, kp: np.ndarray, vis: np.ndarray, found: Instances,
               unmatched: np.ndarray, ids: np.ndarray, image_size: tuple[int, int], tdesc: Descriptor,
               desc: Descriptor) -> np.ndarray:
        """Match the tracks at ``rows`` to the ``unmatched`` instances (by chain, ``tdesc`` against ``desc``, and
        predicted box; then what that leaves by box overlap), set the matched ones' ``ids`` and return the
        instances still unmatched."""
        cfg, t = self.cfg, self.tracks
        boxes = self.predicted(frame, image_size)[rows]
        sim = similarity(tdesc.take(rows), boxes, desc.take(unmatched), found.boxes[unmatched], cfg.weights(),
                         cfg.gate)
        r, c = assign(sim, cfg.similarity_threshold, cfg.assignment)
        if cfg.iou_fallback is not None and len(r) < min(len(rows), len(unmatched)):
            r, c = self._overlap_pass(r, c, boxes, found.boxes[unmatched], tdesc.take(rows), desc.take(unmatched),
                                      image_size)
        hit = unmatched[c]
        t.observe(rows[r], frame, kp[hit], vis[hit], found.boxes[hit], found.scores[hit], desc.take(hit), image_size,
                  cfg.min_pairs)
        ids[hit] = t.ids[rows[r]]
        return np.delete(unmatched, c)

    def _overlap_pass(self, r: np.ndarray, c: np.ndarray, boxes: np.ndarray, found_boxes: np.ndarray,
                      tdesc: Descriptor, desc: Descriptor, image_size: tuple[int, int]
                      ) -> tuple[np.ndarray, np.ndarray]:
        """The pairs ``r``, ``c`` the chains matched, and what they left matched by box overlap (plain IoU, then
        the border rule) at ``iou_fallback``, only where the two poses could not be compared (too few joint
        pairs): overlap never overrules a pose judged to be another chain's."""
        cfg = self.cfg
        pose, judged = pose_similarity(tdesc, desc, cfg.weights())
        if cfg.overlap_veto is not None:
            judged &= pose < cfg.overlap_veto
        for overlap in (iou_matrix, partial(border_overlap, image_size=image_size)):
            rest_r, rest_c = _others(len(boxes), r), _others(len(found_boxes), c)
            if not len(rest_r) or not len(rest_c):
                break
            value = np.where(judged[np.ix_(rest_r, rest_c)], -1.0, overlap(boxes[rest_r], found_boxes[rest_c]))
            r2, c2 = assign(value, cfg.iou_fallback or 0.0, cfg.assignment)  # -1: under any threshold
            r, c = np.concatenate([r, rest_r[r2]]), np.concatenate([c, rest_c[c2]])
        return r, c

    def _age(self, frame: int) -> None:
        """Tracks unseen for more than max_missed frames are lost, and so are those that lived on their own
        predicted boxes for more than max_predicted (a ghost keeps finding a pose in its own box); lost ones
        past reid_frames are dropped, and unconfirmed ones the moment they miss (a one-frame false positive
        leaves no track behind)."""
        t = self.tracks
        unseen = frame - t.last_frame()
        t.lost |= (unseen > self.cfg.max_missed) | (frame - t.found > self.cfg.max_predicted)
        tentative_missed = (t.hits < self.cfg.confirm_hits) & (unseen > 0)
        keep = (unseen <= self.cfg.max_missed + self.cfg.reid_frames) & ~tentative_missed
        if not keep.all():
            self.tracks = t.subset(keep)


@dataclass
class Tracker:
    """Tracks for every category of ``joints`` (category -> keypoints per instance)."""

    cfg: TrackerConfig
    joints: Mapping[str, int]
    last_frame: int | None = None
    refused_frames: int = 0  # updates and predictions refused for coming out of order
    next_id: int = 1
    by_category: dict[str, CategoryTracker] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.by_category = {c: CategoryTracker(self.cfg, k) for c, k in self.joints.items()}

    @overload
    def update(self, frame: int, instances: Instances, image_size: tuple[int, int]) -> Instances: ...
    @overload
    def update(self, frame: int, instances: Sequence[Instances], image_size: tuple[int, int]) -> list[Instances]: ...

    def update(self, frame: int, instances: Instances | Sequence[Instances], image_size: tuple[int, int]
               ) -> Instances | list[Instances]:
        """The instances of ``frame`` (image ``image_size`` = (width, height)) with their track ids: one
        `Instances`, or several (e.g. one per pose network: robots and people have keypoint sets of
        different sizes). A frame at or before the last one changes nothing and gets no ids (counted in
        ``refused_frames``)."""
        parts = [instances] if isinstance(instances, Instances) else list(instances)
        ids = [np.full(len(p), NO_TRACK, np.int64) for p in parts]
        if self.last_frame is not None and frame <= self.last_frame:
            self.refused_frames += 1
        else:
            first, self.last_frame = self.last_frame is None, frame
            for category, tracker in self.by_category.items():
                where = [np.flatnonzero(p.categories == category) for p in parts]
                if not len(tracker.tracks) and not any(len(w) for w in where):
                    continue  # nothing of this category, before or now
                # a part of this category alone is taken as it is (no copy)
                found = [p if len(w) == len(p) else p[w] for p, w in zip(parts, where, strict=True) if len(w)]
                for f in found:
                    if f.keypoints is not None and f.keypoints.shape[1] != tracker.joints:
                        raise ValueError(f"tracker: {category} instances have {f.keypoints.shape[1]} keypoints, "
                                         f"its skeleton {tracker.joints}")
                if not found:
                    found = [Instances.empty(tracker.joints)]
                both = found[0] if len(found) == 1 else Instances.cat(found)
                mine, self.next_id = tracker.update(frame, both, image_size, self.next_id, first)
                counts = np.cumsum([0, *(len(w) for w in where)])
                for i, w in enumerate(where):
                    ids[i][w] = mine[counts[i]:counts[i + 1]]
        out = [p.with_track_ids(i) for p, i in zip(parts, ids, strict=True)]
        return out[0] if isinstance(instances, Instances) else out

    def predict(self, frame: int, image_size: tuple[int, int]) -> Instances:
        """Where the tracks still followed (not lost) should be at ``frame``: boxes clipped to the image, the
        track's last score, its id (no keypoints: the pose network finds them in the box). Tentative tracks
        too: a robot the detector finds in one frame and misses in the next is what these boxes recover; a pose
        found there confirms it. A frame before the last update's is refused like an out-of-order update (no
        boxes, counted in ``refused_frames``): the box filter would extrapolate backwards."""
        if self.last_frame is not None and frame < self.last_frame:
            self.refused_frames += 1
            return Instances.empty()
        parts = []
        for category, tracker in self.by_category.items():
            t = tracker.tracks
            keep = ~t.lost & (frame - t.found <= self.cfg.max_predicted)
            if not len(t):
                continue
            boxes = tracker.predicted(frame, image_size)[keep]
            parts.append(Instances(boxes, t.scores[keep], np.full(int(keep.sum()), category), None, t.ids[keep]))
        if len(parts) == 1:
            return parts[0]
        return Instances.cat(parts) if parts else Instances.empty()


def uncovered(predicted: Instances, detected: Instances, iou: float = 0.5, min_side: float = MIN_SIDE
              ) -> Instances:
    """The predicted boxes no detection of their category covers (IoU below ``iou``) and not too thin: the
    regions of interest the tracker adds where the detector missed (thesis 4.2)."""
    keep = np.ones(len(predicted), bool)
    for category in np.unique(predicted.categories):
        p = np.flatnonzero(predicted.categories == category)
        d = detected.of(str(category)).boxes
        if len(d):
            keep[p] &= iou_matrix(predicted.boxes[p], d).max(axis=1) < iou
    return predicted[keep & is_box(predicted.boxes, min_side)]
