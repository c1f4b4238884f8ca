"""`params.yaml: pose`: the keypoint network, its crops, its decoding and its training, validated without
importing torch (the modules that use them: model.py, data.py, decode.py, train.py)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from ropose.composite.photometric import PhotometricConfig
from ropose.pose.crop import AugmentConfig
from ropose.structures import Strict
from ropose.training_config import TrainConfig

BackboneName = Literal["resnet18", "resnet34", "resnet50"]
BACKBONE_STRIDE = 32  # ResNet C5: what the input size must be a multiple of


class PoseModelConfig(Strict):
    backbone: BackboneName = "resnet18"
    num_joints: int = Field(default=7, ge=1)
    background_map: bool = Field(default=True, description="one extra output map: 1 off the skeleton, 0 on it")
    facing_map: bool = Field(default=False, description="one more map, the last: 1 where the person faces the "
                             "camera, 0 where they turn their back (a person's left and right follow from it)")
    sides: Literal["body", "viewer"] = Field(default="body", description="body: each left/right joint its own "
                                             "channel; viewer: a pair's channels are the viewer's sides (the "
                                             "body's where the person faces the camera, swapped where not), turned "
                                             "into the body's by the facing map when decoding")
    deconv_channels: int = Field(default=256, ge=1)
    deconv_layers: int = Field(default=3, ge=1, le=5, description="each doubles the resolution of C5")
    input_size: tuple[int, int] = Field(default=(256, 192), description="network input (H, W), multiples of 32")
    pretrained_weights: str | None = Field(default=None, description="local .pth state dict of the backbone")
    skips: bool = Field(default=False, description="lateral 1x1 connections from C4, C3, C2 into the deconvolutions")

    @field_validator("input_size")
    @classmethod
    def _multiple_of_stride(cls, v: tuple[int, int]) -> tuple[int, int]:
        if any(s <= 0 or s % BACKBONE_STRIDE for s in v):
            raise ValueError(f"input_size (H, W) must be positive multiples of {BACKBONE_STRIDE}, got {v}")
        return v

    @model_validator(mode="after")
    def _viewer_sides_need_facing(self) -> PoseModelConfig:
        if self.sides == "viewer" and not self.facing_map:
            raise ValueError("sides: viewer needs facing_map: true (the facing map turns them into the body's)")
        return self

    def without_start_weights(self) -> PoseModelConfig:
        """The same architecture from random weights: a checkpoint carries its own, a speed benchmark or an
        untrained baseline needs none."""
        return self.model_copy(update={"pretrained_weights": None})

    @property
    def num_maps(self) -> int:
        return self.num_joints + int(self.background_map) + int(self.facing_map)

    @property
    def heatmap_size(self) -> tuple[int, int]:
        """(h, w) of the output maps: H/4, W/4 with the default three deconvolutions."""
        scale = 2**self.deconv_layers
        return (self.input_size[0] // BACKBONE_STRIDE * scale, self.input_size[1] // BACKBONE_STRIDE * scale)


class PoseDataConfig(Strict):
    category: Literal["robot", "person"] = "robot"
    input_size: tuple[int, int] = Field(default=(256, 192), description="network input (H, W)")
    stride: int = Field(default=4, ge=1, description="input pixels per heatmap pixel")
    sigma: float = Field(default=2.0, gt=0, description="Gaussian of the keypoint maps, heatmap pixels")
    box_enlarge: float = Field(default=0.2, ge=0, description="each side out by this x the box diagonal")
    min_visible: int = Field(default=2, ge=1, description="instances with fewer joints in the image are skipped")
    detection_enlarge: float = Field(default=0.1, ge=0, description="a detector box's sides out by this x its "
                                     "diagonal (detector boxes hold the whole body, keypoint boxes only the joints)")
    flip_pairs: tuple[tuple[str, str], ...] | None = Field(default=None, description="left/right keypoint pairs a "
                                                           "mirror swaps, by name (null: the skeleton's own)")
    augment: AugmentConfig = AugmentConfig()
    photometric: PhotometricConfig | None = Field(default=None, description="applied to the crop when training")
    skip_unreadable: bool = Field(default=False, description="leave out and count frames whose image cannot be "
                                  "read (found before epoch 0) instead of stopping at the first")
    background_map: bool = True
    facing_map: bool = False
    sides: Literal["body", "viewer"] = "body"
    facing_joints: tuple[str, str, str, str] | None = Field(
        default=None, description="(lower, upper, right, left) joints: the torso's up axis and its right, whose "
        "3D labels say whether the person faces the camera (the facing map's target)")
    facing_margin: float = Field(default=0.3, ge=0, lt=1, description="the facing map is taught only where the "
                                 "torso's normal and the line of sight meet at a cosine of at least this (not "
                                 "side on)")

    @model_validator(mode="after")
    def _facing_has_joints(self) -> PoseDataConfig:
        if self.facing_map and self.facing_joints is None:
            raise ValueError("facing_map needs facing_joints: (lower, upper, right, left) joint names")
        return self

    @model_validator(mode="after")
    def _divisible(self) -> PoseDataConfig:
        h, w = self.input_size
        if h <= 0 or w <= 0 or h % self.stride or w % self.stride:
            raise ValueError(f"input_size {self.input_size} must be positive multiples of stride {self.stride}")
        return self

    @property
    def heatmap_size(self) -> tuple[int, int]:
        return self.input_size[0] // self.stride, self.input_size[1] // self.stride


class DecodeConfig(Strict):
    upsample: Literal["none", "bilinear", "bicubic"] = "bicubic"
    upsample_to: Literal["input", "crop"] = Field(
        default="input", description="the network input size, or each sample's own crop size in image pixels"
    )
    refine: Literal["none", "quarter", "dark"] = "quarter"
    threshold: float = Field(
        default=0.7, description="detected if the peak exceeds it (thesis: 0.7 for robots, 0.9 for humans)"
    )
    dark_blur_sigma: float = Field(
        default=2.0, ge=0, description="DARK's Gaussian smoothing, heatmap pixels (0 = none); 2 is its 11x11 kernel"
    )
    flip_test: bool = Field(
        default=False, description="average the maps with those of the mirrored crop (twice the network's cost)"
    )
    rotate_test: bool = Field(
        default=False, description="also average with the crop turned by 180 degrees (and, with flip_test, "
        "mirrored top-bottom): twice the cost again"
    )

    def views(self) -> tuple[tuple[int, ...], ...]:
        """The input dims each test-time view flips: () the crop itself, (-1,) mirrored, (-2, -1) turned
        by 180 degrees, (-2,) mirrored top-bottom. Each is exact under the pixel-centre convention above."""
        views: list[tuple[int, ...]] = [()]
        if self.flip_test:
            views.append((-1,))
        if self.rotate_test:
            views += [(-2, -1), (-2,)] if self.flip_test else [(-2, -1)]
        return tuple(views)


class PoseTrainConfig(TrainConfig):
    foreground_weight: float = Field(default=0.0, ge=0, description="extra loss weight on the heatmap peaks")
