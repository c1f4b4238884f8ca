"""From a render and the scene's link frames to labels: 2D/3D keypoints, visibility, boxes, masks."""

from __future__ import annotations

import cv2
import numpy as np

from ropose.geometry import F64, invert_transform, project_points, transform_points
from ropose.sim.scene import Render
from ropose.structures import Box, Category, InstanceLabel, KeypointLabel, Visibility


def keypoint_visibility(
    uv: F64, z: F64, render: Render, body: int, near: float, tolerance: float, window: int
) -> list[Visibility]:
    """OUTSIDE if behind the camera or off the image; VISIBLE if a pixel of the body's own surface
    near the projection is at most ``tolerance`` in front of the joint (a joint sits inside its
    link, so the link's own skin is always a little closer); OCCLUDED otherwise."""
    h, w = render.body.shape
    out = []
    for (u, v), depth in zip(uv, z, strict=True):
        if not (depth > near and 0 <= u < w and 0 <= v < h):
            out.append(Visibility.OUTSIDE)
            continue
        c, r = int(u), int(v)
        r0, r1, c0, c1 = max(r - window, 0), min(r + window + 1, h), max(c - window, 0), min(c + window + 1, w)
        own = render.body[r0:r1, c0:c1] == body
        seen = own & (render.depth[r0:r1, c0:c1] >= depth - tolerance)
        out.append(Visibility.VISIBLE if seen.any() else Visibility.OCCLUDED)
    return out


def instance_label(
    *,
    instance_id: int,
    category: Category,
    model: str,
    skeleton: str,
    names: tuple[str, ...],
    points_world: F64,
    world_from_camera: F64,
    k: F64,
    render: Render,
    body: int,
    near: float,
    tolerance: float,
    window: int,
    joint_positions: tuple[float, ...] = (),
) -> InstanceLabel:
    cam = transform_points(invert_transform(world_from_camera), points_world)
    uv = project_points(cam, k)
    vis = keypoint_visibility(uv, cam[:, 2], render, body, near, tolerance, window)
    keypoints = [
        KeypointLabel(name=n, u=float(p[0]), v=float(p[1]), visibility=s, world=pw.tolist(), camera=pc.tolist())
        for n, p, s, pw, pc in zip(names, uv, vis, points_world, cam, strict=True)
    ]
    return InstanceLabel(
        instance_id=instance_id,
        category=category,
        model=model,
        skeleton=skeleton,
        box=Box.from_mask(render.body == body),
        keypoints=keypoints,
        joint_positions=list(joint_positions),
    )


def instance_mask(render: Render, bodies: list[int]) -> np.ndarray:
    """uint8 mask: 0 background, i+1 where bodies[i] is the visible surface."""
    mask = np.zeros(render.body.shape, dtype=np.uint8)
    for i, body in enumerate(bodies):
        mask[render.body == body] = i + 1
    return mask


def greenscreen(render: Render, rgb_background: tuple[int, int, int]) -> np.ndarray:
    """The render with every background pixel set to the chroma-key colour."""
    out = render.rgb.copy()
    fill = np.empty_like(out)
    fill[:] = rgb_background
    # cv2's masked copy is several times faster than numpy boolean indexing at 640x480
    cv2.copyTo(fill, (render.body < 0).view(np.uint8), out)
    return out
