"""`params.yaml: finetune`: what mining admits as a label, and how the detector's heads are finetuned on it."""

from __future__ import annotations

from pydantic import Field, model_validator

from ropose.detect.config import DetectTrainConfig, Freeze
from ropose.schedules import LrSchedule
from ropose.structures import Strict
from ropose.training_config import OptimizerName


class MiningConfig(Strict):
    """Which frames become training samples: those where the tracker's predicted box, which no detection
    covered, led to a pose with at least ``min_joints`` joints scoring ``keypoint_score`` or more."""

    min_joints: int = Field(5, ge=1, description="joints above keypoint_score the pose in a predicted box needs")
    keypoint_score: float = Field(0.5, ge=0, le=1, description="a joint counts as found at this score")
    box_enlarge: float = Field(0.075, ge=0, description="the joints' box grown by this x its diagonal per side "
                               "(the labels' boxes hold the links' pixels too: reports/bench/mined_box.md)")
    min_box_side: float = Field(8.0, ge=0, description="px; a mined box thinner than this is not admitted")
    max_inside: float = Field(0.5, ge=0, le=1, description="a mined box lying this much (its own area's share) "
                              "inside a detection (of any category) is that detection's, not a miss")
    every: int = Field(1, ge=1, description="keep every n-th admitted frame of a sequence (near-duplicates)")
    referee_joints: int | None = Field(12, ge=1, description="a robot the person network poses with this many joints "
                                       "at keypoint_score or more is a person taken for one (None: no referee)")
    referee_margin: float = Field(0.1, ge=0, le=1, description="... where the person network's mean joint score is "
                                  "at least the robot network's less this")


class FinetuneTrainConfig(DetectTrainConfig):
    """The detector's training settings, with the thesis's finetune defaults: SGD at a small constant lr,
    no momentum, only the detection heads trained."""

    epochs: int = Field(default=3, ge=1)
    optimizer: OptimizerName = "sgd"
    lr: float = Field(default=1e-5, gt=0)
    lr_schedule: LrSchedule = "exponential"
    lr_decay: float = Field(default=0.0, ge=0, description="0: a constant lr")
    warmup_steps: int = Field(default=0, ge=0)
    momentum: float = Field(default=0.0, ge=0)
    weight_decay: float = Field(default=0.0, ge=0)
    freeze: Freeze = "backbone"
    tune_threshold: bool = Field(default=False, description="keep the parent detector's score cuts")


class FinetuneConfig(Strict):
    mining: MiningConfig = MiningConfig()
    train: FinetuneTrainConfig = FinetuneTrainConfig()
    original_share: float = Field(1.0, ge=0, description="original training frames mixed in per mined frame")
    curve_epochs: int = Field(5, ge=1, description="epochs measured on the held-out part for the curve "
                              "(at least train.epochs; the model kept is the one after train.epochs)")

    @model_validator(mode="after")
    def _one_schedule_for_the_curve(self) -> FinetuneConfig:
        # the curve trains max(curve_epochs, epochs) epochs in one run: a cosine schedule over that many is not
        # the schedule a train.epochs run would follow, so the model kept would not be the one asked for
        if self.train.lr_schedule == "cosine" and self.curve_epochs > self.train.epochs:
            raise ValueError(f"finetune.train.lr_schedule: cosine needs finetune.curve_epochs ({self.curve_epochs})"
                             f" <= finetune.train.epochs ({self.train.epochs}); use exponential, or equal epochs")
        return self
