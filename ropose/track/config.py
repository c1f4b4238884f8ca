"""The tracker's settings (`params.yaml: track`): kept apart from the tracker so that reading params
does not import it (every stage reads params; none but the application runs the tracker)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from pydantic import Field

from ropose.structures import Strict


@dataclass(frozen=True)
class SimilarityWeights:
    """How the parts mix: ``angle`` (w_alpha of eq. 4.8; the length takes 1 - angle), ``iou`` (w_IoU of
    eq. 4.10) and the fewest joint pairs a pose comparison needs (thesis footnote 4: three)."""

    angle: float = 0.5
    iou: float = 0.25
    min_pairs: int = 3


class Method(StrEnum):
    """A: per-joint motion, the box from the predicted joints; B: the two box corners' motion; C: a
    constant-velocity Kalman filter on the box."""

    JOINTS = "joints"
    CORNERS = "corners"
    KALMAN = "kalman"


class Assignment(StrEnum):
    GREEDY = "greedy"
    HUNGARIAN = "hungarian"


class TrackerConfig(Strict):
    """`params.yaml: track` (thesis values where it gives them)."""

    similarity_threshold: float = Field(0.65, ge=0, le=1, description="the least similarity that matches")
    angle_weight: float = Field(0.5, ge=0, le=1, description="w_alpha of eq. 4.8 (the length takes the rest)")
    iou_weight: float = Field(0.25, ge=0, le=1, description="w_IoU of eq. 4.10")
    min_pairs: int = Field(3, ge=1, description="joint pairs visible in both that a pose comparison needs")
    gate: float | None = Field(3.0, gt=0, description="poses are compared only between boxes whose centres lie "
                               "within this many box diagonals (null: every pair)")
    keypoint_score: float = Field(0.5, ge=0, le=1, description="a keypoint at this score or above is seen")
    assignment: Assignment = Assignment.GREEDY
    iou_fallback: float | None = Field(0.2, ge=0, le=1, description="a second pass matches what the chains "
                                       "left by box overlap alone at this IoU (null: the thesis's one pass)")
    overlap_veto: float | None = Field(None, ge=0, le=1, description="the overlap pass leaves a pair whose poses "
                                       "compare under this similarity (null: any pair whose poses compare)")
    confirm_hits: int = Field(2, ge=1, description="matches before a track reports its id (the stream's first "
                              "frame confirms at once)")
    max_missed: int = Field(10, ge=0, description="frames unseen before a track is lost")
    max_predicted: int = Field(10, ge=0, description="frames a track lives on poses found in its own predicted "
                               "boxes, without an instance of the detector's")
    reid_threshold: float = Field(0.8, ge=0, le=1, description="pose similarity that gives a lost id back")
    reid_frames: int = Field(100, ge=0, description="frames a lost track waits for re-identification (0: no "
                             "re-identification by pose alone, of lost or missed tracks)")
    history: int = Field(10, ge=1, description="H: motions the prediction weighs")
    decay: float = Field(0.3, description="k of the history weights exp(-k h)")
    method: Method = Method.KALMAN
    box_enlarge: float = Field(0.2, ge=0, description="method A's box: the joints' box grown by this share")

    def weights(self) -> SimilarityWeights:
        return SimilarityWeights(self.angle_weight, self.iou_weight, self.min_pairs)


class TrackBenchConfig(Strict):
    """`params.yaml: track_bench`: how the tracking benchmark corrupts ground truth (thesis 5.6.1) and
    what it sweeps."""

    noise_sigma: float = Field(0.5, gt=0, description="joint shift clip(N(0, sigma), -1, 1) x noise_clip_px")
    noise_clip_px: float = Field(40.0, ge=0, description="at 640x480; scaled to the image diagonal")
    p_invisible: float = Field(0.1, ge=0, le=1, description="chance a joint is marked not found")
    p_missed: float = Field(0.1, ge=0, le=1, description="chance a ground-truth detection is dropped (a "
                            "detector's miss) in the multi-object runs on ground truth")
    box_jitter: float = Field(0.03, ge=0, description="ground-truth boxes shifted by N(0, this x their size)")
    decays: list[float] = Field(default_factory=lambda: [-0.5, -0.2, 0.0, 0.1, 0.2, 0.3, 0.5, 0.8, 1.2, 2.0],
                                min_length=1, description="the k values of fig. 5.10")
    tsne_samples: int = Field(1500, ge=0, description="descriptors embedded by t-SNE (0: no plot)")
    negative_pairs: int = Field(3000, ge=0, description="pairs of different instances for the histogram")
    recover_iou: float = Field(0.5, ge=0, le=1, description="a box finds a ground-truth robot at this IoU")
