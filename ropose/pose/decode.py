"""Heatmaps -> keypoints: argmax, optional upsampling and sub-pixel refinement, in network input pixels.

Convention (shared with the targets): pixel centres at integer coordinates, and pixel (i, j) of an m_h x m_w map
covers input coordinate ((j + 0.5) * W / m_w - 0.5, (i + 0.5) * H / m_h - 0.5). Upsampling with
align_corners=False samples the heatmap at exactly these positions, so one formula maps a location on any of
the maps (heatmap, input-sized, crop-sized) back to the network input.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from ropose.errors import ConfigError
from ropose.pose.config import DecodeConfig


def _gaussian_blur(maps: torch.Tensor, sigma: float) -> torch.Tensor:
    """Separable Gaussian blur of (N, K, h, w), zero outside the map.

    Zero padding, not cv2's reflection: a mirrored peak tail near the border would pull the maximum outward.
    """
    if sigma <= 0:
        return maps
    n, k, h, w = maps.shape
    r = min(math.ceil(3 * sigma), h - 1, w - 1)
    if r < 1:
        return maps
    t = torch.arange(-r, r + 1, dtype=maps.dtype, device=maps.device)
    kernel = torch.exp(-(t**2) / (2 * sigma**2))
    kernel = kernel / kernel.sum()
    x = F.pad(maps.reshape(n * k, 1, h, w), (r, r, r, r), mode="constant", value=0.0)
    x = F.conv2d(x, kernel.view(1, 1, 1, -1))
    x = F.conv2d(x, kernel.view(1, 1, -1, 1))
    return x.reshape(n, k, h, w)


def _upsample(maps: torch.Tensor, size: tuple[int, int], mode: str) -> torch.Tensor:
    if mode == "none" or tuple(maps.shape[-2:]) == size:
        return maps
    return F.interpolate(maps, size=size, mode=mode, align_corners=False)


def _argmax(maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, K, h, w) -> integer x, y of each map's maximum, (N, K) each."""
    w = maps.shape[-1]
    idx = maps.flatten(2).argmax(dim=-1)
    return idx % w, idx // w


def _at(maps: torch.Tensor, x: torch.Tensor, y: torch.Tensor, dx: int, dy: int) -> torch.Tensor:
    """Value at (x + dx, y + dy) per map, (N, K); neighbours past the border are clamped onto it."""
    h, w = maps.shape[-2:]
    xi = (x + dx).clamp(0, w - 1)
    yi = (y + dy).clamp(0, h - 1)
    return maps.flatten(2).gather(-1, (yi * w + xi)[..., None])[..., 0]


