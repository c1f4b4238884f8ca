"""The MLflow run every stage opens: a model-training experiment, tags that pin the code and params,
a store that survives moving the checkout, and a registry that tells the pipeline's model from ablations."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from torch import nn

from pipeline.tracking import (
    CUSTOM_MODEL_DEVELOPMENT,
    EXPERIMENT_KIND_TAG,
    PIPELINE_ALIAS,
    log_registered_model,
    stage_run,
    tracking_uri,
    ui_url,
)
from ropose.errors import RoposeError


@pytest.fixture
def root(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A repository root outside any git repository, and the working folder (as DVC runs a stage)."""
    path = tmp_path / "repo"
    path.mkdir()
    monkeypatch.chdir(path)
    return path


def _client(root: Path):  # type: ignore[no-untyped-def]
    import mlflow

    return mlflow.MlflowClient(tracking_uri=tracking_uri(root))


def _git(root: Path, *args: str) -> None:
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=root, check=True,
                   capture_output=True)


def test_only_the_pipeline_version_gets_the_alias(root: Path) -> None:
    with stage_run("train_x", root, "test", "ci", {"a": 1}) as mlf:
        first = log_registered_model(mlf, nn.Linear(2, 1), "ropose-test", True, serialization_format="pickle")
    with stage_run("train_x", root, "test", "ci", {"a": 2}) as mlf:
        second = log_registered_model(mlf, nn.Linear(2, 1), "ropose-test", False, serialization_format="pickle")
        assert str(mlf.MlflowClient().get_model_version_by_alias("ropose-test", PIPELINE_ALIAS).version) == first
    assert (first, second) == ("1", "2")


def test_a_logged_model_pins_what_loading_it_needs(root: Path) -> None:
    from importlib.metadata import version

    with stage_run("train_x", root, "test", "ci", {"a": 1}) as mlf:
        log_registered_model(mlf, nn.Linear(2, 1), "ropose-test", True, serialization_format="pickle")
        pins = Path(mlf.pyfunc.get_model_dependencies("models:/ropose-test/1")).read_text().split()
    # MLflow's inference found only torch for this module; the detector's pickle needs torchvision and ropose too
    for package in ("torch", "torchvision", "ropose"):
        assert f"{package}=={version(package)}" in pins, pins


def test_a_new_experiment_is_a_model_training_experiment(root: Path) -> None:
    with stage_run("sim", root, "ropose", "ci", {}):
        pass
    assert _client(root).get_experiment_by_name("ropose").tags[EXPERIMENT_KIND_TAG] == CUSTOM_MODEL_DEVELOPMENT


def test_the_ui_link_opens_the_runs_table_of_params_yaml_experiment(root: Path) -> None:
    (root / "params.yaml").write_text("mlflow:\n  experiment: mine\n")
    assert ui_url(root) == "http://127.0.0.1:5000/#/experiments?workflowType=machine_learning"  # no store yet
    with stage_run("sim", root, "mine", "ci", {}):
        pass
    exp_id = _client(root).get_experiment_by_name("mine").experiment_id
    assert ui_url(root) == f"http://127.0.0.1:5000/#/experiments/{exp_id}/runs?workflowType=machine_learning"


def test_an_existing_experiment_gets_the_kind_it_lacks_and_keeps_one_it_has(root: Path) -> None:
    client = _client(root)
    client.create_experiment("old")
    client.create_experiment("chosen", tags={EXPERIMENT_KIND_TAG: "genai_development"})
    for name in ("old", "chosen"):
        with stage_run("sim", root, name, "ci", {}):
            pass
    assert client.get_experiment_by_name("old").tags[EXPERIMENT_KIND_TAG] == CUSTOM_MODEL_DEVELOPMENT
    assert client.get_experiment_by_name("chosen").tags[EXPERIMENT_KIND_TAG] == "genai_development"


def test_a_run_is_tagged_with_the_params_file_hash(root: Path) -> None:
    params = root / "params.yaml"
    runs = []
    for text in ("run:\n  seed: 0\n", "run:\n  seed: 1\n"):
        params.write_text(text)
        with stage_run("sim", root, "ropose", "ci", {}, params_file=params) as mlf:
            runs.append(mlf.active_run().info.run_id)
    with stage_run("sim", root, "ropose", "ci", {}) as mlf:
        runs.append(mlf.active_run().info.run_id)
    first, second, without = (_client(root).get_run(run).data.tags for run in runs)
    assert first["params.sha256"] == "93764599da0d274d"  # sha256("run:\n  seed: 0\n"), its first 16 hex digits
    assert len(second["params.sha256"]) == 16 and second["params.sha256"] != first["params.sha256"]
    assert "params.sha256" not in without
    assert (first["dvc.stage"], first["profile"], first["git.commit"]) == ("sim", "ci", "unknown")


