"""PCK split by the reference length: the bins partition the counted instances, shortest first."""

from __future__ import annotations

import numpy as np

from ropose.evaluate.pose import pck_by_reference
from ropose.metrics.keypoints import KeypointErrors


def test_bins_partition_the_instances_and_show_the_short_references() -> None:
    ref = np.array([2.0, 4.0, 10.0, 20.0, 40.0, 80.0, 0.0, 30.0])
    # every joint 3 px off: within 0.2 x ref only where ref >= 15; instance 6 has no reference
    dist = np.full((8, 3), 3.0)
    dist[7] = np.nan  # no joint counts
    rows = pck_by_reference(KeypointErrors(dist, ref), alphas=(0.2,), bins=2)
    assert [r["instances"] for r in rows] == [3, 3]  # ref 2, 4, 10 | 20, 40, 80
    assert rows[0]["pck_0.2"] == 0.0 and rows[1]["pck_0.2"] == 1.0
    assert rows[0]["ref_min_px"] == 2.0 and rows[1]["ref_max_px"] == 80.0
    assert rows[0]["px_median"] == 3.0
    assert pck_by_reference(KeypointErrors(np.full((2, 3), np.nan), np.ones(2))) == []