def _quarter_offset(maps: torch.Tensor, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """HRNet's refinement: 0.25 px toward the higher neighbour in x and in y."""
    gx = _at(maps, x, y, 1, 0) - _at(maps, x, y, -1, 0)
    gy = _at(maps, x, y, 0, 1) - _at(maps, x, y, 0, -1)
    return 0.25 * torch.stack([gx.sign(), gy.sign()], dim=-1)


def _dark_offset(maps: torch.Tensor, x: torch.Tensor, y: torch.Tensor, step: tuple[int, int]) -> torch.Tensor:
    """DARK (Zhang et al. 2020): Newton step on the log map, -H^-1 grad, from central differences at the max.

    The log of a Gaussian is quadratic, so for Gaussian-like peaks one step lands on the true maximum. On an
    upsampled map the differences span `step` = (sx, sy) map pixels, about one heatmap pixel: finer ones would
    measure the interpolation's ripple, not the peak's curvature.
    """
    lm = maps.clamp_min(1e-10).log()
    sx, sy = step

    def v(dx: int, dy: int) -> torch.Tensor:
        return _at(lm, x, y, dx * sx, dy * sy)

    c = v(0, 0)
    dx = 0.5 * (v(1, 0) - v(-1, 0))
    dy = 0.5 * (v(0, 1) - v(0, -1))
    dxx = 0.25 * (v(2, 0) - 2 * c + v(-2, 0))
    dyy = 0.25 * (v(0, 2) - 2 * c + v(0, -2))
    dxy = 0.25 * (v(1, 1) - v(1, -1) - v(-1, 1) + v(-1, -1))
    det = dxx * dyy - dxy**2
    # Step only at a proper maximum (negative-definite Hessian; flat maps, e.g. all zero, are not) and, as in the
    # DARK code, where the whole stencil lies inside the map: clamped one-sided differences bias the step outward.
    h, w = maps.shape[-2:]
    inside = (x >= 2 * sx) & (x <= w - 1 - 2 * sx) & (y >= 2 * sy) & (y <= h - 1 - 2 * sy)
    ok = (det > 1e-12) & (dxx < 0) & inside
    safe = torch.where(ok, det, torch.ones_like(det))
    ox = -(dyy * dx - dxy * dy) / safe
    oy = -(dxx * dy - dxy * dx) / safe
    # The true maximum of a unimodal peak lies within a step of the argmax; a larger one is a bad fit.
    off = torch.stack([ox, oy], dim=-1).clamp(-1.0, 1.0) * ok[..., None].to(maps.dtype)
    return off * off.new_tensor([sx, sy])


def _locate(maps: torch.Tensor, refine: str, step: tuple[int, int]) -> torch.Tensor:
    """(N, K, m_h, m_w) -> (N, K, 2) maximum location (x, y) in the pixels of these maps.

    step: map pixels per heatmap pixel in x and y (1 for the heatmap itself), used by DARK.
    """
    x, y = _argmax(maps)
    loc = torch.stack([x, y], dim=-1).to(maps.dtype)
    if refine == "quarter":
        loc = loc + _quarter_offset(maps, x, y)
    elif refine == "dark":
        loc = loc + _dark_offset(maps, x, y, step)
    return loc


def _to_input(loc: torch.Tensor, map_size: tuple[int, int], input_size: tuple[int, int]) -> torch.Tensor:
    """Map pixels (x, y) of an m_h x m_w map -> network input pixels, by the module's convention."""
    (mh, mw), (ih, iw) = map_size, input_size
    scale = loc.new_tensor([iw / mw, ih / mh])
    return (loc + 0.5) * scale - 0.5


def _decode_maps(
    maps: torch.Tensor, cfg: DecodeConfig, size: tuple[int, int], input_size: tuple[int, int]
) -> torch.Tensor:
    """(N, K, h, w) heatmaps, upsampled to `size` (or kept) -> (N, K, 2) input coordinates."""
    up = _upsample(maps, size, cfg.upsample)
    (h, w), (mh, mw) = maps.shape[-2:], up.shape[-2:]
    step = (max(1, round(mw / w)), max(1, round(mh / h)))
    return _to_input(_locate(up, cfg.refine, step), (mh, mw), input_size)


def decode_heatmaps(
    heatmaps: torch.Tensor,
    cfg: DecodeConfig,
    input_size: tuple[int, int],
    crop_sizes: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(B, K, h, w) heatmaps -> coords (B, K, 2) in network input pixels (x, y), scores (B, K), detected (B, K).

    input_size is the network input (H, W). crop_sizes (B, 2) holds each sample's crop (w, h) in image pixels,
    needed only for upsample_to="crop". Scores are the peaks of the given heatmaps, so detection does not
    depend on the upsampling (bicubic can overshoot a peak).
    """
    if heatmaps.ndim != 4:
        raise ConfigError(f"heatmaps must be (B, K, h, w), got shape {tuple(heatmaps.shape)}")
    maps = heatmaps.to(torch.float32)
    scores = maps.flatten(2).amax(dim=-1)
    if cfg.refine == "dark":
        # DARK smooths the network's output at its own resolution, before any upsampling.
        maps = _gaussian_blur(maps, cfg.dark_blur_sigma)
    if cfg.upsample != "none" and cfg.upsample_to == "crop":
        coords = _decode_per_crop(maps, cfg, input_size, crop_sizes)
    else:
        coords = _decode_maps(maps, cfg, input_size, input_size)
    return coords, scores, scores > cfg.threshold


def _decode_per_crop(
    maps: torch.Tensor, cfg: DecodeConfig, input_size: tuple[int, int], crop_sizes: torch.Tensor | None
) -> torch.Tensor:
    """Upsampling to each sample's own crop size: the sizes differ, so this loops over the samples."""
    b = maps.shape[0]
    if crop_sizes is None or tuple(crop_sizes.shape) != (b, 2):
        got = None if crop_sizes is None else tuple(crop_sizes.shape)
        raise ConfigError(f"decode upsample_to='crop' needs crop_sizes of shape ({b}, 2) as (w, h), got {got}")
    sizes = crop_sizes.round().clamp_min(1).to(torch.long).tolist()
    return torch.cat([_decode_maps(maps[i : i + 1], cfg, (h, w), input_size) for i, (w, h) in enumerate(sizes)], dim=0)
