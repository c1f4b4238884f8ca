"""Compose the Hydra tree in params/ into a params.yaml, as `dvc exp run` does."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from ropose.io import atomic_write_text


def compose(params_dir: Path, profile: str = "default", overrides: list[str] | None = None) -> dict[str, Any]:
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=str(params_dir.resolve()), version_base="1.3"):
        cfg = hydra_compose(config_name="config", overrides=[f"profile={profile}", *(overrides or [])])
    data = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(data, dict)
    return data  # type: ignore[return-value]


def write_params(data: dict[str, Any], path: Path) -> None:
    header = "# Composed from params/ by `ropose compose` (or `dvc exp run`); edit params/, not this file.\n"
    atomic_write_text(path, header + yaml.safe_dump(data, sort_keys=False))
