from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from ropose.exported import CACHE_ENV

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session", autouse=True)
def export_cache(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The networks' ONNX exports in the session's temporary folder, not the user's cache."""
    path = tmp_path_factory.mktemp("cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(CACHE_ENV, str(path))
        yield path


@pytest.fixture
def repo_root() -> Path:
    return REPO
