"""Online finetuning while streaming: mined frames start a background round every N samples, and its
weights replace the running detector's heads between frames (the backbone untouched)."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
import pytest
import torch

from ropose.app.source import SourceFrame
from ropose.app.stream import FrameResult
from ropose.detect.model import head_parameter_names
from ropose.detect.predict import Detector
from ropose.errors import RoposeError
from ropose.finetune.config import FinetuneConfig, FinetuneTrainConfig, MiningConfig
from ropose.finetune.online import ROUNDS_FILE, OnlineFinetuner, Round
from ropose.instances import Instances
from tests.helpers import tiny_model_files

SKELETONS = {"robot": "arm7", "person": "humanoid15"}


def _result(i: int, missed: bool) -> FrameResult:
    rng = np.random.default_rng(i)
    image = rng.integers(0, 255, (96, 128, 3), dtype=np.uint8)
    kp = np.stack([30 + np.arange(7) * 8.0, 20 + np.arange(7) * 6.0, np.full(7, 0.9)], axis=1)
    robots = Instances(np.array([[25.0, 15.0, 90.0, 70.0]]), np.array([0.8]), np.array(["robot"]), kp[None])
    return FrameResult(SourceFrame(i, f"f{i}", image, "0"), {"robot": robots}, {"robot": np.array([missed])}, True, {})


@pytest.fixture()
def detector(tmp_path: Path) -> Detector:
    path, _ = tiny_model_files(tmp_path / "models")
    return Detector.load(path, "cpu", bf16=False, single_view=True)


def test_rounds_run_in_the_background_and_swap_in_only_new_heads(detector: Detector, tmp_path: Path) -> None:
    cfg = FinetuneConfig(mining=MiningConfig(min_joints=5),
                         train=FinetuneTrainConfig(epochs=2, lr=0.02, momentum=0.9, batch_size=2))
    before = {k: v.clone() for k, v in detector.model.state_dict().items()}
    sink = OnlineFinetuner(detector, cfg, every=2, work_dir=tmp_path / "ft", skeletons=SKELETONS)
    for i in range(6):
        sink.write(_result(i, missed=i % 3 != 2))  # frames 2 and 5 were detected: nothing to mine
    sink.close()
    assert sink.counts.admitted == 4 and sink.counts.reasons["no_miss"] == 2
    assert sink.swaps >= 1 and all(r.error is None for r in sink.rounds), sink.rounds
    after = detector.model.state_dict()
    heads = set(head_parameter_names(detector.model, detector.cfg))
    moved = [k for k in before if not torch.equal(before[k], after[k])]
    assert moved and set(moved) <= heads
    summary = json.loads((tmp_path / "ft" / ROUNDS_FILE).read_text())
    assert summary["swaps"] == sink.swaps and summary["rounds"][0]["samples"] == 2
    assert (tmp_path / "ft" / summary["rounds"][0]["model"]).is_file()


def test_each_round_trains_on_the_new_samples_only_and_waiting_frames_are_bounded(detector: Detector,
                                                                                  tmp_path: Path) -> None:
    cfg = FinetuneConfig(mining=MiningConfig(min_joints=5), train=FinetuneTrainConfig(epochs=1, batch_size=2))
    sink = OnlineFinetuner(detector, cfg, every=2, work_dir=tmp_path / "ft", skeletons=SKELETONS, background=False)
    for i in range(6):
        sink.write(_result(i, missed=True))
    sink.close()
    assert [r.samples for r in sink.rounds] == [2, 2, 2] and sink.swaps == 3 and not sink.pending
    busy = OnlineFinetuner(detector, cfg, every=2, work_dir=tmp_path / "ft2", skeletons=SKELETONS)
    release = threading.Event()
    busy.running = Round(2, tmp_path / "busy.pt", thread=threading.Thread(target=release.wait))
    busy.running.thread.start()  # type: ignore[union-attr]
    try:  # a round in progress: frames wait, the newest kept
        for i in range(5):
            busy.write(_result(i, missed=True))
    finally:
        release.set()
    assert [f.index for f in busy.pending] == [3, 4] and busy.counts.reasons["overflow"] == 3
    assert busy.counts.admitted + sum(busy.counts.reasons.values()) == busy.counts.frames


def test_an_exported_runtime_or_a_zero_interval_is_refused(detector: Detector, tmp_path: Path) -> None:
    with pytest.raises(RoposeError, match="every"):
        OnlineFinetuner(detector, FinetuneConfig(), every=0, work_dir=tmp_path, skeletons=SKELETONS)
    onnx = Detector(object(), detector.cfg, detector.device)  # type: ignore[arg-type]
    with pytest.raises(RoposeError, match="runtime torch"):
        OnlineFinetuner(onnx, FinetuneConfig(), every=1, work_dir=tmp_path, skeletons=SKELETONS)


def test_an_interrupted_stream_leaves_a_running_round_instead_of_waiting(detector: Detector, tmp_path: Path) -> None:
    sink = OnlineFinetuner(detector, FinetuneConfig(), every=2, work_dir=tmp_path / "ft", skeletons=SKELETONS)
    release = threading.Event()
    sink.running = Round(2, tmp_path / "busy.pt", thread=threading.Thread(target=release.wait, daemon=True))
    sink.rounds.append(sink.running)
    sink.running.thread.start()  # type: ignore[union-attr]
    try:
        sink.interrupt()
        closer = threading.Thread(target=sink.close)  # a join of the round would block until release
        closer.start()
        closer.join(10)
        assert not closer.is_alive()
        summary = json.loads((tmp_path / "ft" / ROUNDS_FILE).read_text())
        assert sink.swaps == 0 and summary["rounds"][0]["error"].startswith("abandoned")
    finally:
        release.set()
