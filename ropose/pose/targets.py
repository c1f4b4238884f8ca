"""Training targets of the pose network: one Gaussian per joint and a background map that is 0 on the chain.

All coordinates are heatmap pixels (x, y) with pixel centres at integer coordinates.
"""

from __future__ import annotations

import numpy as np
import torch

# A point farther than this many sigmas outside the map leaves no visible mass in it: its map stays zero.
_CUTOFF_SIGMAS = 3.0


def _grid(size: tuple[int, int], device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    h, w = size
    return (
        torch.arange(w, dtype=torch.float32, device=device),
        torch.arange(h, dtype=torch.float32, device=device),
    )


def gaussian_heatmaps(points: torch.Tensor, valid: torch.Tensor, size: tuple[int, int], sigma: float) -> torch.Tensor:
    """(K, 2) points, (K,) valid -> (K, h, w) float32 Gaussians with peak 1 at each point (unnormalised).

    A map is all zero where its joint is not valid or lies more than 3 sigma outside the grid of pixel centres.
    """
    h, w = size
    xs, ys = _grid(size, points.device)
    p = points.to(torch.float32)
    m = _CUTOFF_SIGMAS * sigma
    inside = (p[:, 0] >= -m) & (p[:, 0] <= w - 1 + m) & (p[:, 1] >= -m) & (p[:, 1] <= h - 1 + m)
    keep = valid.to(torch.bool) & inside
    # Invalid points may be NaN: replace them before they reach exp, a NaN times zero is still NaN.
    p = torch.where(keep[:, None], p, torch.zeros_like(p))
    # Separable: exp(-(dx^2 + dy^2) / 2s^2) = gy (K, h, 1) * gx (K, 1, w).
    gx = torch.exp(-((xs[None, :] - p[:, :1]) ** 2) / (2 * sigma**2))
    gy = torch.exp(-((ys[None, :] - p[:, 1:]) ** 2) / (2 * sigma**2))
    maps = gy[:, :, None] * gx[:, None, :]
    return maps * keep[:, None, None].to(torch.float32)


def _segment_distance_sq(pixels: torch.Tensor, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(P, 2) pixels, (E, 2) segment ends -> (E, P) squared distance of each pixel to each segment."""
    d = b - a
    rel = pixels[None, :, :] - a[:, None, :]
    # A zero-length segment has d = 0, so t = 0 and the distance is to its single point.
    t = ((rel * d[:, None, :]).sum(-1) / (d * d).sum(-1, keepdim=True).clamp_min(1e-12)).clamp(0.0, 1.0)
    return ((rel - t[..., None] * d[:, None, :]) ** 2).sum(-1)


def background_map(
    points: torch.Tensor,
    valid: torch.Tensor,
    edges: tuple[tuple[int, int], ...],
    size: tuple[int, int],
    thickness: float,
) -> torch.Tensor:
    """(h, w) map: 1 off the skeleton, falling smoothly to 0 on every edge whose two joints are valid.

    Value = 1 - max over segments of exp(-dist^2 / (2 thickness^2)), dist the pixel-to-segment distance.
    """
    h, w = size
    out = torch.ones(size, dtype=torch.float32, device=points.device)
    if not edges:
        return out
    xs, ys = _grid(size, points.device)
    pixels = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1).reshape(-1, 2)
    idx = torch.tensor(edges, dtype=torch.long, device=points.device)
    ok = valid.to(torch.bool)
    edge_ok = ok[idx[:, 0]] & ok[idx[:, 1]]
    p = torch.where(ok[:, None], points.to(torch.float32), torch.zeros_like(points, dtype=torch.float32))
    g = torch.exp(-_segment_distance_sq(pixels, p[idx[:, 0]], p[idx[:, 1]]) / (2 * thickness**2))
    g = g * edge_ok[:, None].to(torch.float32)
    return out - g.amax(dim=0).reshape(h, w)


def facing_cosine(camera: np.ndarray | None, joints: tuple[int, int, int, int]) -> float | None:
    """How squarely the torso faces the camera, from (K, 3) camera-frame joints: 1 facing it, -1 the back
    turned, 0 side on; None without 3D labels. ``joints``: (lower, upper, right, left); up x right is the
    body's forward (a right-handed body frame)."""
    if camera is None or not np.isfinite(camera[list(joints)]).all():
        return None
    lower, upper, right, left = (camera[j] for j in joints)
    forward = np.cross(upper - lower, right - left)
    to_camera = -(upper + lower) / 2
    norm = np.linalg.norm(forward) * np.linalg.norm(to_camera)
    return None if norm < 1e-12 else float(np.dot(forward, to_camera) / norm)


def facing_target(cos: float | None, margin: float) -> tuple[float, float]:
    """(target, weight) of the facing map: 1 facing the camera, 0 the back; weight 0 side on (|cos| under
    ``margin``) or without 3D labels."""
    if cos is None:
        return 0.0, 0.0
    return float(cos > 0), float(abs(cos) >= margin)


def pose_targets(
    points: torch.Tensor,
    valid: torch.Tensor,
    edges: tuple[tuple[int, int], ...],
    size: tuple[int, int],
    sigma: float,
    background: bool,
    chain: tuple[torch.Tensor, torch.Tensor] | None = None,
) -> torch.Tensor:
    """(K, 2) points -> (K + 1, h, w) with the background map last, or (K, h, w) without it. ``chain``: the
    (K, 2) points and (K,) mask the background map draws its segments from, where they differ from the joint
    maps' (a link whose far joint is off the crop still lies on the map up to the border)."""
    maps = gaussian_heatmaps(points, valid, size, sigma)
    if not background:
        return maps
    at, drawn = chain if chain is not None else (points, valid)
    bg = background_map(at, drawn, edges, size, thickness=sigma)
    return torch.cat([maps, bg[None]], dim=0)
