from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import closing
from pathlib import Path
from typing import Any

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


@pytest.fixture(scope="session", autouse=True)
def mlflow_schema(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A new in-process MLflow store gets its tables copied from one that MLflow's own migrations built
    once this session: its 70 migrations cost about 1.5 s a store (Zen 5), paid by every test that opens a fresh root.
    Stages the tests run in subprocesses (the ci DAG, the CLI) still migrate their stores themselves."""
    import sqlalchemy
    from mlflow.store.db import utils

    migrate = getattr(utils, "_initialize_tables", None)
    schema = tmp_path_factory.mktemp("mlflow_schema") / "schema.db"
    if migrate is None:  # another MLflow's internals: every store migrates itself, only slower
        yield schema
        return
    engine = sqlalchemy.create_engine(f"sqlite:///{schema}")
    migrate(engine)
    engine.dispose()

    def copy_schema(engine: Any) -> None:
        if engine.dialect.name != "sqlite":
            migrate(engine)
            return
        target = engine.raw_connection()
        try:
            with closing(sqlite3.connect(schema)) as source:
                source.backup(target.driver_connection)
        finally:
            target.close()

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(utils, "_initialize_tables", copy_schema)
        yield schema


@pytest.fixture
def repo_root() -> Path:
    return REPO
