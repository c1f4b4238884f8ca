"""Detector families: they build from scratch, train on boxes, and freezing keeps the backbone bit-identical."""

from __future__ import annotations

import pytest
import torch

from ropose.detect.config import DetectorConfig
from ropose.detect.model import FAMILIES, build_detector, head_parameter_names
from ropose.detect.train import freeze, set_train_mode

BOXES = [{"boxes": torch.tensor([[20.0, 30.0, 120.0, 150.0]]), "labels": torch.tensor([1])},
         {"boxes": torch.zeros((0, 4)), "labels": torch.zeros(0, dtype=torch.int64)}]  # a frame with nothing in it


def _images() -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    return [torch.rand(3, 192, 256, generator=g) for _ in BOXES]


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_trains_and_predicts(family: str) -> None:
    cfg = DetectorConfig(family=family, input_size=(192, 256))
    model = build_detector(cfg)
    model.train()
    losses = model(_images(), BOXES)
    assert losses and all(torch.isfinite(v) for v in losses.values())
    model.eval()
    with torch.no_grad():
        out = model(_images())
    assert len(out) == 2 and out[0]["boxes"].shape[-1] == 4
    assert head_parameter_names(model, cfg), "every family names its detection heads"


@pytest.mark.parametrize("family", ["fcos_resnet18", "fcos_mobilenet_v3", "ssdlite_mobilenet_v3"])
def test_frozen_parameters_and_statistics_stay_bit_identical(family: str) -> None:
    cfg = DetectorConfig(family=family, input_size=(192, 256))
    model = build_detector(cfg)
    trainable = set(freeze(model, cfg, "backbone"))
    assert trainable == set(head_parameter_names(model, cfg))
    before = {k: v.clone() for k, v in model.state_dict().items()}
    optim = torch.optim.SGD([p for p in model.parameters() if p.requires_grad], lr=0.1, momentum=0.9,
                            weight_decay=1e-3)
    set_train_mode(model)
    loss = sum(model(_images(), BOXES).values())
    loss.backward()
    optim.step()
    after = model.state_dict()
    heads = {k for k in after if any(k.startswith(n.rsplit(".", 1)[0]) for n in trainable)}
    frozen = [k for k in after if k not in heads]
    assert frozen, "something is frozen"
    changed_frozen = [k for k in frozen if not torch.equal(before[k], after[k])]
    assert not changed_frozen, f"frozen tensors moved: {changed_frozen[:5]}"
    assert any(not torch.equal(before[n], after[n]) for n in trainable), "the heads did learn"


def test_input_size_must_be_a_multiple_of_32() -> None:
    with pytest.raises(ValueError, match="multiples of 32"):
        DetectorConfig(input_size=(100, 128))


def test_fcos_backbone_starts_a_pose_network(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The detector's trained backbone (torchvision ResNet names) loads into a pose network of the same
    depth unchanged: what pose.model.pretrained_weights does in the pipeline."""
    from ropose.detect.model import backbone_state
    from ropose.pose.config import PoseModelConfig
    from ropose.pose.model import build_pose_model
    from ropose.runtime import save_state

    cfg = DetectorConfig(family="fcos_resnet18", input_size=(192, 256))
    torch.manual_seed(0)
    detector = build_detector(cfg)
    state = backbone_state(detector, cfg)
    save_state(tmp_path / "backbone.pt", state)
    torch.manual_seed(1)  # another init: what matches must come from the file
    pose = build_pose_model(PoseModelConfig(backbone="resnet18", pretrained_weights=str(tmp_path / "backbone.pt")))
    loaded = pose.backbone.state_dict()
    assert set(loaded) == set(state)
    assert all(torch.equal(loaded[k], v) for k, v in state.items())
    assert not torch.equal(build_pose_model(PoseModelConfig(backbone="resnet18")).backbone.conv1.weight,
                           state["conv1.weight"])


def test_boxes_and_scores_are_decoded_in_float32_under_bf16_autocast() -> None:
    # torchvision decodes in the codes' dtype: bf16 head outputs gave boxes in 2 px steps beyond x = 256
    torch.manual_seed(0)
    model = build_detector(DetectorConfig(family="fcos_resnet18", input_size=(96, 128), fpn_channels=64,
                                          score_threshold=0.0)).eval()
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = model([torch.rand(3, 96, 128)])[0]
    assert len(out["boxes"]) and out["boxes"].dtype == torch.float32 and out["scores"].dtype == torch.float32
