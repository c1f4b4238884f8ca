"""What each hour of training buys on this CPU: a training stage's validation metric per epoch against the
wall-clock hours it took to get there, read from that stage's MLflow runs (a training interrupted and resumed
over several runs is joined up, epoch by epoch; each epoch's hours run from the previous epoch's log, or the
run's start, to its own). Not a test; writes reports/bench/accuracy_per_hour_<stage>.md.

    python -m benchmarks.accuracy_per_hour [--tracking sqlite:///mlflow.db] [--stage train_detector]
        [--metric val_robot.ap_50] [--pauses pauses.txt]

``--pauses``: a file of "START END" lines (ISO 8601 times, UTC where no zone is given) when the runs' processes
were stopped (SIGSTOP) or shared the CPU with other work; the hours each epoch spent in them are not counted.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from mlflow.tracking import MlflowClient

from benchmarks.report import publish

DEFAULT_METRIC = {"train_detector": "val_robot.ap_50", "train_pose@robot": "val_pck_0.5",
                  "train_pose@person": "val_pck_0.5"}


Pause = tuple[int, int]  # MLflow milliseconds, start and end


def read_pauses(path: Path) -> list[Pause]:
    """``path``'s "START END" lines (ISO 8601; UTC where no zone is given); blank lines and # comments skipped."""
    def ms(text: str) -> int:
        t = datetime.fromisoformat(text)
        return int((t if t.tzinfo else t.replace(tzinfo=UTC)).timestamp() * 1000)

    pauses = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        fields = line.split("#")[0].split()
        if not fields:
            continue
        try:
            start, end = (ms(f) for f in fields)
        except ValueError as exc:
            raise SystemExit(f"{path}:{n}: want START END as ISO 8601 times ({exc})") from exc
        if end <= start:
            raise SystemExit(f"{path}:{n}: the pause ends before it starts")
        pauses.append((start, end))
    return pauses


def paused_hours(spans: Sequence[tuple[int, int]], pauses: Sequence[Pause]) -> float:
    """The hours of ``pauses`` that fall inside ``spans`` (both in MLflow milliseconds)."""
    return sum(max(0, min(b, pe) - max(a, ps)) for a, b in spans for ps, pe in pauses) / 3.6e6


