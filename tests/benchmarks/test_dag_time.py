"""The DAG's time from a real MLflow store: a stage run once, and a training interrupted and resumed, whose
epochs join as `accuracy_per_hour` joins them (an epoch trained twice counts once, the later time)."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from benchmarks.accuracy_per_hour import epoch_hours, read_pauses
from benchmarks.dag_time import runs_by_stage, stage_hours

H = 3_600_000  # one hour in MLflow's milliseconds
T0 = 1_800_000_000_000


def run(client: MlflowClient, exp: str, stage: str, profile: str, start: float, end: float, status: str,
        epochs: dict[int, float] | None = None, summary_at: float | None = None, trained: float | None = None
        ) -> None:
    """A stage's run from hour ``start`` to ``end``; ``epochs``: epoch -> the hour it was logged at; ``trained``:
    the hours of training each epoch logs (`train_seconds`)."""
    r = client.create_run(exp, start_time=T0 + int(start * H), tags={"profile": profile}, run_name=stage)
    for epoch, at in (epochs or {}).items():
        client.log_metric(r.info.run_id, "images_per_second", 10.0, timestamp=T0 + int(at * H), step=epoch)
        if trained is not None:
            client.log_metric(r.info.run_id, "train_seconds", trained * 3600, timestamp=T0 + int(at * H), step=epoch)
        client.log_metric(r.info.run_id, "val_robot.ap_50", 0.1 * epoch, timestamp=T0 + int(at * H), step=epoch)
    if summary_at is not None:  # the summary: the metric again at step 0, with no training rate
        client.log_metric(r.info.run_id, "val_robot.ap_50", 0.5, timestamp=T0 + int(summary_at * H), step=0)
    client.set_terminated(r.info.run_id, status=status, end_time=T0 + int(end * H))


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> tuple[MlflowClient, str]:
    tmp_path = tmp_path_factory.mktemp("mlflow")  # one store: creating its tables takes most of the time
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    exp = client.create_experiment("ropose", artifact_location=(tmp_path / "artifacts").as_uri())
    run(client, exp, "sim", "default", 0.0, 0.5, "FINISHED")
    # epochs 0 and 1 (an hour each), killed; resumed at hour 3 from epoch 1, which is trained again (1 h),
    # then epoch 2 (1 h), the summary and export 0.6 h after the last epoch
    run(client, exp, "train_detector", "default", 0.5, 2.6, "KILLED", {0: 1.5, 1: 2.5})
    run(client, exp, "train_detector", "default", 3.0, 5.6, "FINISHED", {1: 4.0, 2: 5.0}, summary_at=5.5)
    run(client, exp, "train_detector", "ci", 6.0, 6.1, "FINISHED", {0: 6.05})  # another profile: not counted
    run(client, exp, "train_pose@robot", "default", 6.0, 7.0, "KILLED", {0: 6.5})  # never finished
    # epochs of 0.9 h training and 0.1 h validation; killed 0.5 h into epoch 1 after a checkpoint within it,
    # resumed at hour 9: 0.4 h more of epoch 1's training
    run(client, exp, "train_pose@person", "default", 7.0, 8.5, "KILLED", {0: 8.0}, trained=0.9)
    run(client, exp, "train_pose@person", "default", 9.0, 10.5, "FINISHED", {1: 9.5, 2: 10.5}, trained=0.9)
    # a stage that never resumes (the finetune): killed in epoch 2, then run again from its start
    run(client, exp, "finetune", "default", 11.0, 11.5, "KILLED", {0: 11.2, 1: 11.4})
    run(client, exp, "finetune", "default", 12.0, 12.8, "FINISHED", {0: 12.3, 1: 12.5, 2: 12.7})
    # another profile: epoch 1 trained 0.2 h after epoch 0's log, 0.4 h in a run killed before its first log,
    # 0.3 h in the run that logs it (train_seconds 0.9 h, the pauses inside included, as perf_counter counts)
    run(client, exp, "train_detector", "avx2", 0.0, 1.2, "KILLED", {0: 1.0}, trained=0.9)
    run(client, exp, "train_detector", "avx2", 1.5, 1.9, "KILLED")
    run(client, exp, "train_detector", "avx2", 3.0, 4.4, "FINISHED", {1: 3.4, 2: 4.4}, trained=0.9)
    return client, "ropose"


def test_a_stage_run_once_counts_its_run(store: tuple[MlflowClient, str]) -> None:
    client, exp = store
    runs = runs_by_stage(client, exp, "default")
    assert list(runs) == ["sim", "train_detector", "train_pose@robot", "train_pose@person", "finetune"]
    assert len(runs["train_detector"]) == 2
    assert stage_hours(client, exp, "sim", runs["sim"], "default") == pytest.approx((0.5, "one run"))


def test_a_resumed_training_counts_each_epoch_once_and_its_tail(store: tuple[MlflowClient, str]) -> None:
    client, exp = store
    rows, _ = epoch_hours(client, exp, "train_detector", "val_robot.ap_50", "default")
    assert [(e, round(h, 6)) for e, h, _, _ in rows] == [(0, 1.0), (1, 1.0), (2, 1.0)]
    hours, how = stage_hours(client, exp, "train_detector", runs_by_stage(client, exp, "default")["train_detector"],
                             "default")  # type: ignore[misc]
    assert hours == pytest.approx(3.6) and how == "3 epochs over 2 runs"


def test_a_stage_that_starts_again_counts_its_last_run_alone(store: tuple[MlflowClient, str]) -> None:
    client, exp = store
    runs = runs_by_stage(client, exp, "default")["finetune"]
    hours = stage_hours(client, exp, "finetune", runs, "default")
    assert hours == pytest.approx((0.8, "one run (after 1 interrupted)"))


def test_an_epoch_resumed_within_counts_its_training_before_the_resume(store: tuple[MlflowClient, str]) -> None:
    client, exp = store
    rows, _ = epoch_hours(client, exp, "train_pose@person", "val_robot.ap_50", "default")
    assert [(e, round(h, 6)) for e, h, _, _ in rows] == [(0, 1.0), (1, 1.0), (2, 1.0)]  # not 0.5 for epoch 1


def at(hour: float) -> int:
    return T0 + int(hour * H)


def test_pauses_are_not_counted_in_an_epoch_a_resumed_one_or_a_stage(store: tuple[MlflowClient, str]) -> None:
    client, exp = store
    # inside epoch 2 of the detector; in the killed run's part of the person network's epoch 1; inside sim
    pauses = [(at(4.5), at(4.75)), (at(8.2), at(8.3)), (at(0.1), at(0.2))]
    rows, _ = epoch_hours(client, exp, "train_detector", "val_robot.ap_50", "default", pauses)
    assert [(e, round(h, 6)) for e, h, _, _ in rows] == [(0, 1.0), (1, 1.0), (2, 0.75)]
    rows, _ = epoch_hours(client, exp, "train_pose@person", "val_robot.ap_50", "default", pauses)
    assert [(e, round(h, 6)) for e, h, _, _ in rows] == [(0, 1.0), (1, 0.9), (2, 1.0)]
    runs = runs_by_stage(client, exp, "default")
    assert stage_hours(client, exp, "sim", runs["sim"], "default", pauses) == pytest.approx((0.4, "one run"))
    # a pause in the run killed before its first log still falls inside the epoch the next run logs
    rows, _ = epoch_hours(client, exp, "train_detector", "val_robot.ap_50", "avx2", [(at(1.6), at(1.7))])
    assert [(e, round(h, 6)) for e, h, _, _ in rows] == [(0, 1.0), (1, 0.9), (2, 1.0)]


def test_a_pauses_file_is_iso_times_and_a_bad_line_is_named(tmp_path: Path) -> None:
    good = tmp_path / "pauses.txt"
    good.write_text("# stopped for the suite\n2026-12-24T16:17:25 2026-12-24T16:47:11\n\n")
    start = int(datetime(2026, 12, 24, 16, 17, 25, tzinfo=UTC).timestamp() * 1000)
    assert read_pauses(good) == [(start, start + (29 * 60 + 46) * 1000)]
    bad = tmp_path / "bad.txt"
    bad.write_text("2026-12-24T16:17:25 2026-12-24T16:00:00\n")
    with pytest.raises(SystemExit, match=r"bad\.txt:1: the pause ends before it starts"):
        read_pauses(bad)
    bad.write_text("yesterday\n")
    with pytest.raises(SystemExit, match=r"bad\.txt:1: want START END"):
        read_pauses(bad)


def test_a_stage_that_never_finished_has_no_time(store: tuple[MlflowClient, str]) -> None:
    client, exp = store
    runs = runs_by_stage(client, exp, "default")
    assert stage_hours(client, exp, "train_pose@robot", runs["train_pose@robot"], "default") is None
