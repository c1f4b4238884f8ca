"""Small, real configurations for tests."""

from __future__ import annotations

from ropose.sim.config import SimConfig
from ropose.structures import CameraIntrinsics


def small_sim_config(**update: object) -> SimConfig:
    """A 160x120 TinyRenderer config with a few frames: real rendering, test-sized."""
    base = SimConfig(
        intrinsics=CameraIntrinsics(width=160, height=120, fx=131.25, fy=131.25, cx=79.5, cy=59.5),
        renderer="tiny",
        workers=1,
        splits={"train": 4},
    )
    data = base.model_dump()
    data["sequences"].update(count=1, frames=12)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key].update(value)
        else:
            data[key] = value
    return SimConfig.model_validate(data)
