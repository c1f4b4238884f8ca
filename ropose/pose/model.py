"""The simple baseline of Xiao et al. 2018 (as used by RoPose): ResNet up to C5, three deconvolutions, 1x1 conv.

Nothing is ever downloaded: backbones start from torchvision's default init unless a local state dict is given.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import torch
from pydantic import Field
from torch import nn
from torchvision.models import ResNet, resnet18, resnet34, resnet50

from ropose.errors import DataError
from ropose.pose.config import DecodeConfig, PoseModelConfig
from ropose.skeleton import Skeleton, get_skeleton
from ropose.structures import Strict
from ropose.training import check_architecture, load_checkpoint

_BACKBONES: dict[str, Callable[..., ResNet]] = {
    "resnet18": resnet18,
    "resnet34": resnet34,
    "resnet50": resnet50,
}

# torchvision's ResNet children up to C5 (stride 32); avgpool and fc are dropped. Keeping the names keeps
# the backbone's state-dict keys identical to torchvision's, so its checkpoints load as they are.
_C5_LAYERS = ("conv1", "bn1", "relu", "maxpool", "layer1", "layer2", "layer3", "layer4")
# Lateral sources of the deconvolutions' outputs at stride 16, 8, 4 (FPN / U-Net style). From scratch
# and on a small budget, the plain head must carry every location through the stride-32 bottleneck.
_SKIP_SOURCES = ("layer3", "layer2", "layer1")


def _resnet_c5(name: str) -> tuple[nn.Sequential, int]:
    net = _BACKBONES[name](weights=None)
    body = nn.Sequential(OrderedDict((layer, getattr(net, layer)) for layer in _C5_LAYERS))
    return body, net.fc.in_features


def _deconv_head(in_channels: int, channels: int, layers: int) -> nn.Sequential:
    blocks: list[nn.Module] = []
    for i in range(layers):
        blocks += [
            nn.ConvTranspose2d(
                in_channels if i == 0 else channels,
                channels,
                kernel_size=4,
                stride=2,
                padding=1,
                output_padding=0,
                bias=False,
            ),
            nn.BatchNorm2d(channels),
            nn.ReLU(inplace=True),
        ]
    return nn.Sequential(*blocks)


class SimpleBaseline(nn.Module):
    """ResNet C5 -> deconvolutions -> linear 1x1 conv to one heatmap per joint (+ background)."""

    def __init__(self, cfg: PoseModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.backbone, c5_channels = _resnet_c5(cfg.backbone)
        self.deconv = _deconv_head(c5_channels, cfg.deconv_channels, cfg.deconv_layers)
        self.final = nn.Conv2d(cfg.deconv_channels, cfg.num_maps, kernel_size=1)
        self.laterals = nn.ModuleList(
            nn.Sequential(nn.Conv2d(_channels(self.backbone, name), cfg.deconv_channels, 1, bias=False),
                          nn.BatchNorm2d(cfg.deconv_channels))
            for name in (_SKIP_SOURCES[: cfg.deconv_layers] if cfg.skips else ())
        )
        self._init_head()

    def _init_head(self) -> None:
        # As in the original code: tiny deconv/final weights so training starts from near-zero heatmaps.
        for m in self.deconv.modules():
            if isinstance(m, nn.ConvTranspose2d):
                nn.init.normal_(m.weight, std=0.001)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        nn.init.normal_(self.final.weight, std=0.001)
        nn.init.zeros_(self.final.bias)

    @property
    def num_maps(self) -> int:
        return self.cfg.num_maps

    @property
    def heatmap_size(self) -> tuple[int, int]:
        return self.cfg.heatmap_size

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) -> (B, num_maps, H/4, W/4)."""
        if not self.laterals:
            return self.final(self.deconv(self.backbone(x)))
        features = {}
        for name, layer in self.backbone.named_children():
            x = features[name] = layer(x)
        for i, block in enumerate(_chunks(self.deconv, 3)):
            x = block(x)
            if i < len(self.laterals):
                x = x + self.laterals[i](features[_SKIP_SOURCES[i]])
        return self.final(x)


def _chunks(seq: nn.Sequential, n: int) -> list[nn.Sequential]:
    return [seq[i : i + n] for i in range(0, len(seq), n)]


