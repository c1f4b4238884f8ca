"""`params.yaml: detector`: the network, its data and its training, validated without importing torch or
torchvision (the builders, datasets and loop that use them: model.py, data.py, train.py)."""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import Field, ValidationInfo, field_validator

from ropose.structures import Category, Strict
from ropose.training_config import OptimizerName, TrainConfig

DetectorFamily = Literal["fcos_resnet18", "fcos_resnet34", "fcos_mobilenet_v3", "ssdlite_mobilenet_v3"]
# Label 0 is the background in torchvision's detection models.
CLASSES: tuple[Category, ...] = (Category.ROBOT, Category.PERSON)


def check_class_scores(scores: dict[str, float], field: str | None) -> dict[str, float]:
    """Per-class score cuts: each a known class, each in [0, 1]; the error names the field and the class."""
    names = [c.value for c in CLASSES]
    for name, t in scores.items():
        if name not in names or not 0 <= t <= 1:
            raise ValueError(f"{field}: {name}={t} (classes {names}, scores in [0, 1])")
    return scores


class DetectorConfig(Strict):
    family: DetectorFamily = "fcos_resnet18"
    input_size: tuple[int, int] = Field(default=(288, 384), description="network input (H, W); images are resized")
    fpn_channels: int = Field(default=128, ge=64, multiple_of=32,
                              description="FPN and head width (FCOS; its heads use GroupNorm with 32 groups)")
    head_convs: int = Field(default=2, ge=1, description="conv layers per FCOS head branch (torchvision: 4)")
    score_threshold: float = Field(default=0.3, ge=0, le=1)
    nms_iou: float = Field(default=0.5, gt=0, le=1)
    max_detections: int = Field(default=20, ge=1)
    pretrained_backbone: str | None = Field(default=None, description="local .pth state dict of the backbone")
    flip_test: bool = Field(default=False, description="inference also runs the mirrored image and fuses the views")
    test_scales: list[Annotated[float, Field(gt=0)]] = Field(
        default_factory=list, description="more input sizes, as multiples of input_size, that inference also "
        "runs at, fused with input_size's views")
    class_thresholds: dict[str, float] = Field(
        default_factory=dict, description="a class's own score cut, above score_threshold (train_detector tunes "
        "them on val); a class not named uses score_threshold")

    single_view_thresholds: dict[str, float] = Field(
        default_factory=dict, description="each class's cut when run without the test-time views (input_size "
        "alone, as a live stream may): `single_view()`; train_detector tunes them on val too")

    @field_validator("class_thresholds", "single_view_thresholds")
    @classmethod
    def _known_classes(cls, v: dict[str, float], info: ValidationInfo) -> dict[str, float]:
        return check_class_scores(v, info.field_name)

    @property
    def has_test_views(self) -> bool:
        return self.flip_test or bool(self.test_scales)

    def single_view(self) -> DetectorConfig:
        """This detector without its test-time views, each class cut at its single-view threshold."""
        if not self.has_test_views:
            return self
        return self.model_copy(update={"flip_test": False, "test_scales": [], "single_view_thresholds": {},
                                       "class_thresholds": self.single_view_thresholds or self.class_thresholds})

    def min_scores(self) -> dict[Category, float]:
        """The score each class's detections must reach (the model itself cuts at score_threshold)."""
        return {c: max(self.score_threshold, self.class_thresholds.get(c.value, 0.0)) for c in CLASSES}

    @field_validator("input_size")
    @classmethod
    def _positive(cls, v: tuple[int, int]) -> tuple[int, int]:
        if any(s <= 0 or s % 32 for s in v):
            raise ValueError(f"input_size (H, W) must be positive multiples of 32, got {v}")
        return v

    @property
    def num_classes(self) -> int:
        return len(CLASSES) + 1


# Inference-only settings: training never uses them (epochs are validated on the plain view), so a
# change neither restarts a training run nor changes its weights; the export applies them.
TEST_TIME_FIELDS = frozenset({"flip_test", "test_scales"})
# what the export settles after training: never part of what makes a training run resumable
EXPORT_FIELDS = TEST_TIME_FIELDS | {"class_thresholds", "single_view_thresholds"}


class DetectAugmentConfig(Strict):
    enabled: bool = True
    scale: float = Field(default=0.25, ge=0, lt=1, description="zoom drawn from 1 +- scale")
    translation: float = Field(default=0.1, ge=0, description="shift drawn from +- this fraction of the image")
    flip: float = Field(default=0.5, ge=0, le=1)


class DetectDataConfig(Strict):
    min_box_side: float = Field(default=2.0, ge=0, description="px in the image; thinner boxes are dropped")
    skip_unreadable: bool = Field(default=False, description="leave out and count frames whose image cannot be "
                                  "read (found before epoch 0) instead of stopping at the first")
    augment: DetectAugmentConfig = DetectAugmentConfig()


Freeze = Literal["none", "backbone"]


class DetectTrainConfig(TrainConfig):
    after_training: ClassVar[frozenset[str]] = frozenset({"tune_threshold"})

    batch_size: int = Field(default=8, ge=1)
    optimizer: OptimizerName = "adamw"
    lr_decay: float = Field(default=0.1, ge=0, description="k of the exponential schedule")
    warmup_steps: int = Field(default=100, ge=0, description="linear warm-up from lr0 / 100")
    weight_decay: float = Field(default=1e-4, ge=0)
    grad_clip: float | None = Field(default=10.0, gt=0)
    freeze: Freeze = Field(default="none", description="none: train all layers; backbone: only the heads")
    tune_threshold: bool = Field(default=True, description="after training, cut each class at the score that "
                                 "maximises its F1@0.5 on val (else at the model's score_threshold)")
