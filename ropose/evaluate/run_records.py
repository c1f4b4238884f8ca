"""Scoring what `ropose run` wrote (its JSON lines) against a labelled split, with the project's own
metrics: PCK against the thesis's reference length (a robot the run did not find counts all its
joints wrong, as the end-to-end evaluation does) and HOTA / MOTA / IDF1 of its track ids. Reading
the file the command wrote, not its objects, keeps the command and the evaluation from drifting apart.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from scipy.optimize import linear_sum_assignment

from ropose.dataset.frame import SplitReader
from ropose.errors import DataError
from ropose.evaluate.tracking import mot_over_streams
from ropose.instances import Instances
from ropose.metrics.boxes import iou_matrix
from ropose.metrics.keypoints import THRESHOLDS, KeypointErrors
from ropose.pose.data import reference_length
from ropose.skeleton import get_skeleton
from ropose.structures import Category, Visibility


def score_records(records: Iterable[Mapping[str, Any]], reader: SplitReader, category: Category = Category.ROBOT,
                  match_iou: float = 0.5) -> dict[str, float]:
    """The run's ``category`` instances against the labels of ``reader``'s frames (matched by the record's
    name, camera/index), one-to-one at IoU >= ``match_iou``; a frame the run reported unreadable counts its
    instances as missed."""
    from ropose.app.outputs import records_to_instances

    skeleton_name = reader.metadata.skeletons.get(category.value, "arm7")
    skeleton = get_skeleton(skeleton_name)
    pred, gt, valid, refs = [], [], [], []
    streams: dict[str, tuple[list[Instances], list[Instances]]] = {}  # ids restart with each camera's stream
    found = total = 0
    for rec in records:
        camera, _, index = str(rec["name"]).partition("/")
        if not index.isdigit():
            continue
        try:
            frame = reader.frame(camera, int(index))
        except DataError:
            continue  # the label itself cannot be read: nothing to score against
        w, h = frame.intrinsics.width, frame.intrinsics.height
        labels = [i for i in frame.label.instances_of(category) if i.box is not None]
        # a frame the run could not read still holds its instances: missed, not left out of the count
        mine = Instances.empty() if rec.get("error") else records_to_instances(rec, category.value)
        truth = Instances.from_labels(labels)
        iou = iou_matrix(truth.boxes, mine.boxes)
        rows, cols = linear_sum_assignment(-iou) if iou.size else (np.zeros(0, int), np.zeros(0, int))
        ok = iou[rows, cols] >= match_iou
        matched = dict(zip(rows[ok].tolist(), cols[ok].tolist(), strict=True))
        for r, label in enumerate(labels):
            total += 1
            vis = label.visibility() != Visibility.OUTSIDE
            guess = np.full((len(label.keypoints), 2), np.inf)
            if r in matched and mine.keypoints is not None and mine.keypoints.shape[1] == len(label.keypoints):
                found += 1
                guess = mine.keypoints[matched[r], :, :2]
            pred.append(guess)
            gt.append(label.uv())
            valid.append(vis)
            refs.append(reference_length(label, category, skeleton, w, h))
        streams.setdefault(camera, ([], []))[0].append(truth)
        streams[camera][1].append(mine)
    out: dict[str, float] = {"instances": total, "found_fraction": round(found / total, 5) if total else 0.0}
    if not total:
        return out
    # a joint of a robot the run missed (NaN guess) sits at infinity: it counts, and it is wrong
    errors = KeypointErrors.compute(np.stack(pred), np.stack(gt), np.stack(valid), np.array(refs))
    for alpha in THRESHOLDS:
        out[f"pck_{alpha}"] = round(errors.pck(alpha)[1], 5)
    out |= {f"track.{k}": round(v, 5) for k, v in mot_over_streams(list(streams.values())).items()}
    return out