def test_a_stage_without_torch_is_tagged_so_and_does_not_load_it(root: Path) -> None:
    # in a process of its own: this one has torch loaded (and taking it out of sys.modules here would reorder
    # the interpreter's teardown)
    (root / "params.yaml").write_text("run:\n  threads: 1\n")
    code = ("import sys; from pathlib import Path; from pipeline.tracking import stage_run\n"
            "with stage_run('sim', Path('.'), 'ropose', 'ci', {}, params_file=Path('params.yaml')) as mlf:\n"
            "    print(mlf.active_run().info.run_id)\n"
            "print('torch' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True)
    run, loaded = done.stdout.split()[-2:]
    assert loaded == "False"
    assert _client(root).get_run(run).data.tags["torch.threads"] == "none"


def test_a_run_sets_and_tags_the_threads_its_params_ask_for(root: Path) -> None:
    import torch

    before = torch.get_num_threads()
    params = root / "params.yaml"
    params.write_text("run:\n  threads: 1\n")
    try:
        with stage_run("sim", root, "ropose", "ci", {}, params_file=params) as mlf:
            assert torch.get_num_threads() == 1
            run = mlf.active_run().info.run_id
        assert _client(root).get_run(run).data.tags["torch.threads"] == "1"
        params.write_text("run:\n  threads: 0\n")
        with pytest.raises(RoposeError, match=r"run\.threads"), stage_run("sim", root, "ropose", "ci", {},
                                                                         params_file=params):
            pass
    finally:
        torch.set_num_threads(before)


def test_a_run_is_tagged_with_whether_the_checkout_is_dirty(root: Path) -> None:
    def dirty() -> str:
        with stage_run("sim", root, "ropose", "ci", {}) as mlf:
            return str(_client(root).get_run(mlf.active_run().info.run_id).data.tags["git.dirty"])

    assert dirty() == "unknown"  # not a git repository
    (root / ".gitignore").write_text("/mlflow.db\n/mlartifacts/\n")  # as in ropose's own .gitignore
    _git(root, "init", "-q")
    _git(root, "add", "-A")
    _git(root, "commit", "-q", "-m", "x")
    assert dirty() == "false"
    (root / "params.yaml").write_text("run:\n  seed: 1\n")
    assert dirty() == "true"


def test_a_moved_store_still_finds_its_artifacts_and_models(tmp_path: Path, root: Path,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    import mlflow

    (root / "note.txt").write_text("hello")
    with stage_run("train_x", root, "ropose", "ci", {"a": 1}) as mlf:
        mlf.log_artifact(str(root / "note.txt"))
        log_registered_model(mlf, nn.Linear(2, 1), "ropose-moved", True, serialization_format="pickle")
        run_id = mlf.active_run().info.run_id
    moved = tmp_path / "elsewhere"
    shutil.move(root, moved)
    monkeypatch.chdir(moved)
    client = _client(moved)
    assert [f.path for f in client.list_artifacts(run_id) if not f.is_dir] == ["note.txt"]
    downloaded = client.download_artifacts(run_id, "note.txt", str(tmp_path / "download"))
    assert Path(downloaded).read_text() == "hello"
    mlflow.set_tracking_uri(tracking_uri(moved))
    assert mlflow.artifacts.load_text(f"runs:/{run_id}/note.txt") == "hello"
    model = mlflow.pytorch.load_model(f"models:/ropose-moved@{PIPELINE_ALIAS}")
    assert isinstance(model, nn.Linear)
    # nothing absolute is baked into the store
    assert not client.get_experiment_by_name("ropose").artifact_location.startswith(("/", "file:"))
    assert not client.get_run(run_id).info.artifact_uri.startswith(("/", "file:"))


def test_an_experiment_from_before_gets_the_relative_location(root: Path) -> None:
    old = _client(root).create_experiment("ropose", artifact_location=(root / "mlartifacts").as_uri())
    with stage_run("sim", root, "ropose", "ci", {}) as mlf:
        run_id = mlf.active_run().info.run_id
    assert _client(root).get_experiment(old).artifact_location == "mlartifacts"
    assert _client(root).get_run(run_id).info.artifact_uri == f"mlartifacts/{run_id}/artifacts"


def test_a_stage_outside_the_root_is_refused(root: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # relative artifact paths would land in the wrong folder
    with pytest.raises(RoposeError, match="working folder"), stage_run("sim", root, "ropose", "ci", {}):
        pass
    assert not (tmp_path / "mlartifacts").exists() and not (root / "mlflow.db").exists()


def test_a_killed_stages_run_is_closed_by_its_next_run(root: Path) -> None:
    import multiprocessing

    def killed() -> None:  # a stage that dies without closing its MLflow run (SIGKILL)
        with stage_run("sim", root, "ropose", "ci", {}):
            os._exit(9)

    proc = multiprocessing.get_context("fork").Process(target=killed)
    proc.start()
    proc.join()
    (dead,) = _client(root).search_runs([_client(root).get_experiment_by_name("ropose").experiment_id])
    assert dead.info.status == "RUNNING"
    with stage_run("train_pose", root, "ropose", "ci", {}):  # another stage leaves it alone
        pass
    assert _client(root).get_run(dead.info.run_id).info.status == "RUNNING"
    with stage_run("sim", root, "ropose", "ci", {}):
        # a live run of the same stage (this one) is not touched
        from pipeline.tracking import close_stale_runs

        exp = _client(root).get_experiment_by_name("ropose").experiment_id
        assert close_stale_runs(_client(root), exp, "sim") == []
    assert _client(root).get_run(dead.info.run_id).info.status == "KILLED"


def test_a_store_opened_in_the_tests_has_the_schema_mlflows_migrations_built(root: Path,
                                                                            mlflow_schema: Path) -> None:
    """The suite copies new stores' tables from one migrated store (tests/conftest.py); the copy is whole."""
    import sqlite3
    from contextlib import closing

    from mlflow.store.db.utils import _get_latest_schema_revision

    with stage_run("sim", root, "ropose", "ci", {}):
        pass

    def tables(path: Path) -> list[tuple[str, str]]:
        with closing(sqlite3.connect(path)) as db:
            return db.execute("SELECT name, sql FROM sqlite_master WHERE type = 'table' ORDER BY name").fetchall()

    assert tables(root / "mlflow.db") == tables(mlflow_schema) and len(tables(mlflow_schema)) > 20
    with closing(sqlite3.connect(root / "mlflow.db")) as db:
        assert db.execute("SELECT version_num FROM alembic_version").fetchall() == [(_get_latest_schema_revision(),)]
        assert {n for (n,) in db.execute("SELECT name FROM experiments")} == {"Default", "ropose"}
