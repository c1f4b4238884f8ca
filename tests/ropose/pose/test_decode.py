from __future__ import annotations

import pytest
import torch

from ropose.errors import RoposeError
from ropose.pose.config import DecodeConfig
from ropose.pose.decode import decode_heatmaps
from ropose.pose.targets import gaussian_heatmaps

INPUT = (256, 192)  # (H, W)
HEAT = (64, 48)
SIGMA = 2.0


def _to_input(points: torch.Tensor) -> torch.Tensor:
    """Heatmap pixels (x, y) -> input pixels by the module's convention, 4 input pixels per cell."""
    scale = torch.tensor([INPUT[1] / HEAT[1], INPUT[0] / HEAT[0]])
    return (points + 0.5) * scale - 0.5


@pytest.fixture(scope="module")
def sample() -> tuple[torch.Tensor, torch.Tensor]:
    """Random sub-pixel points (B=8, K=7) at least 4 cells inside, their Gaussian heatmaps scaled to peaks in
    [0.5, 1] (the scores to recover)."""
    g = torch.Generator().manual_seed(7)
    b, k = 8, 7
    points = torch.rand(b, k, 2, generator=g) * torch.tensor([HEAT[1] - 8.0, HEAT[0] - 8.0]) + 4.0
    valid = torch.ones(k, dtype=torch.bool)
    peaks = 0.5 + 0.5 * torch.rand(b, k, generator=g)
    maps = torch.stack([gaussian_heatmaps(p, valid, HEAT, SIGMA) for p in points]) * peaks[..., None, None]
    return points, maps


# (upsample, refine) -> bounds on the (mean, max) error to the true point, input pixels (upsample_to="input").
BOUNDS: dict[tuple[str, str], tuple[float, float]] = {
    ("none", "none"): (1.8, 2.9),  # half a 4 px cell per axis: at most 2 * sqrt(2)
    ("none", "quarter"): (2.0, 2.9),
    ("none", "dark"): (0.25, 0.5),
    ("bilinear", "none"): (1.5, 2.9),
    ("bilinear", "quarter"): (1.5, 2.9),
    ("bilinear", "dark"): (0.25, 0.5),
    ("bicubic", "none"): (1.0, 1.5),
    ("bicubic", "quarter"): (1.0, 1.5),
    ("bicubic", "dark"): (0.25, 0.5),
}


@pytest.mark.parametrize(("upsample", "refine"), list(BOUNDS))
def test_decode_error(sample: tuple[torch.Tensor, torch.Tensor], upsample: str, refine: str) -> None:
    points, maps = sample
    cfg = DecodeConfig(upsample=upsample, upsample_to="input", refine=refine)
    coords, scores, detected = decode_heatmaps(maps, cfg, INPUT)
    assert coords.shape == (8, 7, 2) and scores.shape == (8, 7) and detected.shape == (8, 7)
    err = (coords - _to_input(points)).norm(dim=-1)
    mean_bound, max_bound = BOUNDS[(upsample, refine)]
    assert err.mean() <= mean_bound
    assert err.max() <= max_bound


def test_scores_are_peaks_and_threshold_detects(sample: tuple[torch.Tensor, torch.Tensor]) -> None:
    _, maps = sample
    peaks = maps.flatten(2).amax(-1)
    for upsample in ("none", "bicubic"):
        _, scores, detected = decode_heatmaps(maps, DecodeConfig(upsample=upsample, threshold=0.75), INPUT)
        assert torch.equal(scores, peaks)
        assert torch.equal(detected, peaks > 0.75)
        assert detected.any() and not detected.all()


def test_batch_equals_one_by_one(sample: tuple[torch.Tensor, torch.Tensor]) -> None:
    _, maps = sample
    maps = maps[:3]
    for upsample, refine in [("none", "quarter"), ("none", "dark"), ("bicubic", "quarter"), ("bicubic", "dark")]:
        cfg = DecodeConfig(upsample=upsample, refine=refine)
        batched = decode_heatmaps(maps, cfg, INPUT)
        single = [decode_heatmaps(maps[i : i + 1], cfg, INPUT) for i in range(maps.shape[0])]
        for got, parts in zip(batched, zip(*single, strict=True), strict=True):
            assert torch.allclose(got, torch.cat(parts), atol=1e-5)


