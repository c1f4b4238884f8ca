"""A generating stage's per-split result reports its manifest's counts under the split's name."""

from __future__ import annotations

from pathlib import Path

from ropose.dataset.resume import SplitResult
from ropose.dataset.schema import Manifest


def test_counts_are_keyed_by_split_and_category() -> None:
    manifest = Manifest(frames=5, cameras=["cam0"], images=5, instances={"robot": 5, "person": 2},
                        redundant_frames=1)
    result = SplitResult("val", Path("val"), manifest, rendered=3, reused=2)
    assert result.counts() == {"val.images": 5, "val.redundant_frames": 1,
                               "val.instances.robot": 5, "val.instances.person": 2}
