"""Bring a finished `dvc repro` of another checkout (a long default-profile run kept apart from development)
into this one, with every table generated from it: its dvc.lock (less the entries of stages dvc.yaml no longer
defines) and the reports DVC writes, the README's
results table and docs/results.md, the DAG's time and the three trainings' accuracy per hour from its MLflow
store, and with --ship the compact models in ropose/shipped/. Commit what it changes together. Refused when
the run's DAG is not complete (`dvc status` there lists a stage) or its profile is not the one asked for.

    python -m scripts.adopt_run RUN --cpu-label zen3 [--cpu "AMD EPYC ..."] [--ship] [--profile default]
        [--pauses PAUSES.txt]
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from benchmarks.machine import cpu_name
from ropose.io import atomic_write_text

DVC = str(Path(sys.executable).with_name("dvc"))  # the dvc of this interpreter's environment
TRAININGS = ("train_detector", "train_pose@robot", "train_pose@person")
KEPT = ("bench",)  # reports/ folders of this checkout the run does not write (benchmark reports)


def run_profile(run: Path) -> str:
    return str((yaml.safe_load((run / "params.yaml").read_text()) or {}).get("run", {}).get("profile", "?"))


def stale_stages(run: Path) -> list[str]:
    """The stages `dvc status` lists in the run's checkout (empty: its DAG is complete and up to date)."""
    out = subprocess.run([DVC, "status"], cwd=run, capture_output=True,
                         text=True)
    if out.returncode != 0:
        return ["(dvc status failed: " + (out.stderr.strip().splitlines() or ["?"])[-1] + ")"]
    if "up to date" in out.stdout:
        return []
    return [line.rstrip(":") for line in out.stdout.splitlines() if line.strip() and not line[0].isspace()]


def copy_reports(run: Path, root: Path) -> list[str]:
    """The run's dvc.lock and reports/ (but this checkout's `KEPT` folders), replacing this checkout's."""
    shutil.copy2(run / "dvc.lock", root / "dvc.lock")
    copied = ["dvc.lock"]
    for item in sorted((run / "reports").iterdir()):
        if item.name in KEPT:
            continue
        target = root / "reports" / item.name
        if target.is_dir():
            shutil.rmtree(target)
        (shutil.copytree if item.is_dir() else shutil.copy2)(item, target)
        copied.append(f"reports/{item.name}")
    return copied


def bench_commands(store: Path, profile: str, cpu: str, label: str, pauses: Path | None) -> list[list[str]]:
    """The benchmark modules and their arguments that time the run from its MLflow store ``store``."""
    common = ["--tracking", f"sqlite:///{store}", "--profile", profile, "--cpu", cpu]
    common += ["--pauses", str(pauses.resolve())] if pauses else []
    commands = [["benchmarks.dag_time", *common, "--out", f"reports/bench/dag_time_{profile}_{label}.md"]]
    for stage in TRAININGS:
        out = f"reports/bench/accuracy_per_hour_{stage.replace('@', '_')}_{label}.md"
        commands.append(["benchmarks.accuracy_per_hour", *common, "--stage", stage, "--out", out])
    return commands


def defined_stages(root: Path) -> set[str]:
    """The stage names `dvc stage list` gives at ``root`` (a foreach stage as one name per item)."""
    out = subprocess.run([DVC, "stage", "list", "--name-only"], cwd=root,
                         capture_output=True, text=True, check=True)
    return set(out.stdout.split())


def prune_lock(lock: Path, stages: set[str]) -> list[str]:
    """Drop the lock's entries of stages not in ``stages`` (DVC keeps an entry after its stage was renamed or
    became a foreach one), leaving every other line as DVC wrote it; returns the names dropped."""
    kept: list[str] = []
    dropped: list[str] = []
    keep = True
    for line in lock.read_text().splitlines(keepends=True):
        entry = re.match(r"^  ([^\s:]+):\s*$", line)
        if entry:
            keep = entry.group(1) in stages
            dropped += [] if keep else [entry.group(1)]
        elif not line.startswith(" "):
            keep = True  # a top-level key (schema, stages)
        kept += [line] if keep else []
    if dropped:
        atomic_write_text(lock, "".join(kept))
    return dropped


def module(name: str, *args: str) -> None:
    print("+ python -m", name, *args, flush=True)
    subprocess.run([sys.executable, "-m", name, *args], check=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path, help="the checkout whose `dvc repro` finished")
    ap.add_argument("--cpu-label", required=True, help="short name in the report files, e.g. zen3")
    ap.add_argument("--cpu", default=None, help="the CPU the run ran on (default: this machine's)")
    ap.add_argument("--profile", default="default")
    ap.add_argument("--ship", action="store_true", help="also ship its models (scripts.ship_models)")
    ap.add_argument("--pauses", type=Path, default=None,
                    help="spans when other work shared the run's cores (benchmarks.dag_time --pauses)")
    args = ap.parse_args()
    run, root = args.run.resolve(), Path.cwd()
    if run_profile(run) != args.profile:
        sys.exit(f"error: {run}/params.yaml: run.profile is {run_profile(run)}, not {args.profile}")
    stale = stale_stages(run)
    if stale:
        sys.exit(f"error: {run}: the DAG is not complete, `dvc status` lists {', '.join(stale)}")
    print("copied:", ", ".join(copy_reports(run, root)))
    print("dvc.lock entries of stages no longer defined, dropped:",
          ", ".join(prune_lock(root / "dvc.lock", defined_stages(root))) or "none")
    cpu = args.cpu or cpu_name()
    module("scripts.results_table")
    for name, *rest in bench_commands(run / "mlflow.db", args.profile, cpu, args.cpu_label, args.pauses):
        module(name, *rest)
    if args.ship:
        module("scripts.ship_models", "--root", str(run))


if __name__ == "__main__":
    main()
