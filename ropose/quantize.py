"""The exported networks in int8: ONNX Runtime's static quantisation (QDQ, weights per output channel),
calibrated on the inputs the network really gets, recorded while it runs in fp32.

On a CPU without bf16 this is the fast path (reports/bench/app.md): ONNX Runtime runs the QDQ file's
convolutions on MLAS's int8 kernels, whichever runtime ran the network in fp32. The calibration is part of the
result, so the int8 file is named by the fp32 file it quantises and a digest of the recorded inputs: the same
frames give the same file, found in the cache the next time; other frames give another.
"""

from __future__ import annotations

import hashlib
import logging
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ropose.errors import RoposeError
from ropose.exported import ExportedNet, RecordingSession, mark_used, prune_cache, read_stamp, write_stamped

CALIBRATION_KEY = "ropose.calibration_sha256"
# the int8 check's limit: at least this x the network's int8 error on its own calibration inputs (measured, ci
# detector: up to 0.039 of the box on diverse val frames where it was calibrated, 0.047 on the val frames after;
# a dark start: 0.006 where calibrated, 0.039-0.067 after), on that many of them
OWN_RATIO, OWN_INPUTS = 2.0, 16


def calibration_digest(inputs: list[np.ndarray]) -> str:
    h = hashlib.sha256()
    for x in inputs:
        h.update(str(x.shape).encode())
        h.update(np.ascontiguousarray(x).tobytes())
    return h.hexdigest()


def int8_path(fp32: Path, inputs: list[np.ndarray]) -> Path:
    return fp32.with_name(f"{fp32.stem}-int8-{calibration_digest(inputs)[:16]}.onnx")


class _Reader:
    """onnxruntime's calibration data reader over the recorded inputs."""

    def __init__(self, inputs: list[np.ndarray]) -> None:
        self.inputs = iter(inputs)

    def get_next(self) -> dict[str, np.ndarray] | None:
        x = next(self.inputs, None)
        return None if x is None else {"x": x}


def quantize(fp32: Path, inputs: list[np.ndarray]) -> Path:
    """The int8 file of ``fp32`` calibrated on ``inputs`` (each an "x" feed): from the cache where it is there,
    else written now (atomically, stamped with the calibration's digest)."""
    import onnx
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    if not inputs:
        raise RoposeError(f"{fp32}: no inputs recorded to calibrate the int8 network on")
    if not all(np.isfinite(x).all() for x in inputs):
        raise RoposeError(f"{fp32}: a calibration input holds NaN or infinite values")
    target, digest = int8_path(fp32, inputs), calibration_digest(inputs)
    if target.is_file() and read_stamp(target, CALIBRATION_KEY) == digest:
        mark_used(target)
        return target
    with tempfile.TemporaryDirectory(dir=fp32.parent) as tmp:
        pre, out = Path(tmp) / "pre.onnx", Path(tmp) / "int8.onnx"
        # the graph optimised first: ONNX Runtime's int8 detector 118 -> 65 ms a frame; symbolic shapes skipped
        # (2.2 -> 0.8 s, the same speed after)
        with _quiet_onnxruntime():
            quant_pre_process(str(fp32), str(pre), skip_symbolic_shape=True)
            quantize_static(str(pre), str(out), _Reader(inputs), quant_format=QuantFormat.QDQ, per_channel=True,
                            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                            calibrate_method=CalibrationMethod.MinMax)
        write_stamped(onnx.load(str(out)), target, CALIBRATION_KEY, digest)
    prune_cache(target.parent)
    return target


class _DropOnnxRuntimeNotes(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR or "onnxruntime" not in record.pathname


@contextmanager
def _quiet_onnxruntime() -> Iterator[None]:
    """The quantiser logs a warning on the root logger for every 1-D constant it leaves per-tensor (GroupNorm's
    shapes: dozens a network); a run's output keeps its errors only."""
    root, note = logging.getLogger(), _DropOnnxRuntimeNotes()
    root.addFilter(note)
    try:
        yield
    finally:
        root.removeFilter(note)


class CheckedSession:
    """An int8 session that also runs fp32 on some of its inputs and compares the two by ``error`` (e.g.
    `ExportedNet.int8_error`): `drifted` once two checks in a row are over ``tolerance``. It checks often just
    after the calibration, where a stream that starts unlike it shows (the 1st, 2nd, 4th, 8th ... input), then
    on every ``every``-th. A calibration is of the inputs seen first; a stream that changes after them (a dark
    start, a light switched on) leaves int8's ranges behind, and its boxes and keypoints with them."""

    def __init__(self, int8: Any, fp32: Any, error: Callable[[list[Any], list[Any]], float], every: int,
                 tolerance: float) -> None:
        self.inner, self.fp32, self.error, self.every, self.tolerance = int8, fp32, error, every, tolerance
        self.calls, self.over = 0, 0
        self.errors: list[float] = []

    def _checks(self) -> bool:
        n = self.calls
        return n % self.every == 0 or (n < self.every and n & (n - 1) == 0)

    def run(self, names: list[str] | None, feeds: dict[str, Any]) -> list[Any]:
        out = self.inner.run(names, feeds)
        self.calls += 1
        if self._checks():  # in the same call: a network shared by threads is compared on what it ran
            error = self.error(out, self.fp32.run(names, feeds))
            self.errors.append(error)
            self.over = self.over + 1 if error > self.tolerance else 0
        return out

    @property
    def drifted(self) -> bool:
        return self.over >= 2


def own_error(int8: Any, fp32: Any, error: Callable[[list[Any], list[Any]], float],
              inputs: list[np.ndarray]) -> float:
    """The largest ``error`` of the int8 session against fp32 on (up to `OWN_INPUTS`, evenly spread of) the
    inputs it was calibrated on: what int8 costs this network where its ranges fit."""
    picked = [inputs[int(i)] for i in np.unique(np.linspace(0, len(inputs) - 1, min(OWN_INPUTS, len(inputs))))]
    return max(error(int8.run(None, {"x": x}), fp32.run(None, {"x": x})) for x in picked)


def to_int8(net: ExportedNet, check_every: int = 0, tolerance: float = 0.025) -> Path:
    """Quantise ``net`` on the inputs its `ExportedNet.record` kept and run the int8 file from now on; the file.
    ``check_every``: compared with fp32 at least every that many inputs (`CheckedSession`; 0: never), drifted
    where off by more than ``tolerance`` or by `OWN_RATIO` x its `own_error`, whichever is more (a network
    whose int8 already differs that much where it was calibrated is not drifting there)."""
    if not isinstance(net.session, RecordingSession):
        raise RoposeError(f"{net.path}: nothing recorded to calibrate the int8 network on")
    inputs = net.session.inputs
    path = quantize(net.fp32_path, inputs)

    def checked(int8: Any, fp32: Any) -> CheckedSession:
        own = own_error(int8, fp32, net.int8_error, inputs)
        return CheckedSession(int8, fp32, net.int8_error, check_every, max(tolerance, OWN_RATIO * own))

    net.run_int8(path, inputs, checked if check_every else None)
    return path
