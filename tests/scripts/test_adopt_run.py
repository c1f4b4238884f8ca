"""Adopting another checkout's run: refused while its DAG is incomplete, and its reports replace this
checkout's except the benchmark reports."""

from __future__ import annotations

import subprocess
from pathlib import Path

from scripts.adopt_run import DVC, bench_commands, copy_reports, defined_stages, prune_lock, run_profile, stale_stages


def dvc_project(tmp: Path) -> Path:
    """A one-stage DVC project (no git) whose stage copies in.txt to out.txt."""
    tmp.mkdir()
    subprocess.run([DVC, "init", "--no-scm", "-q"], cwd=tmp, check=True)
    (tmp / "in.txt").write_text("a\n")
    (tmp / "dvc.yaml").write_text("stages:\n  copy:\n    cmd: cp in.txt out.txt\n    deps: [in.txt]\n"
                                  "    outs: [out.txt]\n")
    return tmp


def test_a_stage_not_run_is_listed_and_a_finished_dag_is_not(tmp_path: Path) -> None:
    project = dvc_project(tmp_path / "p")
    assert stale_stages(project) == ["copy"]
    subprocess.run([DVC, "repro", "-q"], cwd=project, check=True)
    assert stale_stages(project) == []


def test_reports_are_replaced_but_the_benchmarks_kept(tmp_path: Path) -> None:
    run, root = tmp_path / "run", tmp_path / "root"
    for base, text in ((run, "run"), (root, "old")):
        (base / "reports" / "evaluate").mkdir(parents=True)
        (base / "reports" / "evaluate" / "metrics.json").write_text(text)
        (base / "reports" / "bench").mkdir()
        (base / "reports" / "bench" / "x.md").write_text(text)
        (base / "dvc.lock").write_text(text)
    (root / "reports" / "evaluate" / "gone.json").write_text("stale")
    (run / "params.yaml").write_text("run: {profile: default}\n")
    copied = copy_reports(run, root)
    assert copied == ["dvc.lock", "reports/evaluate"]
    assert (root / "reports" / "evaluate" / "metrics.json").read_text() == "run"
    assert not (root / "reports" / "evaluate" / "gone.json").exists()
    assert (root / "reports" / "bench" / "x.md").read_text() == "old"
    assert (root / "dvc.lock").read_text() == "run"
    assert run_profile(run) == "default"


def test_the_pauses_reach_every_timing_and_each_writes_its_own_report(tmp_path: Path) -> None:
    pauses = tmp_path / "pauses.txt"
    commands = bench_commands(tmp_path / "mlflow.db", "default", "AMD EPYC", "zen5", pauses)
    assert [c[0] for c in commands] == ["benchmarks.dag_time"] + ["benchmarks.accuracy_per_hour"] * 3
    for command in commands:
        assert command[command.index("--pauses") + 1] == str(pauses.resolve())
        assert command[command.index("--tracking") + 1] == f"sqlite:///{tmp_path / 'mlflow.db'}"
    outs = [c[c.index("--out") + 1] for c in commands]
    assert len(set(outs)) == 4 and all(o.endswith("_zen5.md") for o in outs)
    assert all("--pauses" not in c for c in bench_commands(tmp_path / "m.db", "default", "x", "y", None))


def test_the_lock_loses_the_entries_of_stages_no_longer_defined_and_keeps_the_rest_as_written(tmp_path: Path) -> None:
    project = dvc_project(tmp_path / "p")
    subprocess.run([DVC, "repro", "-q"], cwd=project, check=True)
    lock = project / "dvc.lock"
    current = lock.read_text()
    stale = current.split("stages:\n")[1].replace("  copy:", "  old:")  # as a renamed stage leaves it
    lock.write_text(current.replace("stages:\n", "stages:\n" + stale))
    assert prune_lock(lock, defined_stages(project)) == ["old"]
    assert lock.read_text() == current and stale_stages(project) == []
    assert prune_lock(lock, defined_stages(project)) == [] and lock.read_text() == current
