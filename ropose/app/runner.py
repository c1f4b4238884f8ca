"""The streaming loop: frames from a source through the application into the sinks, with a progress
bar in frames per second, every sink closed however the loop ends (the end of the stream, a broken
source, Ctrl-C), and a summary of what happened."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from tqdm import tqdm

from ropose.app.outputs import Sink
from ropose.app.source import Source, SourceError, SourceFrame
from ropose.app.stream import STAGES, StreamApp


@dataclass(frozen=True)
class RunSummary:
    """Frames processed, unreadable, detector runs, tracker restarts, why the loop stopped ("end",
    "interrupted" or an error's text) and the mean seconds per frame of each stage and in all."""

    frames: int
    failed: int
    detector_runs: int
    tracker_resets: int
    stopped: str
    seconds: dict[str, float]

    @property
    def fps(self) -> float:
        return 1.0 / self.seconds["total"] if self.seconds.get("total") else 0.0

    @property
    def ok(self) -> bool:
        return self.stopped == "end"


def run_stream(source: Source, app: StreamApp, sinks: Sequence[Sink], progress: bool = True,
               limit: int | None = None) -> RunSummary:
    """Process ``source`` (at most ``limit`` frames); errors other than the source's own and Ctrl-C
    propagate after the sinks are closed."""
    totals = dict.fromkeys((*STAGES, "read", "write", "total"), 0.0)
    bar = tqdm(total=limit if limit is not None else source.count, unit="frame", desc="ropose run",
               disable=not progress, dynamic_ncols=True)
    frames = iter(source)
    with contextlib.ExitStack() as closing:  # every sink closed (last opened first) even if one close fails
        for sink in sinks:
            closing.callback(sink.close)
        closing.callback(getattr(frames, "close", lambda: None))  # a camera released at once
        closing.callback(bar.close)
        done, stopped = _loop(app, frames, sinks, limit, bar, totals)
    means = {k: v / done for k, v in totals.items()} if done else dict.fromkeys(totals, 0.0)
    return RunSummary(done, app.counts["failed"], app.counts["detector_runs"], app.resets, stopped, means)


def _loop(app: StreamApp, frames: Iterator[SourceFrame], sinks: Sequence[Sink], limit: int | None, bar: tqdm,
          totals: dict[str, float]) -> tuple[int, str]:
    """Frames through the app into the sinks: how many, and why it stopped."""
    done, stopped = 0, "end"
    try:
        while limit is None or done < limit:
            t0 = time.perf_counter()
            frame = next(frames, None)
            if frame is None:
                break
            t1 = time.perf_counter()
            result = app.process(frame)
            t2 = time.perf_counter()
            for sink in sinks:
                sink.write(result)
            t3 = time.perf_counter()
            for stage, seconds in result.seconds.items():
                totals[stage] += seconds
            totals["read"] += t1 - t0
            totals["write"] += t3 - t2
            totals["total"] += t3 - t0
            done += 1
            bar.update(1)
    except KeyboardInterrupt:
        stopped = "interrupted"
    except SourceError as exc:  # a camera unplugged: what came before is kept
        stopped = str(exc)
    return done, stopped
