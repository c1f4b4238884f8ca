"""How long the DAG takes on this CPU: every stage's wall-clock hours from its MLflow runs of one profile, and
their sum. A stage run once counts its last finished run; a training interrupted and resumed over several runs
counts its epochs as `accuracy_per_hour` joins them (an epoch trained twice counts once) plus what its finished
run did after the last epoch (test, export). Not counted: process start and data loading before a run starts,
DVC's own work between stages, pauses between sessions. Not a test; writes reports/bench/dag_time_<profile>.md.

    python -m benchmarks.dag_time --cpu "AMD EPYC ..." [--tracking sqlite:///mlflow.db] [--profile default]
        [--pauses pauses.txt]
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from mlflow.entities import Run
from mlflow.tracking import MlflowClient

from benchmarks.accuracy_per_hour import DEFAULT_METRIC, Pause, epoch_hours, paused_hours, read_pauses
from benchmarks.report import publish

COUNTED = ("A stage run once counts its last finished run; a training interrupted and resumed counts its epochs "
           "as `accuracy_per_hour` joins them (an epoch trained twice counts once) plus what its finished run did "
           "after the last epoch. Not counted: process start and data loading before a run starts, DVC's work "
           "between stages, pauses between sessions.")


def runs_by_stage(client: MlflowClient, experiment: str, profile: str) -> dict[str, list[Run]]:
    """Each stage's runs of ``profile``, oldest first, stages in the order they first ran."""
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        raise SystemExit(f"no MLflow experiment {experiment!r}")
    out: dict[str, list[Run]] = {}
    for run in client.search_runs([exp.experiment_id], filter_string=f"tags.profile = '{profile}'",
                                  order_by=["attributes.start_time ASC"], max_results=50000):
        out.setdefault(run.info.run_name, []).append(run)
    return out


def stage_hours(client: MlflowClient, experiment: str, stage: str, runs: list[Run], profile: str,
                pauses: Sequence[Pause] = ()) -> tuple[float, str] | None:
    """(hours, how they were counted) for one stage, less the hours inside ``pauses``; None where it never
    finished."""
    finished = [r for r in runs if r.info.status == "FINISHED" and r.info.end_time]
    if not finished:
        return None
    last = finished[-1]
    resumed = [r for r in runs if r.info.start_time < last.info.start_time and r.info.status != "FINISHED"]
    if not resumed or stage not in DEFAULT_METRIC:  # only the trainings (its keys) resume; the rest start again
        span = (last.info.start_time, last.info.end_time)
        how = f"one run (after {len(resumed)} interrupted)" if resumed else "one run"
        return (span[1] - span[0]) / 3.6e6 - paused_hours([span], pauses), how
    rows, _ = epoch_hours(client, experiment, stage, DEFAULT_METRIC[stage], profile, pauses)
    # from the last epoch's log: only epochs log a training rate (the summary after them logs the metric again)
    epochs = client.get_metric_history(last.info.run_id, "images_per_second")
    tail = (max((m.timestamp for m in epochs), default=last.info.start_time), last.info.end_time)
    after = (tail[1] - tail[0]) / 3.6e6 - paused_hours([tail], pauses)
    return sum(h for _, h, _, _ in rows) + after, f"{len(rows)} epochs over {len(resumed) + 1} runs"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tracking", default="sqlite:///mlflow.db")
    ap.add_argument("--experiment", default="ropose")
    ap.add_argument("--profile", default="default")
    ap.add_argument("--cpu", required=True, help="the CPU the runs ran on, as the report names it (MLflow does "
                                                 "not record it)")
    ap.add_argument("--pauses", type=Path, default=None, help="START END lines (ISO 8601): times not to count, "
                                                              "as in benchmarks.accuracy_per_hour")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    client = MlflowClient(args.tracking)
    pauses = read_pauses(args.pauses) if args.pauses else []
    lines = [f"# The `{args.profile}` DAG's time ({args.cpu})", "",
             f"From the stages' MLflow runs ({args.tracking}). {COUNTED}", "",
             "| stage | hours | counted from | commit |", "|---|---|---|---|"]
    total = 0.0
    for stage, runs in runs_by_stage(client, args.experiment, args.profile).items():
        got = stage_hours(client, args.experiment, stage, runs, args.profile, pauses)
        if got is None:
            lines.append(f"| {stage} | not finished | {len(runs)} runs | |")
            continue
        total += got[0]
        lines.append(f"| {stage} | {got[0]:.3f} | {got[1]} | {runs[-1].data.tags.get('git.commit', '?')[:10]} |")
    lines.append(f"| **all** | **{total:.2f}** | | |")
    publish(args.out or Path(f"reports/bench/dag_time_{args.profile}.md"), lines)


if __name__ == "__main__":
    main()
