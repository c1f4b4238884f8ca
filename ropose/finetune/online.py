"""Online finetuning while streaming (the thesis's `yolo_online_finetune`): a sink of the streaming
application that mines every frame it sees, finetunes a copy of the detector in a background thread
every ``every`` new samples, and swaps the new weights into the running detector between frames.

Each round trains on the samples mined since the last round began, from the weights running then: every
sample teaches one round (a round on all samples so far would retrain the first ones again and again), and
memory holds at most ``every`` waiting frames (the newest; older ones are counted as ``overflow``). There is
no original training data in a stream, so ``original_share`` does not apply; ``mining.every`` does.

The running detector is never trained in place: training builds its own model from a snapshot of the
current weights, so inference and training never share a tensor, and the swap (`load_state_dict`
on the caller's thread, after a frame's sinks and before the next frame) is the only write. Each
round's weights are exported into ``work_dir`` with the cuts the detector runs at, so the user keeps them.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from ropose.app.stream import FrameResult
from ropose.dataset import open_split
from ropose.detect.config import DetectDataConfig, DetectorConfig
from ropose.detect.data import DetectionDataset
from ropose.detect.model import KIND
from ropose.detect.predict import Detector
from ropose.detect.thresholds import export_detector
from ropose.errors import RoposeError
from ropose.finetune.config import FinetuneConfig
from ropose.finetune.mine import MinedFrame, MiningCounts, Referee, admit
from ropose.finetune.samples import write_mined
from ropose.finetune.train import finetune_detector
from ropose.io import atomic_write_json
from ropose.training import save_checkpoint

ROUNDS_FILE = "rounds.json"


@dataclass
class Round:
    """One background finetune: on how many samples, its exported weights, and its error if it failed."""

    samples: int
    model_file: Path
    error: str | None = None
    thread: threading.Thread | None = field(default=None, repr=False)


class OnlineFinetuner:
    """A `Sink`: ``write`` mines the frame, starts a round when ``every`` new samples wait and none runs,
    and swaps in a finished round's weights."""

    def __init__(self, detector: Detector, cfg: FinetuneConfig, every: int, work_dir: Path,
                 skeletons: dict[str, str], data_cfg: DetectDataConfig | None = None, robot_type: str = "robot",
                 background: bool = True, referee: Referee | None = None) -> None:
        if not isinstance(detector.model, torch.nn.Module) or not hasattr(detector.model, "head"):
            raise RoposeError("online finetuning needs the torch detector (runtime torch), not an exported one")
        if every < 1:
            raise RoposeError(f"online finetuning: every must be at least 1 sample, got {every}")
        self.detector, self.cfg, self.every, self.work_dir = detector, cfg, every, work_dir
        self.skeletons, self.robot_type, self.background = skeletons, robot_type, background
        self.referee = referee
        self.data_cfg = data_cfg or DetectDataConfig()
        # a thread shares the process's cores with inference: no DataLoader workers
        self.train_cfg = cfg.model_copy(update={"curve_epochs": cfg.train.epochs,
                                                "train": cfg.train.model_copy(update={"workers": 0})})
        self.pending: list[MinedFrame] = []  # mined since the last round began
        self.streak = 0  # admitted frames seen, for mining.every
        self.counts = MiningCounts()
        self.rounds: list[Round] = []
        self.swaps = 0
        self.running: Round | None = None
        self.interrupted = False

    # --- Sink --------------------------------------------------------------------------------------
    def write(self, result: FrameResult) -> None:
        self.counts.frames += 1
        self._mine(result)
        self.swap()
        if self.running is None and len(self.pending) >= self.every:
            self._start()

    def _mine(self, result: FrameResult) -> None:
        instances, reason = admit(result, self.cfg.mining,
                                  self.referee.mistaken(result) if self.referee is not None else None)
        if instances is None:
            self.counts.reasons[reason] += 1
            return
        self.streak += 1
        if (self.streak - 1) % self.cfg.mining.every:
            self.counts.reasons["every"] += 1
            return
        image = result.frame.image
        assert image is not None
        self.counts.admitted += 1
        self.pending.append(MinedFrame(result.frame.stream, result.frame.name, result.frame.index, image.copy(),
                                       instances))
        if len(self.pending) > self.every:  # a round still running: keep the newest
            self.pending.pop(0)
            self.counts.admitted -= 1
            self.counts.reasons["overflow"] += 1

    def interrupt(self) -> None:
        """The stream was stopped by the user: `close` leaves a running round unfinished instead of waiting a
        whole training for it (its thread is a daemon; what it wrote so far was written atomically)."""
        self.interrupted = True

    def close(self) -> None:
        """Wait for a running round (unless interrupted), swap it in (the stream has ended) and write what
        happened (rounds.json)."""
        running = self.running
        if running is not None and running.thread is not None and running.thread.is_alive():
            if self.interrupted:
                running.error = "abandoned: the stream was interrupted while this round trained"
                self.running = None
            else:
                running.thread.join()
        self.swap()
        atomic_write_json(self.work_dir / ROUNDS_FILE, self.summary())

    def summary(self) -> dict[str, Any]:
        return {"mining": self.counts.as_metrics(), "swaps": self.swaps,
                "rounds": [{"samples": r.samples, "model": r.model_file.name, "error": r.error} for r in self.rounds]}

    # --- rounds ------------------------------------------------------------------------------------
    def swap(self) -> bool:
        """Load a finished round's weights into the running detector; whether it did."""
        done = self.running
        if done is None or (done.thread is not None and done.thread.is_alive()):
            return False
        self.running = None
        if done.error is not None:
            return False
        state = torch.load(done.model_file, weights_only=True, map_location="cpu")["model"]
        self.detector.model.load_state_dict(state)
        self.swaps += 1
        return True

    def _start(self) -> None:
        k = len(self.rounds)
        folder = self.work_dir / f"round_{k}"
        parent = folder / "parent.pt"
        cfg = self.detector.cfg
        save_checkpoint(parent, self.detector.model, None, 0, KIND, cfg.model_dump())
        samples, self.pending = self.pending, []
        write_mined(samples, folder / "mined", self.robot_type, self.skeletons, self.cfg.mining.keypoint_score,
                    {"online_round": k}, f"online-{k}-{len(samples)}")
        rnd = Round(len(samples), self.work_dir / f"detector_{k}.pt")
        self.rounds.append(rnd)
        self.running = rnd
        if self.background:
            rnd.thread = threading.Thread(target=self._train, args=(rnd, folder, parent, cfg), daemon=True,
                                          name=f"finetune-{k}")
            rnd.thread.start()
        else:
            self._train(rnd, folder, parent, cfg)

    def _train(self, rnd: Round, folder: Path, parent: Path, cfg: DetectorConfig) -> None:
        try:
            data = DetectionDataset([open_split(folder / "mined")], self.data_cfg, cfg.input_size, True,
                                    self.train_cfg.train.seed)
            done = finetune_detector(parent, cfg, self.train_cfg, data, folder / "checkpoints", progress=False)
            export_detector(done.epochs[self.train_cfg.train.epochs - 1], rnd.model_file,
                            {c.value: t for c, t in cfg.min_scores().items()}, cfg)
        except Exception as exc:  # a failed round leaves the running detector as it was, and says why
            rnd.error = f"{type(exc).__name__}: {exc}"