def _channels(backbone: nn.Sequential, layer: str) -> int:
    """Output channels of a ResNet stage (its last block's last BatchNorm)."""
    norms = [m for m in getattr(backbone, layer).modules() if isinstance(m, nn.BatchNorm2d)]
    return norms[-1].num_features


def load_backbone_weights(model: SimpleBaseline, path: str | Path) -> None:
    """Load a torchvision-style ResNet state dict into the backbone; a classifier head (fc.*) is ignored."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "pretrained backbone weights not found")
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as e:  # any unreadable file: corrupt, not a torch file, pickled objects refused
        raise DataError(path, f"cannot read as a state dict: {e}") from e
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise DataError(path, "not a state dict (a mapping of names to tensors)")
    state = {k: v for k, v in state.items() if not k.startswith("fc.")}
    own = model.backbone.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    mismatched = sorted(k for k in set(own) & set(state) if own[k].shape != state[k].shape)
    if missing or unexpected or mismatched:
        raise DataError(
            path,
            f"does not fit backbone {model.cfg.backbone}: missing keys {_few(missing)}, "
            f"unexpected keys {_few(unexpected)}, shape mismatches {_few(mismatched)}",
        )
    model.backbone.load_state_dict(state)


def _few(keys: list[str], n: int = 5) -> str:
    shown = ", ".join(keys[:n]) + (f", ... ({len(keys)} in all)" if len(keys) > n else "")
    return f"[{shown}]"


def build_pose_model(cfg: PoseModelConfig) -> SimpleBaseline:
    model = SimpleBaseline(cfg)
    if cfg.pretrained_weights is not None:
        load_backbone_weights(model, cfg.pretrained_weights)
    return model


# --- trained models -------------------------------------------------------------------------------
KIND = "pose"  # the checkpoints' kind (ropose.training)
ARCHITECTURE_KEYS = ("backbone", "num_joints", "background_map", "facing_map", "deconv_channels", "deconv_layers",
                     "skips")


class PoseCard(Strict):
    """What a trained model runs with, saved inside model.pt: its skeleton and category, how a box becomes
    its crop, and the decoding chosen for it. A checkpoint without one (best.pt) runs at these defaults."""

    skeleton: str = "arm7"
    category: Literal["robot", "person"] = "robot"
    box_enlarge: float = Field(default=0.2, ge=0, description="a keypoint box's sides out by this x its diagonal")
    detection_enlarge: float = Field(default=0.1, ge=0, description="a detector box's sides out by this x its diagonal")
    flip_pairs: tuple[tuple[str, str], ...] | None = Field(default=None, description="left/right pairs it was "
                                                           "trained with, by name (null: the skeleton's own)")
    decode: DecodeConfig = DecodeConfig()

    def skeleton_def(self) -> Skeleton:
        """The skeleton with the flip pairs this model was trained with."""
        skeleton = get_skeleton(self.skeleton)
        return skeleton if self.flip_pairs is None else skeleton.with_flip_pairs(self.flip_pairs)


def checkpoint_config(cfg: PoseModelConfig) -> dict[str, Any]:
    """The model config a checkpoint stores: without the start weights' path (they are in the trained
    weights already, and a path would tie the file's bytes to this checkout)."""
    return cfg.model_dump(exclude={"pretrained_weights"})


def check_pose_architecture(path: Path, state: dict[str, Any], expected: PoseModelConfig) -> None:
    check_architecture(path, state, expected, ARCHITECTURE_KEYS)


def load_pose_checkpoint(path: Path, expected: PoseModelConfig | None = None) -> dict[str, Any]:
    """Load with weights_only=True; a checkpoint of another kind, architecture or joint count is refused."""
    return load_checkpoint(path, KIND, expected, ARCHITECTURE_KEYS)


def pose_model_from_state(state: dict[str, Any]) -> tuple[SimpleBaseline, PoseModelConfig]:
    cfg = PoseModelConfig.model_validate(state["model_config"]).without_start_weights()
    model = build_pose_model(cfg)
    model.load_state_dict(state["model"])
    return model.eval(), cfg


def load_pose_model(path: Path, expected: PoseModelConfig | None = None) -> tuple[SimpleBaseline, PoseModelConfig]:
    return pose_model_from_state(load_pose_checkpoint(path, expected))
