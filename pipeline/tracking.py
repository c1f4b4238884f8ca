"""The MLflow run every stage opens: SQLite store and artifact root in the repo, tagged for comparison.

The store is portable: its artifact paths are relative to the repository root (see `stage_run`), so a
checkout moved to another folder still finds its runs' artifacts and models, from a stage and from `make ui`.
"""

from __future__ import annotations

import hashlib
import os
import socket
import sqlite3
import subprocess
import sys
from collections.abc import Iterator, Mapping
from contextlib import closing, contextmanager
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

from pipeline.paths import MLFLOW_ARTIFACTS, MLFLOW_DB, PARAMS_FILE
from ropose.errors import RoposeError

# MLflow 3 records an experiment's kind in this experiment tag (the values of the UI's ExperimentKind);
# ropose's is model training, not GenAI. MLflow 3.18's UI itself picks the GenAI or the model-training
# view from its `workflowType` (the URL's ?workflowType=, else the sidebar toggle the browser remembers,
# GenAI by default), not from the tag: `ui_url` names it, so the link opens on the runs table.
EXPERIMENT_KIND_TAG = "mlflow.experimentKind"
CUSTOM_MODEL_DEVELOPMENT = "custom_model_development"
UI_WORKFLOW = "workflowType=machine_learning"
PARAMS_SHA_TAG = "params.sha256"
THREADS_TAG = "torch.threads"  # run.threads as set for this stage


def tracking_uri(root: Path) -> str:
    return f"sqlite:///{root / MLFLOW_DB}"


