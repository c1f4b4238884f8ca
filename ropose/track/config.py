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
    """A: per-joint motion, the box from the predicted joints; B: the two box corners' motion."""

    JOINTS = "joints"
    CORNERS = "corners"


class Assignment(StrEnum):
    GREEDY = "greedy"
    HUNGARIAN = "hungarian"


class TrackerConfig(Strict):
    """`params.yaml: track` (thesis values where it gives them)."""

    similarity_threshold: float = Field(0.65, ge=0, le=1, description="the least similarity that matches")
    angle_weight: float = Field(0.5, ge=0, le=1, description="w_alpha of eq. 4.8 (the length takes the rest)")
    iou_weight: float = Field(0.25, ge=0, le=1, description="w_IoU of eq. 4.10")
    min_pairs: int = Field(3, ge=1, description="joint pairs visible in both that a pose comparison needs")
    keypoint_score: float = Field(0.5, ge=0, le=1, description="a keypoint at this score or above is seen")
    assignment: Assignment = Assignment.GREEDY
    confirm_hits: int = Field(1, ge=1, description="matches before a track reports its id")
    max_missed: int = Field(10, ge=0, description="frames unseen before a track is lost")
    max_predicted: int = Field(10, ge=0, description="frames a track lives on poses found in its own predicted "
                               "boxes, without an instance of the detector's")
    reid_threshold: float = Field(0.8, ge=0, le=1, description="pose similarity that gives a lost id back")
    reid_frames: int = Field(100, ge=0, description="frames a lost track waits for re-identification")
    history: int = Field(10, ge=1, description="H: motions the prediction weighs")
    decay: float = Field(0.3, description="k of the history weights exp(-k h)")
    method: Method = Method.JOINTS
    box_enlarge: float = Field(0.2, ge=0, description="method A's box: the joints' box grown by this share")

    def weights(self) -> SimilarityWeights:
        return SimilarityWeights(self.angle_weight, self.iou_weight, self.min_pairs)