def epoch_hours(client: MlflowClient, experiment: str, stage: str, metric: str, profile: str | None = None,
                pauses: Sequence[Pause] = ()) -> tuple[list[tuple[int, float, float, float]], dict[str, str]]:
    """(epoch, hours of that epoch, metric, train img/s) in epoch order over the stage's runs of ``profile``
    (default: the latest run's), the last run's tags. The runs form one training as resumes do: a run that
    starts at epoch s replaces what the runs before it logged from epoch s on (an epoch trained twice counts
    once, the later time), and one that starts at epoch 0 starts the chain afresh (another training). The
    hours inside ``pauses`` are not counted."""
    exp = client.get_experiment_by_name(experiment)
    if exp is None:
        raise SystemExit(f"no MLflow experiment {experiment!r}")
    runs = client.search_runs([exp.experiment_id], filter_string=f"attributes.run_name = '{stage}'",
                              order_by=["attributes.start_time ASC"], max_results=50000)
    profile = profile or (runs[-1].data.tags.get("profile") if runs else None)
    runs = [r for r in runs if r.data.tags.get("profile") == profile]
    if not runs:
        raise SystemExit(f"no MLflow run of stage {stage!r} (profile {profile})")
    rows: dict[int, tuple[float, float, float]] = {}
    spans: dict[int, list[tuple[int, int]]] = {}  # the wall-clock stretches each epoch's hours cover
    firsts: dict[int, float] = {}  # a run's first epoch -> its training seconds, where logged
    before: dict[int, list[tuple[int, int]]] = {}  # ... and the stretches of earlier runs killed within it
    validation: list[float] = []  # hours between an epoch's training and its log, over the whole epochs
    pending: list[tuple[int, int]] = []  # time since the last logged epoch, in runs killed before the next
    last_epoch = -1
    for run in runs:
        rates = {m.step: m.value for m in client.get_metric_history(run.info.run_id, "images_per_second")}
        trained = {m.step: m.value / 3600 for m in client.get_metric_history(run.info.run_id, "train_seconds")}
        # an epoch is a step with a training rate: the stage's summary, logged at step 0 after the last epoch,
        # has none (a rerun of a finished training logs only that)
        history = sorted((m for m in client.get_metric_history(run.info.run_id, metric) if m.step in rates),
                         key=lambda m: m.step)
        if not history:  # killed within its first epoch: that time belongs to the next run's first epoch
            pending.append((run.info.start_time, run.info.end_time or run.info.start_time))
            continue
        first = history[0].step
        pending = pending if first == last_epoch + 1 else []
        rows = {e: r for e, r in rows.items() if e < first}
        firsts = {e: h for e, h in firsts.items() if e < first}
        last = run.info.start_time
        for m in history:
            rows[m.step] = ((m.timestamp - last) / 3.6e6, m.value, rates[m.step])
            spans[m.step] = [(last, m.timestamp)]
            if m.step in trained and m is history[0]:
                firsts[m.step] = trained[m.step]
                before[m.step] = pending
            elif m.step in trained:
                validation.append(rows[m.step][0] - trained[m.step])
            last = m.timestamp
        pending, last_epoch = [(last, run.info.end_time or last)], history[-1].step
    # a run resumed within an epoch trained part of its first epoch before it started: that epoch counts its
    # training seconds (the part before the resume included) and a validation as long as the others' median
    val = float(np.median(validation)) if validation else 0.0
    for e, hours in firsts.items():
        if hours + val > rows[e][0]:
            rows[e] = (hours + val, *rows[e][1:])
            spans[e] += before.get(e, [])
    rows = {e: (r[0] - paused_hours(spans[e], pauses), *r[1:]) for e, r in rows.items()}
    tags = {k: v for k, v in runs[-1].data.tags.items() if not k.startswith("mlflow.")}
    return [(e, *rows[e]) for e in sorted(rows)], tags


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tracking", default="sqlite:///mlflow.db")
    ap.add_argument("--experiment", default="ropose")
    ap.add_argument("--stage", default="train_detector")
    ap.add_argument("--metric", default=None, help="default: val robot AP50 for the detector, val PCK@0.5 for the "
                                                   "pose networks (they rank epochs by PCK@0.2)")
    ap.add_argument("--profile", default=None, help="the runs of this profile (default: the latest run's)")
    ap.add_argument("--cpu", required=True, help="the CPU the runs trained on, as the report names it "
                                                 "(MLflow does not record it)")
    ap.add_argument("--pauses", type=Path, default=None, help="START END lines: times not to count")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    metric = args.metric or DEFAULT_METRIC.get(args.stage, "val_loss")
    pauses = read_pauses(args.pauses) if args.pauses else []
    rows, tags = epoch_hours(MlflowClient(args.tracking), args.experiment, args.stage, metric, args.profile, pauses)
    total = 0.0
    lines = [f"# Accuracy per hour of training: {args.stage} ({args.cpu})", "",
             f"Profile `{tags.get('profile', '?')}`, commit {tags.get('git.commit', '?')[:10]}, "
             f"{tags.get('torch.threads', '?')} torch threads; from its MLflow runs ({args.tracking}). Hours are wall "
             "clock from the previous epoch's log (or the run's start: its dataset loading before the run is not "
             "counted) to the epoch's, validation included; pauses between resumed runs and a partial epoch lost "
             "to an interruption are not counted, an epoch resumed from a checkpoint within it counts its "
             "training seconds before and after and the other epochs' median validation, and an epoch trained "
             "twice counts its later time."
             + (f" {len(pauses)} pauses listed in {args.pauses} ({sum(e - s for s, e in pauses) / 3.6e6:.2f} h: the "
                "processes stopped or sharing the CPU) are not counted." if pauses else "")
             + " The training's own schedule (a shorter run's schedule ends sooner, so it scores more at its end than "
             "this run does at the same epoch).", "",
             f"| epoch | hours | hours in all | {metric} | train img/s |", "|---|---|---|---|---|"]
    for epoch, hours, value, rate in rows:
        total += hours
        lines.append(f"| {epoch} | {hours:.3f} | {total:.2f} | {value:.4f} | {rate:.2f} |")
    publish(args.out or Path(f"reports/bench/accuracy_per_hour_{args.stage.replace('@', '_')}.md"), lines)


if __name__ == "__main__":
    main()
