"""SE(3) helpers, pinhole projection, spherical camera sampling and the look-at rotation.

Camera frames follow OpenCV: x right, y down, z along the optical axis.
A pose ``T_a_b`` maps coordinates in frame b into frame a (4x4 homogeneous).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def make_transform(rotation: F64, translation: F64) -> F64:
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def invert_transform(t: F64) -> F64:
    r = t[:3, :3]
    return make_transform(r.T, -r.T @ t[:3, 3])


def transform_points(t: F64, points: F64) -> F64:
    """Apply a 4x4 transform to (N,3) points."""
    return points @ t[:3, :3].T + t[:3, 3]


def quat_xyzw_to_matrix(q: F64) -> F64:
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def project_points(points_cam: F64, k: F64) -> F64:
    """Pinhole projection of (N,3) camera-frame points: u = fx X/Z + cx, v = fy Y/Z + cy."""
    z = points_cam[:, 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = points_cam[:, :2] / z
    return uv * np.array([k[0, 0], k[1, 1]]) + np.array([k[0, 2], k[1, 2]])


def spherical_to_cartesian(radius: float, polar: float, azimuth: float) -> F64:
    """Point on a sphere; polar is measured from the +z axis (0 = straight above)."""
    s = np.sin(polar)
    return radius * np.array([s * np.cos(azimuth), s * np.sin(azimuth), np.cos(polar)])


def look_at_rotation(eye: F64, target: F64, up: F64) -> F64:
    """World-from-camera rotation of an OpenCV camera at ``eye`` looking at ``target``.

    Thesis eq. 3.1-3.7: the optical axis is the normalised direction to the target; the other
    two axes come from cross products with an up vector, whose choice sets the roll.
    """
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    norm = np.linalg.norm(x)
    if norm < 1e-9:
        raise ValueError("up vector is parallel to the viewing direction")
    x = x / norm
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def random_unit_vector(rng: np.random.Generator) -> F64:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def rotation_angle_between(r_a: F64, r_b: F64) -> float:
    """Angle in radians of the rotation that takes r_a to r_b."""
    c = (np.trace(r_a.T @ r_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))
