from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torchvision.models import resnet18

from ropose.errors import RoposeError
from ropose.pose.config import PoseModelConfig
from ropose.pose.model import build_pose_model


@pytest.mark.parametrize("backbone", ["resnet18", "resnet34"])
def test_forward_shape(backbone: str) -> None:
    model = build_pose_model(PoseModelConfig(backbone=backbone, num_joints=7)).eval()
    assert model.num_maps == 8
    assert model.heatmap_size == (64, 48)
    # Fully convolutional: one model serves both input sizes.
    with torch.no_grad():
        for h, w in [(256, 192), (128, 96)]:
            assert model(torch.randn(2, 3, h, w)).shape == (2, 8, h // 4, w // 4)


def test_heatmap_size_follows_input_size() -> None:
    assert build_pose_model(PoseModelConfig(input_size=(128, 96))).heatmap_size == (32, 24)


def test_resnet50_parameter_count() -> None:
    model = build_pose_model(PoseModelConfig(backbone="resnet50", num_joints=7))
    n = sum(p.numel() for p in model.parameters())
    assert abs(n / 1e6 - 34.0) < 0.05  # HRNet paper: SimpleBaseline-R50 256x192, 34.0 M


def test_no_background_map() -> None:
    assert build_pose_model(PoseModelConfig(num_joints=15, background_map=False)).num_maps == 15


def test_head_init() -> None:
    model = build_pose_model(PoseModelConfig())
    assert model.final.bias.abs().max() == 0
    assert 0.0005 < model.final.weight.std() < 0.002
    assert model.deconv[0].bias is None


def test_input_size_must_be_multiple_of_32() -> None:
    with pytest.raises(ValueError, match="multiples of 32"):
        PoseModelConfig(input_size=(250, 192))


def test_missing_pretrained_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.pth"
    with pytest.raises(RoposeError, match=r"nope\.pth"):
        build_pose_model(PoseModelConfig(pretrained_weights=str(path)))


def test_pretrained_file_of_wrong_backbone(tmp_path: Path) -> None:
    path = tmp_path / "r18.pth"
    torch.save(resnet18(weights=None).state_dict(), path)
    with pytest.raises(RoposeError, match=r"r18\.pth.*resnet34.*missing keys \[layer1\.2"):
        build_pose_model(PoseModelConfig(backbone="resnet34", pretrained_weights=str(path)))


def test_pretrained_file_not_a_state_dict(tmp_path: Path) -> None:
    path = tmp_path / "junk.pth"
    path.write_bytes(b"not a torch file")
    with pytest.raises(RoposeError, match=r"junk\.pth"):
        build_pose_model(PoseModelConfig(pretrained_weights=str(path)))


def test_pretrained_torchvision_state_dict_loads(tmp_path: Path) -> None:
    # A torchvision checkpoint with its classifier (fc.*) is the usual file: the head is ignored.
    net = resnet18(weights=None)
    path = tmp_path / "r18.pth"
    torch.save(net.state_dict(), path)
    model = build_pose_model(PoseModelConfig(pretrained_weights=str(path)))
    assert torch.equal(model.backbone.layer4[1].conv2.weight, net.layer4[1].conv2.weight)


def test_state_dict_round_trip(tmp_path: Path) -> None:
    cfg = PoseModelConfig(input_size=(64, 64))
    a = build_pose_model(cfg).eval()
    path = tmp_path / "model.pth"
    torch.save(a.state_dict(), path)
    b = build_pose_model(cfg).eval()
    b.load_state_dict(torch.load(path, weights_only=True, map_location="cpu"))
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        assert torch.equal(a(x), b(x))


def test_lateral_skips_are_part_of_the_output() -> None:
    model = build_pose_model(PoseModelConfig(skips=True)).eval()
    plain = build_pose_model(PoseModelConfig(skips=False))
    assert len(model.laterals) == 3
    assert sum(p.numel() for p in model.parameters()) > sum(p.numel() for p in plain.parameters())
    x = torch.randn(1, 3, 256, 192)
    with torch.no_grad():
        out = model(x)
        assert out.shape == (1, 8, 64, 48)
        # the stride-4 lateral (from layer1) feeds the output: silencing it changes the maps
        model.laterals[2][0].weight.zero_()
        assert not torch.allclose(model(x), out)


def test_without_start_weights_keeps_the_architecture() -> None:
    cfg = PoseModelConfig(backbone="resnet34", input_size=(64, 64), skips=True, pretrained_weights="w.pt")
    bare = cfg.without_start_weights()
    assert bare.pretrained_weights is None and cfg.pretrained_weights == "w.pt"
    assert bare.model_dump(exclude={"pretrained_weights"}) == cfg.model_dump(exclude={"pretrained_weights"})