@pytest.mark.parametrize("refine", ["none", "quarter", "dark"])
def test_crop_upsampling_keeps_the_convention(sample: tuple[torch.Tensor, torch.Tensor], refine: str) -> None:
    points, maps = sample
    b = maps.shape[0]
    # A crop of exactly the input size decodes as upsampling to the input does.
    same = torch.tensor([[INPUT[1], INPUT[0]]], dtype=torch.float32).repeat(b, 1)
    crop = DecodeConfig(upsample="bicubic", upsample_to="crop", refine=refine)
    to_input = DecodeConfig(upsample="bicubic", upsample_to="input", refine=refine)
    assert torch.allclose(decode_heatmaps(maps, crop, INPUT, same)[0], decode_heatmaps(maps, to_input, INPUT)[0])
    # Other crop sizes, one per sample: still input pixels, about as accurate.
    sizes = torch.tensor([[300.0, 400.0], [96.0, 128.0], [150.0, 210.0], [420.0, 560.0]]).repeat(b // 4, 1)
    coords, _, _ = decode_heatmaps(maps, crop, INPUT, sizes)
    err = (coords - _to_input(points)).norm(dim=-1)
    assert err.mean() <= 1.0 and err.max() <= 2.0


def test_crop_upsampling_needs_crop_sizes(sample: tuple[torch.Tensor, torch.Tensor]) -> None:
    _, maps = sample
    with pytest.raises(RoposeError, match="crop_sizes"):
        decode_heatmaps(maps, DecodeConfig(upsample_to="crop"), INPUT)


def test_border_and_empty_maps() -> None:
    maps = torch.zeros(1, 2, *HEAT)
    maps[0, 0, 0, HEAT[1] - 1] = 1.0  # peak in the top-right corner
    for refine in ("none", "quarter", "dark"):
        coords, scores, detected = decode_heatmaps(maps, DecodeConfig(upsample="none", refine=refine), INPUT)
        assert torch.isfinite(coords).all()
        # At most the 0.25-cell quarter step per axis, which a clamped neighbour points outward.
        assert (coords[0, 0] - _to_input(torch.tensor([HEAT[1] - 1.0, 0.0]))).norm() <= 1.5
        assert scores[0].tolist() == [1.0, 0.0]
        assert detected[0].tolist() == [True, False]


@pytest.mark.parametrize("flipped", [(-1,), (-2,), (-2, -1)])
def test_flipped_maps_come_back_in_place(flipped: tuple[int, ...]) -> None:
    """Flip / rotation test: a stride-4 'network' that commutes with the flip gives the same maps either
    way, and both decode to the peak's own input position (no half-pixel shift after the flip)."""
    from ropose.pose.predict import forward_maps

    h, w = 64, 48
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32),
                            indexing="ij")
    x = torch.exp(-((xs - 17.3) ** 2 + (ys - 40.6) ** 2) / (2 * 6.0**2))[None, None]
    net = torch.nn.AvgPool2d(4)
    plain = forward_maps(net, x, torch.device("cpu"), bf16=False)
    turned = forward_maps(net, x, torch.device("cpu"), bf16=False, flipped=flipped)
    assert torch.allclose(turned, plain, atol=1e-6)
    # an asymmetric network does not commute with the flip: the flipped pass is really taken
    shifted = torch.nn.Sequential(torch.nn.ZeroPad2d((2, 0, 2, 0)), torch.nn.AvgPool2d(4, ceil_mode=True))
    assert not torch.allclose(forward_maps(shifted, x, torch.device("cpu"), False, flipped=flipped),
                              forward_maps(shifted, x, torch.device("cpu"), False))
    cfg = DecodeConfig(upsample="bicubic", refine="none")
    coords, _, _ = decode_heatmaps(0.5 * (plain + turned), cfg, (h, w))
    assert torch.allclose(coords[0, 0], torch.tensor([17.3, 40.6]), atol=1.0)


def test_test_time_views() -> None:
    assert DecodeConfig().views() == ((),)
    assert DecodeConfig(flip_test=True).views() == ((), (-1,))
    assert DecodeConfig(rotate_test=True).views() == ((), (-2, -1))
    assert set(DecodeConfig(flip_test=True, rotate_test=True).views()) == {(), (-1,), (-2,), (-2, -1)}
