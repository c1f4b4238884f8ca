"""Detector families from torchvision, built from scratch for two classes (robot, person).

A registry maps a family name to its builder. Every family takes the same `DetectorConfig`, returns
a torchvision detection model (list of float images in [0, 1] in; boxes, labels, scores out) and
names the parameters that are its detection heads, so finetuning can freeze the rest.

Backbones use trainable BatchNorm: torchvision's default FrozenBatchNorm2d is meant for pretrained
weights, and frozen at its initial values it would make a from-scratch backbone unnormalised.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import torch
from torch import nn
from torchvision.models import mobilenet_v3_large, resnet18, resnet34
from torchvision.models.detection import FCOS, ssdlite320_mobilenet_v3_large
from torchvision.models.detection.backbone_utils import BackboneWithFPN
from torchvision.models.detection.fcos import FCOSHead
from torchvision.models.detection.ssd import SSD
from torchvision.ops.feature_pyramid_network import LastLevelP6P7

from ropose.detect.config import DetectorConfig
from ropose.errors import DataError
from ropose.training import check_architecture, load_checkpoint


@dataclass(frozen=True)
class Family:
    build: Callable[[DetectorConfig], nn.Module]
    head_prefixes: tuple[str, ...]  # parameter-name prefixes of the detection heads
    backbone_attr: str  # the module a pretrained backbone state dict loads into


def _fcos(depth: Callable[..., nn.Module], cfg: DetectorConfig) -> nn.Module:
    body = depth(weights=None, norm_layer=nn.BatchNorm2d)
    in_channels = [body.inplanes // 4, body.inplanes // 2, body.inplanes]  # C3, C4, C5
    backbone = BackboneWithFPN(body, {"layer2": "0", "layer3": "1", "layer4": "2"}, in_channels, cfg.fpn_channels,
                               extra_blocks=LastLevelP6P7(cfg.fpn_channels, cfg.fpn_channels))
    return _fcos_on(backbone, cfg)


def _fcos_on(backbone: nn.Module, cfg: DetectorConfig) -> nn.Module:
    head = FCOSHead(cfg.fpn_channels, num_anchors=1, num_classes=cfg.num_classes, num_convs=cfg.head_convs)
    h, w = cfg.input_size
    return FCOS(backbone, cfg.num_classes, min_size=min(h, w), max_size=max(h, w), head=head,
                score_thresh=cfg.score_threshold, nms_thresh=cfg.nms_iou, detections_per_img=cfg.max_detections)


def _fcos_mobilenet(cfg: DetectorConfig) -> nn.Module:
    """FCOS on MobileNetV3-Large: its C3-C5 are the last blocks at strides 8, 16 and 32."""
    body = mobilenet_v3_large(weights=None, norm_layer=partial(nn.BatchNorm2d, eps=0.001)).features
    strided = [i for i, b in enumerate(body) if getattr(b, "_is_cn", False)]
    ends = [i - 1 for i in strided[1:]] + [len(body) - 1]  # the last block of each stride, 4 to 32
    c3_c5 = ends[-3:]
    in_channels = [body[i].out_channels for i in c3_c5]
    backbone = BackboneWithFPN(body, {str(i): str(k) for k, i in enumerate(c3_c5)}, in_channels, cfg.fpn_channels,
                               extra_blocks=LastLevelP6P7(cfg.fpn_channels, cfg.fpn_channels))
    return _fcos_on(backbone, cfg)


def _ssdlite(cfg: DetectorConfig) -> nn.Module:
    model: SSD = ssdlite320_mobilenet_v3_large(weights=None, weights_backbone=None, num_classes=cfg.num_classes,
                                               score_thresh=cfg.score_threshold, nms_thresh=cfg.nms_iou,
                                               detections_per_img=cfg.max_detections,
                                               norm_layer=partial(nn.BatchNorm2d, eps=0.001, momentum=0.03))
    # its default boxes are relative, so any input size works
    _set_input_size(model, cfg.input_size)
    return model


FAMILIES: dict[str, Family] = {
    "fcos_resnet18": Family(partial(_fcos, resnet18), ("head.",), "backbone.body"),
    "fcos_resnet34": Family(partial(_fcos, resnet34), ("head.",), "backbone.body"),
    "fcos_mobilenet_v3": Family(_fcos_mobilenet, ("head.",), "backbone.body"),
    "ssdlite_mobilenet_v3": Family(_ssdlite, ("head.",), "backbone.features"),
}


def build_detector(cfg: DetectorConfig) -> nn.Module:
    model = FAMILIES[cfg.family].build(cfg)
    if cfg.pretrained_backbone is not None:
        _load_backbone(model, cfg)
    model.head.register_forward_hook(_head_outputs_in_fp32)
    return model


def _head_outputs_in_fp32(module: nn.Module, inputs: object, output: object) -> object:
    """The head's outputs in float32 where it ran under bf16 autocast: torchvision decodes boxes in the codes'
    dtype, and bf16 boxes are 2 px steps at x >= 256 (the loss's GIoU and the scores' ranking too)."""
    if isinstance(output, dict):
        return {k: v.float() if torch.is_tensor(v) and v.is_floating_point() else v for k, v in output.items()}
    return output


@contextmanager
def score_threshold(model: nn.Module, threshold: float) -> Iterator[None]:
    """Temporarily keep detections down to ``threshold`` (a PR curve needs the low-scoring ones too)."""
    old = model.score_thresh
    model.score_thresh = threshold
    try:
        yield
    finally:
        model.score_thresh = old


def _set_input_size(model: nn.Module, size: tuple[int, int]) -> None:
    h, w = size
    model.transform.min_size, model.transform.max_size = (min(h, w),), max(h, w)
    if isinstance(model, SSD):  # SSD resizes every image to one fixed size
        model.size = model.transform.fixed_size = (h, w)


@contextmanager
def input_size(model: nn.Module, size: tuple[int, int]) -> Iterator[None]:
    """Temporarily run the model at another input size (H, W) (a test-time view)."""
    t = model.transform
    saved = (t.min_size, t.max_size, t.fixed_size, getattr(model, "size", None))
    _set_input_size(model, size)
    try:
        yield
    finally:
        t.min_size, t.max_size, t.fixed_size = saved[:3]
        if isinstance(model, SSD):
            model.size = saved[3]


def head_parameter_names(model: nn.Module, cfg: DetectorConfig) -> list[str]:
    prefixes = FAMILIES[cfg.family].head_prefixes
    return [n for n, _ in model.named_parameters() if n.startswith(prefixes)]


def _backbone(model: nn.Module, cfg: DetectorConfig) -> nn.Module:
    target: nn.Module = model
    for part in FAMILIES[cfg.family].backbone_attr.split("."):
        target = getattr(target, part)
    return target


def backbone_state(model: nn.Module, cfg: DetectorConfig) -> dict[str, torch.Tensor]:
    """The trained backbone's weights under its own names: for fcos_resnet* torchvision's ResNet keys,
    which a pose network of the same depth loads as ``pose.model.pretrained_weights``."""
    return {k: v.detach().cpu().clone() for k, v in _backbone(model, cfg).state_dict().items()}


def _load_backbone(model: nn.Module, cfg: DetectorConfig) -> None:
    path = Path(cfg.pretrained_backbone or "")
    if not path.is_file():
        raise DataError(path, "pretrained backbone weights not found")
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as e:  # corrupt, not a torch file, or pickled objects (refused)
        raise DataError(path, f"cannot read as a state dict: {e}") from e
    target = _backbone(model, cfg)
    own = target.state_dict()
    state = {k: v for k, v in state.items() if k in own} if isinstance(state, dict) else {}
    mismatched = [k for k, v in state.items() if getattr(v, "shape", None) != own[k].shape]
    if not state or mismatched:
        raise DataError(path, f"does not fit the {cfg.family} backbone (matching keys: {len(state)}, "
                              f"shape mismatches: {mismatched[:5]})")
    target.load_state_dict(state, strict=False)


# --- trained models -------------------------------------------------------------------------------
KIND = "detector"  # the checkpoints' kind (ropose.training)
ARCHITECTURE_KEYS = ("family", "fpn_channels", "head_convs")


def check_family(path: Path, state: dict[str, Any], expected: DetectorConfig) -> None:
    check_architecture(path, state, expected, ARCHITECTURE_KEYS)


def load_detector_state(path: Path, expected: DetectorConfig | None = None) -> dict[str, Any]:
    """weights_only=True; a checkpoint of another kind, family or width is refused by name."""
    return load_checkpoint(path, KIND, expected, ARCHITECTURE_KEYS)


def load_detector(path: Path, overrides: dict[str, Any] | None = None) -> tuple[nn.Module, DetectorConfig]:
    """The model of a checkpoint; ``overrides`` may change inference settings (thresholds, size)."""
    state = load_detector_state(path)
    cfg = DetectorConfig.model_validate({**state["model_config"], "pretrained_backbone": None, **(overrides or {})})
    model = build_detector(cfg)
    model.load_state_dict(state["model"])
    return model.eval(), cfg


def to_model_input(images: list[torch.Tensor], device: torch.device) -> list[torch.Tensor]:
    """uint8 (3, H, W) -> float in [0, 1] on the device; the model normalises itself."""
    return [im.to(device, non_blocking=True).float().div_(255.0) for im in images]
