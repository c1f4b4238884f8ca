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
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ropose.errors import RoposeError
from ropose.exported import ExportedNet, RecordingSession, read_stamp, write_stamped

CALIBRATION_KEY = "ropose.calibration_sha256"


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


def to_int8(net: ExportedNet) -> Path:
    """Quantise ``net`` on the inputs its `ExportedNet.record` kept and run the int8 file from now on; the file."""
    if not isinstance(net.session, RecordingSession):
        raise RoposeError(f"{net.path}: nothing recorded to calibrate the int8 network on")
    path = quantize(net.path, net.session.inputs)
    net.run_int8(path)
    return path