def git_commit(root: Path) -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def git_dirty(root: Path) -> str:
    """"true" when `git status --porcelain` at ``root`` lists anything, "false" when clean, "unknown"
    outside a git repository (or without git)."""
    try:
        out = subprocess.run(["git", "status", "--porcelain"], cwd=root, capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return "true" if out.stdout.strip() else "false"


def file_sha256(path: Path) -> str:
    """The first 16 hex digits of the file's sha256."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def _relocate_artifacts(root: Path, experiment_id: str) -> None:
    """Store the experiment's artifact location as the relative path `mlartifacts`. MLflow's own API
    cannot: SqlAlchemyStore.create_experiment resolves every local path against the working folder
    (mlflow/utils/uri.py resolve_uri_if_local), so this writes the column itself. Runs, logged
    models and model versions then inherit relative paths from MLflow (create_run appends to it)."""
    with closing(sqlite3.connect(root / MLFLOW_DB)) as db, db:
        db.execute("UPDATE experiments SET artifact_location = ? WHERE experiment_id = ?",
                   (MLFLOW_ARTIFACTS, int(experiment_id)))


def _experiment(mlflow: Any, root: Path, name: str) -> str:
    """The experiment's id, created as a custom-model-training experiment with relative artifacts if
    missing; an existing one gets the kind tag if it lacks one (a kind set in the UI is kept) and, if
    it still has the absolute artifact location ropose used to write for this root, the relative one."""
    found = mlflow.get_experiment_by_name(name)
    if found is None:
        exp_id = mlflow.create_experiment(name, artifact_location=MLFLOW_ARTIFACTS,
                                          tags={EXPERIMENT_KIND_TAG: CUSTOM_MODEL_DEVELOPMENT})
        _relocate_artifacts(root, exp_id)
        return str(exp_id)
    if EXPERIMENT_KIND_TAG not in found.tags:
        mlflow.MlflowClient().set_experiment_tag(found.experiment_id, EXPERIMENT_KIND_TAG, CUSTOM_MODEL_DEVELOPMENT)
    if found.artifact_location in {(root / MLFLOW_ARTIFACTS).as_uri(), str(root / MLFLOW_ARTIFACTS)}:
        _relocate_artifacts(root, found.experiment_id)
    return str(found.experiment_id)


def ui_url(root: Path, base: str = "http://127.0.0.1:5000", experiment: str | None = None) -> str:
    """The MLflow UI's page of the experiment's runs table (``experiment``: by default params.yaml's
    `mlflow.experiment`), in the model-training view; the experiments list while there is none."""
    import yaml

    if experiment is None:
        params = root / PARAMS_FILE
        experiment = (yaml.safe_load(params.read_text()) if params.exists() else {}).get("mlflow", {}).get("experiment")
    row = None
    if experiment and (root / MLFLOW_DB).exists():
        with closing(sqlite3.connect(root / MLFLOW_DB)) as db:
            row = db.execute("SELECT experiment_id FROM experiments WHERE name = ? AND lifecycle_stage = 'active'",
                             (experiment,)).fetchone()
    page = f"experiments/{row[0]}/runs" if row else "experiments"
    return f"{base}/#/{page}?{UI_WORKFLOW}"


PID_TAG, HOST_TAG = "ropose.pid", "ropose.host"  # who runs it: a RUNNING run whose process is gone is stale


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def close_stale_runs(client: Any, experiment_id: str, stage: str) -> list[str]:
    """Mark the stage's RUNNING runs whose process died (a SIGKILL, a lost machine) as KILLED: on this host
    when their PID is gone, and those without a PID tag (written before it existed). Returns their ids."""
    host = socket.gethostname()
    stale = []
    # the stage is compared here, not in the filter: a path in it (`evaluate --data`) may hold a quote
    for run in client.search_runs([experiment_id], filter_string="attributes.status = 'RUNNING'"):
        if run.data.tags.get("dvc.stage") != stage:
            continue
        pid, where = run.data.tags.get(PID_TAG), run.data.tags.get(HOST_TAG)
        if pid is None or (where == host and pid.isdigit() and not _alive(int(pid))):
            client.set_terminated(run.info.run_id, status="KILLED")
            stale.append(run.info.run_id)
    return stale


def _set_threads(params_file: Path) -> str:
    """``params_file``'s run.threads set for this process (the stage validated the whole file already), as the
    tag's value: the count, or "none" in a stage that runs no torch (sim, composite: importing torch would cost
    them ~3.5 s; every stage that runs torch has it loaded by its imports before its run opens)."""
    import yaml
    from pydantic import TypeAdapter, ValidationError

    from ropose.training_config import ThreadCount

    run = (yaml.safe_load(params_file.read_text(encoding="utf-8")) or {}).get("run") or {}
    try:
        threads = TypeAdapter(ThreadCount).validate_python(run.get("threads", "auto"))
    except ValidationError:
        raise RoposeError(f"{params_file}: run.threads must be 'auto' or a count >= 1, "
                          f"got {run['threads']!r}") from None
    if "torch" not in sys.modules:
        return "none"
    from ropose.runtime import configure_threads

    return str(configure_threads(threads))


@contextmanager
def stage_run(stage: str, root: Path, experiment: str, profile: str, params: Mapping[str, Any], *,
              params_file: Path | None = None) -> Iterator[Any]:
    """Open an MLflow run for one stage execution; yields the mlflow module for logging.

    Tags: `dvc.stage`, `git.commit`, `git.dirty`, `profile`, and with ``params_file`` its `params.sha256` (first
    16 hex digits) and `torch.threads`, the threads its `run.threads` sets for the stage ("none" where it runs no
    torch). The experiment is a custom-model-training one (tag `mlflow.experimentKind`, set at creation and added
    to an existing experiment without one).

    Artifact location: the relative path `mlartifacts`, i.e. relative to the working folder, which is
    the repository root both for a stage (DVC and the `ropose` CLI run there; checked here) and for
    `make ui` (it runs `mlflow ui` there), so moving the checkout moves nothing the store points to.
    Not `file:///abs/path` (breaks on a move) and not `mlflow-artifacts:/` (the stages log straight to
    SQLite, and that scheme needs an HTTP tracking server)."""
    os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
    import mlflow

    root = Path(root).resolve()  # a relative root ('.') is the working folder; the store's URIs need it absolute
    if Path.cwd().resolve() != root:
        raise RoposeError(f"stage_run: the MLflow store's artifact paths are relative to the repository root "
                           f"{root}, but the working folder is {Path.cwd()}; run the stage from the root")
    mlflow.set_tracking_uri(tracking_uri(root))
    exp_id = _experiment(mlflow, root, experiment)
    close_stale_runs(mlflow.MlflowClient(), exp_id, stage)
    tags = {"dvc.stage": stage, "git.commit": git_commit(root), "git.dirty": git_dirty(root), "profile": profile,
            PID_TAG: str(os.getpid()), HOST_TAG: socket.gethostname()}
    if params_file is not None:
        tags[PARAMS_SHA_TAG] = file_sha256(params_file)
        tags[THREADS_TAG] = _set_threads(params_file)
    with mlflow.start_run(experiment_id=exp_id, run_name=stage, tags=tags):
        items = list(flatten(params).items())
        for i in range(0, len(items), 100):  # MLflow takes at most 100 params per call
            mlflow.log_params(dict(items[i : i + 100]))
        yield mlflow


PIPELINE_ALIAS = "pipeline"


# what unpickling a logged network imports: MLflow's own inference of this list spawns a process that loads the
# model (about 7 s a model) and missed torchvision for the detector
MODEL_PACKAGES = ("torch", "torchvision", "numpy", "cloudpickle", "ropose")


def model_requirements() -> list[str]:
    """`MODEL_PACKAGES` pinned to the versions installed here (a package not installed is left out)."""
    pins = []
    for package in MODEL_PACKAGES:
        try:
            pins.append(f"{package}=={version(package)}")
        except PackageNotFoundError:
            continue
    return pins


def log_registered_model(mlf: Any, model: Any, name: str, pipeline: bool, **kwargs: Any) -> str:
    """Log ``model`` to the open run (its pip requirements `model_requirements`) and register it as a new
    version of ``name``; the version the DVC pipeline produced (``pipeline``: not an ablation into another
    --out folder) also gets the alias `pipeline`, so the registry tells it from experiments. Returns the version."""
    kwargs.setdefault("pip_requirements", model_requirements())
    info = mlf.pytorch.log_model(model, name="model", registered_model_name=name, **kwargs)
    version = str(info.registered_model_version)
    if pipeline:
        mlf.MlflowClient().set_registered_model_alias(name, PIPELINE_ALIAS, version)
    return version
