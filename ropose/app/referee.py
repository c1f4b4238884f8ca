"""One category's pose network asked about another's instances: a robot box the person network poses as
confidently as the robot network does is a person taken for a robot (the detector's commonest mistake on far,
dark people; docs/stages/finetune.md). The application drops such robots; the finetune's mining refuses them."""

from __future__ import annotations

import numpy as np

from ropose.instances import Instances
from ropose.pose.predict import PoseEstimator
from ropose.track.descriptor import mean_scores, visible_joints


def taken_for(judge: PoseEstimator, image: np.ndarray, posed: Instances, joints: int, margin: float,
              keypoint_score: float) -> np.ndarray:
    """(N,) which of the posed instances ``judge`` (another category's network) poses with at least ``joints``
    joints scoring ``keypoint_score`` or more and a mean joint score (a joint not found counts 0) at least their
    own less ``margin``: instances of the judge's category."""
    if not len(posed) or posed.keypoints is None:
        return np.zeros(len(posed), bool)
    asked = Instances(posed.boxes, posed.scores, np.full(len(posed), judge.category))
    theirs = judge.predict([image], [asked])[0].keypoints
    sure = visible_joints(theirs, keypoint_score).sum(axis=1) >= joints  # type: ignore[arg-type]
    return sure & (mean_scores(theirs) >= mean_scores(posed.keypoints) - margin)  # type: ignore[arg-type]
