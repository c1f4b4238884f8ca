"""Measuring the tracker (thesis 5.6): the descriptor's similarities, the motion prediction, and whole
trackers scored by HOTA / MOTA / IDF1.

Everything here reads ground truth from `seq_*` splits (a sequence per camera, instance ids stable over
its frames) and runs the same code the application does (`ropose.track`). Multi-object metrics come
from TrackEval (the reference HOTA implementation, MIT; motmetrics 1.4 no longer runs on NumPy 2),
ByteTrack from supervision (MIT), fed exactly the detections the other trackers get.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ropose.dataset.frame import SplitReader
from ropose.instances import NO_TRACK, Instances
from ropose.metrics.boxes import iou_matrix
from ropose.structures import Category, InstanceLabel, Visibility
from ropose.track.config import Method, SimilarityWeights, TrackerConfig
from ropose.track.descriptor import describe, pose_similarity
from ropose.track.motion import predict_boxes
from ropose.track.tracker import Tracker, Tracks, predict_tracks

THESIS_DIAGONAL = 800.0  # the thesis's 640x480 frames: its +-40 px noise scales with the image diagonal


@dataclass(frozen=True)
class GroundTruth:
    """One camera's stream of a sequence: per frame its number and the category's instances (boxes,
    keypoints with score 1 where the camera sees them, track ids = the label's instance ids)."""

    name: str
    image_size: tuple[int, int]
    frames: list[int]
    instances: list[Instances]


def ground_truth(reader: SplitReader, category: Category, name: str) -> list[GroundTruth]:
    """Every camera of a sequence split, in frame order."""
    out = []
    for camera in reader.cameras:
        intr = reader.metadata.cameras[camera]
        indices = reader.indices(camera)
        found = [camera_seen(reader.frame(camera, i).label.instances_of(category)) for i in indices]
        k = next((f.keypoints.shape[1] for f in found if f.keypoints is not None), 0)
        found = [f if f.keypoints is not None else f.with_keypoints(np.zeros((len(f), k, 3))) for f in found]
        out.append(GroundTruth(f"{name}/{camera}", (intr.width, intr.height), list(indices), found))
    return out


def camera_seen(labels: Sequence[InstanceLabel]) -> Instances:
    """`Instances.from_labels` with score 1 only for joints the camera sees (visibility 2): an occluded joint's
    labelled position is no finding, and the trackers compared must see what a camera does."""
    found = Instances.from_labels(labels)
    if found.keypoints is None:
        return found
    seen = [i.visibility() == Visibility.VISIBLE for i in labels if i.box is not None]  # from_labels' instances
    kp = found.keypoints.copy()
    kp[..., 2] = np.stack(seen) if seen else kp[..., 2]
    return found.with_keypoints(kp)


def displace(keypoints: np.ndarray, rng: np.random.Generator, image_size: tuple[int, int], sigma: float = 0.5,
             clip_px: float = 40.0, p_invisible: float = 0.0) -> np.ndarray:
    """Thesis 5.6.1's corrupted joints: each joint shifted by clip(N(0, sigma), -1, 1) x clip_px per axis
    (clip_px scaled from the thesis's 640x480 to this image's diagonal), and with ``p_invisible`` marked
    not found."""
    scale = clip_px * float(np.hypot(*image_size)) / THESIS_DIAGONAL
    out = keypoints.copy()
    out[..., :2] += np.clip(rng.normal(0.0, sigma, out[..., :2].shape), -1.0, 1.0) * scale
    if p_invisible > 0:
        out[..., 2] *= rng.random(out.shape[:-1]) >= p_invisible
    return out


def _pairs(gt: GroundTruth) -> list[tuple[int, int, int, int]]:
    """(frame position t, row in t, row in t + 1) for every instance seen in two consecutive frames."""
    out = []
    for t in range(len(gt.frames) - 1):
        a, b = gt.instances[t].track_ids, gt.instances[t + 1].track_ids
        for i, tid in enumerate(a.tolist()):  # type: ignore[union-attr]
            j = np.flatnonzero(b == tid)
            if len(j):
                out.append((t, i, t + 1, int(j[0])))
    return out


def consecutive_similarities(streams: Sequence[GroundTruth], weights: SimilarityWeights,
                             corrupt: Callable[[np.ndarray, tuple[int, int]], np.ndarray] | None = None
                             ) -> np.ndarray:
    """The pose similarity (eq. 4.9, no IoU) of every instance between consecutive frames (fig. 5.9),
    both frames' joints passed through ``corrupt`` where given; NaN where too few joint pairs compare."""
    values = []
    for gt in streams:
        for t, i, u, j in _pairs(gt):
            a, b = gt.instances[t].keypoints[i], gt.instances[u].keypoints[j]  # type: ignore[index]
            if corrupt is not None:
                a, b = corrupt(a[None], gt.image_size)[0], corrupt(b[None], gt.image_size)[0]
            da = describe(a[None], gt.instances[t].boxes[i][None], gt.image_size, 0.5)
            db = describe(b[None], gt.instances[u].boxes[j][None], gt.image_size, 0.5)
            sim, enough = pose_similarity(da, db, weights)
            values.append(float(sim[0, 0]) if enough[0, 0] else np.nan)
    return np.array(values)


def _same_frame_pairs(streams: Sequence[GroundTruth]) -> list[tuple[int, int, int, int, int]]:
    """(stream, frame, row, stream, frame, row) of every two instances of different tracks in one frame: the
    instances a tracker must tell apart (two arms of a `cross_*` stream)."""
    out = []
    for s, gt in enumerate(streams):
        for t, inst in enumerate(gt.instances):
            ids = inst.track_ids if inst.track_ids is not None else np.arange(len(inst))
            out += [(s, t, i, s, t, j) for i, j in itertools.combinations(range(len(inst)), 2) if ids[i] != ids[j]]
    return out


def other_instance_similarities(streams: Sequence[GroundTruth], weights: SimilarityWeights, limit: int,
                                rng: np.random.Generator) -> tuple[np.ndarray, str]:
    """The pose similarity between instances of *different* tracks: what the threshold must separate from the
    consecutive-frame values; at most ``limit`` pairs, and which pairs they are. Two tracks in one frame where
    any stream has them (another camera of the same scene can show the very same robot at that moment, so
    pairs across streams are the fallback: another stream, another frame)."""
    pairs = _same_frame_pairs(streams)
    source = "same frame, another track"
    if pairs:
        pick = rng.choice(len(pairs), min(limit, len(pairs)), replace=False)
        chosen = [pairs[k] for k in pick.tolist()]
    else:
        source = "another stream, another frame"
        pool = [(s, t, i) for s, gt in enumerate(streams) for t, inst in enumerate(gt.instances)
                for i in range(len(inst))]
        chosen = []
        for _ in range(limit if len(streams) >= 2 and pool else 0):
            a, b = pool[rng.integers(len(pool))], pool[rng.integers(len(pool))]
            if a[0] != b[0] and a[1] != b[1]:
                chosen.append((*a, *b))
    values = []
    for sa, ta, ia, sb, tb, ib in chosen:
        ga, gb = streams[sa], streams[sb]
        da = describe(ga.instances[ta].keypoints[ia][None], ga.instances[ta].boxes[ia][None],  # type: ignore
                      ga.image_size, 0.5)
        db = describe(gb.instances[tb].keypoints[ib][None], gb.instances[tb].boxes[ib][None],  # type: ignore
                      gb.image_size, 0.5)
        sim, enough = pose_similarity(da, db, weights)
        values.append(float(sim[0, 0]) if enough[0, 0] else np.nan)
    return np.array(values), source


@dataclass(frozen=True)
class Windows:
    """Every (instance, frame t) with at least one earlier observation: its history of up to S = H + 1 earlier
    observations newest first, as the tracker keeps them (keypoints (N, S, K, 2), visible (N, S, K), boxes
    (N, S, 4), frames (N, S), -1 where empty), the truth at t (boxes (N, 4), keypoints (N, K, 3)) and the
    stream's image size (N, 2)."""

    keypoints: np.ndarray
    visible: np.ndarray
    boxes: np.ndarray
    frames: np.ndarray
    at: np.ndarray
    truth_boxes: np.ndarray
    truth_keypoints: np.ndarray
    sizes: np.ndarray


def corrupted(inst: Instances, corrupt: Callable[[np.ndarray, tuple[int, int]], np.ndarray],
              image_size: tuple[int, int]) -> Instances:
    """An instance with its joints and its box corners passed through ``corrupt`` (the corners as two
    always-found points: a box predicted from corners sees the same noise as one from joints)."""
    corners = np.concatenate([inst.boxes.reshape(-1, 2, 2), np.ones((len(inst), 2, 1))], axis=2)
    c = corrupt(corners, image_size)[..., :2].reshape(-1, 4)
    boxes = np.concatenate([np.minimum(c[:, :2], c[:, 2:]), np.maximum(c[:, :2], c[:, 2:])], axis=1)
    return Instances(boxes, inst.scores, inst.categories, corrupt(inst.keypoints, image_size), inst.track_ids)


def history_windows(streams: Sequence[GroundTruth], history: int,
                    corrupt: Callable[[np.ndarray, tuple[int, int]], np.ndarray] | None = None) -> Windows:
    """The prediction task of thesis 5.6.2-5.6.3 over all streams (the history corrupted where asked,
    the truth never); ``history``: H, the motions the tracker weighs (`TrackerConfig.history`)."""
    slots = history + 1  # the tracker's `Tracks`: H motions between H + 1 observations
    rows: list[tuple[np.ndarray, ...]] = []
    for gt in streams:
        observed = [gt.instances[t] if corrupt is None else corrupted(gt.instances[t], corrupt, gt.image_size)
                    for t in range(len(gt.frames))]
        for t in range(1, len(gt.frames)):
            for i, tid in enumerate(gt.instances[t].track_ids.tolist()):  # type: ignore[union-attr]
                past = [(gt.frames[u], observed[u], np.flatnonzero(observed[u].track_ids == tid))
                        for u in range(t - 1, max(-1, t - 1 - slots), -1)]
                past = [(f, inst, j[0]) for f, inst, j in past if len(j)]
                if not past:
                    continue
                k = gt.instances[t].keypoints.shape[1]  # type: ignore[union-attr]
                kp, vis = np.zeros((slots, k, 2)), np.zeros((slots, k), bool)
                bx, fr = np.zeros((slots, 4)), np.full(slots, -1, np.int64)
                for s, (f, inst, j) in enumerate(past):
                    kp[s], vis[s] = inst.keypoints[j, :, :2], inst.keypoints[j, :, 2] >= 0.5
                    bx[s], fr[s] = inst.boxes[j], f
                rows.append((kp, vis, bx, fr, np.int64(gt.frames[t]), gt.instances[t].boxes[i],
                             gt.instances[t].keypoints[i], np.array(gt.image_size)))  # type: ignore[index]
    if not rows:
        return Windows(*(np.zeros((0,)) for _ in range(7)), np.zeros((0, 2), np.int64))
    return Windows(*(np.stack(c) for c in zip(*rows, strict=True)))


def predict_windows(w: Windows, method: Method, decay: float, enlarge: float = 0.2) -> tuple[np.ndarray, np.ndarray]:
    """(N, 4) predicted boxes and (N, K, 2) joints (method A's) at each window's frame, the boxes exactly as the
    tracker predicts them: its own state after the window's history (`replay`), its own prediction
    (`tracker.predict_tracks`, clipped to the image; method C's filter restarted where a border cuts a box).
    Method C's filter starts at the window's oldest observation, the tracker's at the track's birth."""
    _, joints = predict_boxes(Method.JOINTS, w.keypoints, w.visible, w.boxes, w.frames, w.at, decay, enlarge)
    cfg = TrackerConfig(method=method, decay=decay, box_enlarge=enlarge, history=max(w.frames.shape[1] - 1, 1))
    boxes = np.zeros((len(w.at), 4))
    for size in {tuple(int(v) for v in s) for s in w.sizes.tolist()}:
        rows = np.flatnonzero((w.sizes == size).all(axis=1))
        boxes[rows] = predict_tracks(cfg, replay(w, rows, (size[0], size[1])), w.at[rows], (size[0], size[1]))
    return boxes, joints


def replay(w: Windows, rows: np.ndarray, image_size: tuple[int, int]) -> Tracks:
    """The tracker's tracks after the histories of the windows at ``rows`` (one track each): born from the
    oldest observation, then every newer one pushed as `Tracks.observe` does, oldest first."""
    n, slots = len(rows), w.frames.shape[1]
    kp, vis, boxes, frames = w.keypoints[rows], w.visible[rows], w.boxes[rows], w.frames[rows]
    oldest, r = (frames >= 0).sum(axis=1) - 1, np.arange(n)
    scored = np.concatenate([kp[r, oldest], vis[r, oldest][..., None].astype(np.float64)], axis=2)
    desc = describe(scored, boxes[r, oldest], image_size, 0.5)
    tracks = Tracks.born(r.astype(np.int64), frames[r, oldest], kp[r, oldest], vis[r, oldest], boxes[r, oldest],
                         np.ones(n), desc, slots)
    for slot in range(slots - 2, -1, -1):  # the history's filled slots are 0..oldest: newer ones, in time order
        step = np.flatnonzero(slot < oldest)
        if len(step):
            tracks.push(step, frames[step, slot], kp[step, slot], vis[step, slot], boxes[step, slot], image_size)
    return tracks


def joint_errors(w: Windows, decay: float) -> np.ndarray:
    """Per window, the mean pixel distance of the predicted joints to the truth, over joints in the image
    at t and seen in the history (fig. 5.10's measure); NaN where none."""
    _, joints = predict_windows(w, Method.JOINTS, decay)
    ok = (w.truth_keypoints[..., 2] >= 0.5) & w.visible.any(axis=1)
    dist = np.linalg.norm(joints - w.truth_keypoints[..., :2], axis=2)
    return np.where(ok.any(axis=1), (dist * ok).sum(axis=1) / np.maximum(ok.sum(axis=1), 1), np.nan)


def box_f1(ious: np.ndarray, threshold: float) -> float:
    """F1 of one predicted box per ground-truth box: a hit at IoU >= threshold is a true positive, a miss
    both a false positive and a false negative (so F1 is the hit rate)."""
    if len(ious) == 0:
        return float("nan")
    tp = float((ious >= threshold).sum())
    return 2 * tp / (2 * tp + 2 * (len(ious) - tp))


def box_ious(predicted: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Row-wise IoU of two (N, 4) xyxy box arrays."""
    lt, rb = np.maximum(predicted[:, :2], truth[:, :2]), np.minimum(predicted[:, 2:], truth[:, 2:])
    inter = np.prod(np.clip(rb - lt, 0, None), axis=1)
    union = np.prod(predicted[:, 2:] - predicted[:, :2], axis=1) + np.prod(truth[:, 2:] - truth[:, :2], axis=1) - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


# ---- whole trackers ----------------------------------------------------------------------------------

TrackFn = Callable[[int, Instances, tuple[int, int]], Instances]


def kinematic_tracker(cfg: TrackerConfig, joints: int, category: str) -> TrackFn:
    tracker = Tracker(cfg, {category: joints})
    return lambda frame, found, size: tracker.update(frame, found, size)


def iou_tracker(cfg: TrackerConfig, category: str) -> TrackFn:
    """The same lifecycle, matching by box overlap alone (similarity = IoU): the plain baseline."""
    plain = cfg.model_copy(update={"iou_weight": 1.0, "reid_frames": 0, "iou_fallback": None})
    tracker = Tracker(plain, {category: 0})
    return lambda frame, found, size: tracker.update(frame, found.with_keypoints(np.zeros((len(found), 0, 3))), size)


def bytetrack_lost_frames(fps: float) -> int:
    """Frames ByteTrack (`bytetrack`) keeps a lost track for, as its own instance computes them."""
    import supervision as sv

    return int(sv.ByteTrack(frame_rate=max(1, round(fps))).max_time_lost)


def bytetrack(fps: float) -> TrackFn:
    """supervision's ByteTrack (its defaults, the stream's frame rate)."""
    import supervision as sv

    tracker = sv.ByteTrack(frame_rate=max(1, round(fps)))

    def update(frame: int, found: Instances, size: tuple[int, int]) -> Instances:
        det = sv.Detections(xyxy=found.boxes.reshape(-1, 4).astype(np.float32), confidence=found.scores.astype(
            np.float32), class_id=np.zeros(len(found), int), data={"row": np.arange(len(found))})
        out = tracker.update_with_detections(det)
        ids = np.full(len(found), NO_TRACK, np.int64)
        if len(out):
            ids[out.data["row"]] = out.tracker_id
        return found.with_track_ids(ids)

    return update


def run_tracker(track: TrackFn, detections: Sequence[Instances], frames: Sequence[int], size: tuple[int, int]
                ) -> list[Instances]:
    return [track(f, d.with_track_ids(np.full(len(d), NO_TRACK)), size) for f, d in zip(frames, detections,
                                                                                          strict=True)]


def mot_metrics(truth: Sequence[Instances], tracked: Sequence[Instances]) -> dict[str, float]:
    """HOTA (with DetA, AssA), MOTA, IDF1 and ID switches by TrackEval, IoU similarity; only tracked
    instances (an id) count as the tracker's output. Empty where the stream has no ground truth."""
    return mot_over_streams([(truth, tracked)])


def _sequence(truth: Sequence[Instances], tracked: Sequence[Instances]) -> dict[str, dict[str, Any]]:
    """TrackEval's per-sequence results (HOTA, CLEAR, Identity) of one stream: raw counts, so streams pool."""
    from trackeval.metrics import CLEAR, HOTA, Identity

    gt_map: dict[int, int] = {}
    tr_map: dict[int, int] = {}
    gt_ids, tr_ids, sims = [], [], []
    for gt, tr in zip(truth, tracked, strict=True):
        ids = tr.track_ids if tr.track_ids is not None else np.full(len(tr), -1, np.int64)  # none: untracked
        keep = ids >= 0
        g = np.array([gt_map.setdefault(int(i), len(gt_map)) for i in gt.track_ids.tolist()], int)  # type: ignore
        t = np.array([tr_map.setdefault(int(i), len(tr_map)) for i in ids[keep].tolist()], int)
        gt_ids.append(g)
        tr_ids.append(t)
        sims.append(iou_matrix(gt.boxes, tr.boxes[keep]))
    data = {"num_timesteps": len(truth), "num_gt_dets": int(sum(len(g) for g in gt_ids)),
            "num_tracker_dets": int(sum(len(t) for t in tr_ids)), "num_gt_ids": len(gt_map),
            "num_tracker_ids": len(tr_map), "gt_ids": gt_ids, "tracker_ids": tr_ids, "similarity_scores": sims}
    return {"hota": HOTA().eval_sequence(data), "clear": CLEAR({"PRINT_CONFIG": False}).eval_sequence(data),
            "ident": Identity({"PRINT_CONFIG": False}).eval_sequence(data)}


def mot_over_streams(streams: Sequence[tuple[Sequence[Instances], Sequence[Instances]]]) -> dict[str, float]:
    """`mot_metrics` of several streams (truth, tracked per frame) pooled as TrackEval combines sequences: the
    raw counts summed over streams, the ratios computed once (a stream without ground truth still brings its
    false tracks). A tracker's ids restart with each stream. Empty where no stream has ground truth."""
    from trackeval.metrics import CLEAR, HOTA, Identity

    seqs = {str(i): _sequence(truth, tracked) for i, (truth, tracked) in enumerate(streams)}
    if not seqs or not sum(s["clear"]["CLR_TP"] + s["clear"]["CLR_FN"] for s in seqs.values()):
        return {}
    hota = HOTA().combine_sequences({k: s["hota"] for k, s in seqs.items()})
    clear = CLEAR({"PRINT_CONFIG": False}).combine_sequences({k: s["clear"] for k, s in seqs.items()})
    ident = Identity({"PRINT_CONFIG": False}).combine_sequences({k: s["ident"] for k, s in seqs.items()})
    return {"hota": float(np.mean(hota["HOTA"])), "deta": float(np.mean(hota["DetA"])),
            "assa": float(np.mean(hota["AssA"])), "mota": float(clear["MOTA"]), "idf1": float(ident["IDF1"]),
            "id_switches": float(clear["IDSW"]), "fragmentations": float(clear["Frag"])}
