"""The `ropose` CLI: help, one subcommand per stage, errors as one line naming the cause."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml
from typer.testing import CliRunner

from pipeline.cli import app
from pipeline.compose import compose

runner = CliRunner()


def test_help_lists_the_stages() -> None:
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for command in ("sim", "composite", "train-pose", "evaluate", "compose"):
        assert command in result.output


def test_sim_help() -> None:
    result = runner.invoke(app, ["sim", "--help"])
    assert result.exit_code == 0 and "--params" in result.output


def test_bad_params_fail_before_any_work(repo_root: Path, tmp_path: Path) -> None:
    data = compose(repo_root / "params", "ci", ["sim.camera.radius=[-2.0,3.0]"])
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    result = runner.invoke(app, ["sim", "--params", str(path), "--out", str(out)])
    assert result.exit_code == 2
    assert "sim.camera.radius" in result.output and "radius must be positive" in result.output
    assert not out.exists()


def test_compose_unknown_profile_is_an_error(tmp_path: Path) -> None:
    result = runner.invoke(app, ["compose", "--profile", "nope", "--out", str(tmp_path / "p.yaml")])
    assert result.exit_code == 2 and "nope" in result.output
    assert not (tmp_path / "p.yaml").exists()


def test_compose_writes_a_valid_profile(tmp_path: Path) -> None:
    out = tmp_path / "p.yaml"
    result = runner.invoke(app, ["compose", "--profile", "ci", "--out", str(out)])
    assert result.exit_code == 0
    assert yaml.safe_load(out.read_text())["run"]["profile"] == "ci"


def _command(*args: str, cwd: Path, setup: str = "") -> subprocess.CompletedProcess[str]:
    """`ropose ARGS` as the console script runs it (`pipeline.cli.main`, which ends the process itself), after the
    Python statement ``setup``."""
    code = f"import sys\n{setup}\nfrom pipeline.cli import main\nsys.argv[:] = ['ropose', *{list(args)!r}]\nmain()"
    return subprocess.run([sys.executable, "-c", code], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_the_command_keeps_its_exit_status_output_and_exit_handlers(repo_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "p.yaml"
    done = _command("compose", "--profile", "ci", "--out", str(out), cwd=repo_root)
    assert done.returncode == 0 and f"wrote {out}" in done.stdout and yaml.safe_load(out.read_text())
    failed = _command("compose", "--profile", "nope", "--out", str(tmp_path / "q.yaml"), cwd=repo_root)
    assert failed.returncode == 2 and "error:" in failed.stderr and "nope" in failed.stderr
    helped = _command("--help", cwd=repo_root, setup="import atexit; atexit.register(lambda: print('handler ran'))")
    assert helped.returncode == 0 and "train-pose" in helped.stdout and "handler ran" in helped.stdout
