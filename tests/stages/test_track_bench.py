"""The tracking benchmark's tracker line-up and report text (the stage itself runs under DVC)."""

from __future__ import annotations

from ropose.track.config import TrackerConfig
from stages import track_bench


def test_a_kinematic_tracker_without_reidentification_runs_beside_bytetrack() -> None:
    names = track_bench.trackers(TrackerConfig(), 7, "robot", 10.0)
    assert {"kinematic", "kinematic_no_reid", "bytetrack"} <= set(names)


def test_the_report_says_each_trackers_lifecycle() -> None:
    text = track_bench.lifecycles(TrackerConfig(max_missed=10, reid_frames=100), 10.0)
    assert "lost after 10 frames" in text and "100 more" in text and "ByteTrack keeps a lost track 10 frames" in text
