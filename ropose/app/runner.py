"""The streaming loop: frames from a source through the application into the sinks, with a progress
bar in frames per second, every sink closed however the loop ends (the end of the stream, a broken
source, Ctrl-C), and a summary of what happened."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

from tqdm import tqdm

from ropose.app.outputs import Sink
from ropose.app.source import Source, SourceError, SourceFrame
from ropose.app.stream import STAGES, StreamApp


@dataclass(frozen=True)
class RunSummary:
    """Frames processed, unreadable, detector runs, tracker restarts, why the loop stopped ("end",
    "interrupted" or an error's text) and the mean seconds per frame of each stage and in all; and the same
    means over the frames after the ``warmup`` ones (the first, which exports and chooses kernels, and those
    the int8 networks calibrate on): ``steady``, empty where no frame came after them."""

    frames: int
    failed: int
    detector_runs: int
    tracker_resets: int
    stopped: str
    seconds: dict[str, float]
    warmup: int = 0
    steady: dict[str, float] = field(default_factory=dict)

    @property
    def fps(self) -> float:
        return 1.0 / self.seconds["total"] if self.seconds.get("total") else 0.0

    @property
    def steady_fps(self) -> float:
        return 1.0 / self.steady["total"] if self.steady.get("total") else 0.0

    @property
    def ok(self) -> bool:
        return self.stopped == "end"


def run_stream(source: Source, app: StreamApp, sinks: Sequence[Sink], progress: bool = True,
               limit: int | None = None) -> RunSummary:
    """Process ``source`` (at most ``limit`` frames); errors other than the source's own and Ctrl-C
    propagate after the sinks are closed."""
    totals = dict.fromkeys((*STAGES, "read", "write", "total"), 0.0)
    steady = dict.fromkeys(totals, 0.0)
    bar = tqdm(total=limit if limit is not None else source.count, unit="frame", desc="ropose run",
               disable=not progress, dynamic_ncols=True)
    frames = iter(source)
    with contextlib.ExitStack() as closing:  # every sink closed (last opened first) even if one close fails
        for sink in sinks:
            closing.callback(sink.close)
        closing.callback(getattr(frames, "close", lambda: None))  # a camera released at once
        closing.callback(bar.close)
        done, warmup, stopped = _loop(app, frames, sinks, limit, bar, totals, steady)
        if stopped == "interrupted":  # Ctrl-C: a sink with work in the background drops it instead of waiting
            for sink in sinks:
                getattr(sink, "interrupt", lambda: None)()
    means = {k: v / done for k, v in totals.items()} if done else dict.fromkeys(totals, 0.0)
    after = {k: v / (done - warmup) for k, v in steady.items()} if done > warmup else {}
    return RunSummary(done, app.counts["failed"], app.counts["detector_runs"], app.resets, stopped, means, warmup,
                      after)


def _loop(app: StreamApp, frames: Iterator[SourceFrame], sinks: Sequence[Sink], limit: int | None, bar: tqdm,
          totals: dict[str, float], steady: dict[str, float]) -> tuple[int, int, str]:
    """Frames through the app into the sinks: how many, how many of them warmed the app up, and why it
    stopped. ``totals`` sums every frame's seconds, ``steady`` those after the warm-up. With the app's
    pipeline, the next frame is read before this one is processed (the detector runs on it meanwhile); what that
    read raises is raised after this frame is written, as it would have been on the next read."""
    done, warmup, stopped = 0, 0, "end"
    upcoming: SourceFrame | None = None
    broken: BaseException | None = None  # what reading ahead raised: raised once the frame in hand is written
    try:
        while (limit is None or done < limit) and broken is None:
            t0 = time.perf_counter()
            frame, upcoming = upcoming if upcoming is not None else next(frames, None), None
            if frame is None:
                break
            if app.cfg.pipeline and (limit is None or done + 1 < limit):
                try:
                    upcoming = next(frames, None)
                except (Exception, KeyboardInterrupt) as exc:  # Ctrl-C too: the frame in hand is written first
                    broken = exc
            warming = app.warming
            t1 = time.perf_counter()
            result = app.process(frame, upcoming)
            t2 = time.perf_counter()
            for sink in sinks:
                sink.write(result)
            t3 = time.perf_counter()
            spent = {**result.seconds, "read": t1 - t0, "write": t3 - t2, "total": t3 - t0}
            for sums in (totals,) if warming else (totals, steady):
                for stage, seconds in spent.items():
                    sums[stage] += seconds
            done, warmup = done + 1, warmup + warming
            bar.update(1)
        if broken is not None:
            raise broken
    except KeyboardInterrupt:
        stopped = "interrupted"
    except SourceError as exc:  # a camera unplugged: what came before is kept
        stopped = str(exc)
    finally:
        app.close()
    return done, warmup, stopped
