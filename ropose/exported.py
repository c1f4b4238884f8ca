"""The networks exported to ONNX and run on ONNX Runtime (fp32: the path for CPUs without bf16) or on OpenVINO's
CPU plugin (fp32, or bf16 on its AMX kernels where the CPU has them).

`torch.onnx.export` (the TorchScript exporter: the dynamo one needs onnxscript, and these are plain
convolutional networks) writes each network's dense part to the user's cache (`export_path`), named and
stamped with `export_key`: a hash of the weights exported (not of the file they were read from, which a
`dvc repro` may replace in between), the layers, the exporter's versions and the code, so a retrained model or
an upgrade is exported again, never run stale; never beside
the checkpoint, whose folder is a DVC out (a new file there would make `dvc repro` retrain it) or read-only.
Everything around the dense part stays the same torch code: the pose network's crops, flips and
decoding, the detector's resizing, anchors, box decoding and NMS (torchvision's FCOS takes an
ONNX-backed backbone and head in place of its own), so the two runtimes can differ only in the
networks' arithmetic, which the tests bound.
"""

from __future__ import annotations

import hashlib
import io
import os
import time
import warnings
from collections import OrderedDict
from collections.abc import Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from ropose.errors import RoposeError
from ropose.fingerprint import closure_hash
from ropose.io import atomic_write_bytes
from ropose.runtime import ISA_CAP_ENV, auto_threads

OPSET = 17
CACHE_DAYS = 30.0  # a cached export or int8 file unused this long is removed when another is written
PEAK_MIN = 0.1  # int8 check: a heatmap whose fp32 maximum is below this has no peak to compare
PEAK_TIE = 0.9  # int8 check: measured, a tie's other mode reads 0.96-1.0 of the peak, a drifted peak 0.10-0.73
BOX_MIN, TOP_ANCHORS = 0.1, 20  # int8 check: the detector's anchors compared (fp32's score, else its best)
SOURCE_KEY = "ropose.source_sha256"
CACHE_ENV = "ROPOSE_CACHE_DIR"


def cache_root() -> Path:
    """$ROPOSE_CACHE_DIR, else $XDG_CACHE_HOME/ropose, else ~/.cache/ropose."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "ropose"


def export_path(source: Path, key: str) -> Path:
    """Where the export of ``source``'s network with `export_key` ``key`` lives (e.g. model-3f2a....onnx)."""
    return cache_root() / "exported" / f"{source.stem}-{key}.onnx"


def export_key(module: nn.Module, any_size: bool = False) -> str:
    """What an export is made of, hashed: the weights in ``module`` now, its layers, torch, torchvision and the
    opset, and the code of this module and of the ropose modules that define its layers."""
    digest = hashlib.sha256()
    for name, tensor in module.state_dict().items():
        t = tensor.detach().cpu().contiguous().reshape(-1)
        digest.update(f"{name}:{t.dtype}:{tuple(tensor.shape)}".encode())
        digest.update(t.view(torch.uint8).numpy().tobytes())
    code = sorted({type(m).__module__ for m in module.modules() if type(m).__module__.startswith("ropose.")})
    versions = [torch.__version__, _torchvision_version(), str(OPSET), str(any_size), repr(module)]
    for part in (*versions, *(closure_hash(c) for c in (__name__, *code))):
        digest.update(part.encode())
    return digest.hexdigest()[:16]


def _torchvision_version() -> str:
    import torchvision

    return str(torchvision.__version__)


def session(path: Path, runtime: str = "onnx", bf16: bool = False) -> Any:
    """A CPU session on the exported file with ``run(None, {"x": array})``, using as many threads as torch does
    (torch and it take turns; the app's pipeline, whose two workers run at once, halves the count before its
    sessions are made): ONNX Runtime's, or with ``runtime`` "openvino" OpenVINO's."""
    if runtime == "openvino":
        return OpenVinoSession(path, bf16)
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = torch.get_num_threads()
    options.inter_op_num_threads = 1
    # no busy-waiting after each run: its spinning threads would take the cores from torch's next op
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


class OpenVinoSession:
    """OpenVINO's CPU plugin compiled from the ONNX file, called like an ONNX Runtime session; ``bf16``: its
    inference precision hint (bf16 needs a CPU with AVX512-BF16 or AMX, else OpenVINO keeps fp32)."""

    def __init__(self, path: Path, bf16: bool) -> None:
        import openvino as ov

        threads = torch.get_num_threads()
        # pinned only when it takes all the threads: the pipeline's two half-thread sessions, pinned, shared a core
        config = {"INFERENCE_NUM_THREADS": threads, "PERFORMANCE_HINT": "LATENCY",
                  "INFERENCE_PRECISION_HINT": "bf16" if bf16 else "f32",
                  "ENABLE_CPU_PINNING": threads >= auto_threads()}
        with _without_isa_cap():
            self.compiled = ov.Core().compile_model(str(path), "CPU", config)
            self.request = self.compiled.create_infer_request()

    def run(self, names: list[str] | None, feeds: dict[str, Any]) -> list[Any]:
        result = self.request.infer(feeds)  # copies out of the request's buffers
        return [result[output] for output in self.compiled.outputs]


@contextmanager
def _without_isa_cap() -> Iterator[None]:
    """OpenVINO's plugin without ONEDNN_MAX_CPU_ISA, which its bundled oneDNN reads too: under a cap below the
    CPU's own (how the benchmarks stand in for an AVX2-only CPU) its detector network segfaults, as
    openvinotoolkit/openvino#35445 reports for SSE4.1; torch's oneDNN keeps the cap."""
    cap = os.environ.pop(ISA_CAP_ENV, None)
    try:
        yield
    finally:
        if cap is not None:
            os.environ[ISA_CAP_ENV] = cap


def read_stamp(path: Path, key: str) -> str | None:
    """The value ropose stamped into the ONNX file's metadata under ``key``; None for a truncated or foreign
    file (made again, not run)."""
    import onnx

    try:
        meta = onnx.load(str(path), load_external_data=False).metadata_props
    except Exception:
        return None
    return next((p.value for p in meta if p.key == key), None)


def write_stamped(model: Any, target: Path, key: str, value: str) -> None:
    """Write the ONNX ``model`` to ``target`` atomically, stamped with ``value`` under ``key``."""
    entry = model.metadata_props.add()
    entry.key, entry.value = key, value
    atomic_write_bytes(target, model.SerializeToString())


def export(module: nn.Module, example: torch.Tensor, target: Path, key: str, outputs: list[str],
           any_size: bool = False) -> None:
    """Export ``module`` to ``target`` atomically, stamped with its `export_key` ``key``; the batch axis is
    dynamic and, with ``any_size``, the input's height and width (and the outputs' other axes) too."""
    import onnx

    buffer = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        # the TorchScript exporter's deprecation notice, and its tracer's note on GroupNorm's constant check
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        torch.onnx.export(module.eval().float(), (example,), buffer, input_names=["x"], output_names=outputs,
                          opset_version=OPSET, dynamic_axes=_axes(outputs, any_size), dynamo=False)
    write_stamped(onnx.load_from_string(buffer.getvalue()), target, SOURCE_KEY, key)


def _axes(outputs: list[str], any_size: bool) -> dict[str, dict[int, str]]:
    if not any_size:
        return {"x": {0: "batch"}, **{o: {0: "batch"} for o in outputs}}
    return {"x": {0: "batch", 2: "height", 3: "width"}, **{o: {0: "batch", 1: f"{o}_n"} for o in outputs[:3]},
            **{o: {} for o in outputs[3:]}}


def ensure_exported(module: nn.Module, example: torch.Tensor, source: Path, outputs: list[str],
                    any_size: bool = False) -> Path:
    """``module``'s ONNX file in the cache (named after its checkpoint ``source``), exported now unless one of
    these very weights, layers, versions and code is there (a broken one is replaced)."""
    key = export_key(module, any_size)
    target = export_path(source, key)
    if target.is_file() and read_stamp(target, SOURCE_KEY) == key:
        mark_used(target)
        return target
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        export(module, example, target, key, outputs, any_size)
    except OSError as exc:
        raise RoposeError(f"{target}: cannot write the ONNX export here ({exc}; set {CACHE_ENV} to a "
                          f"writable folder)") from exc
    prune_cache(target.parent)
    return target


def mark_used(path: Path) -> None:
    """Record that ``path`` (a cached file) was used now: its access time (its modification time, which says
    when it was written, stays)."""
    with suppress(OSError):  # a read-only cache: still used, only not pruned by its use
        os.utime(path, ns=(time.time_ns(), path.stat().st_mtime_ns))


def prune_cache(folder: Path, days: float = CACHE_DAYS) -> list[Path]:
    """Remove the ONNX files in ``folder`` neither written nor used (`mark_used`) for ``days``: every retrained
    model, upgrade and int8 calibration leaves a file behind. A process still running one read it when its
    session was made. Returns the files removed."""
    cutoff, removed = time.time() - days * 86400, []
    for path in folder.glob("*.onnx"):
        try:
            st = path.stat()
            if max(st.st_atime, st.st_mtime) < cutoff:
                path.unlink()
                removed.append(path)
        except OSError:  # gone already (another process pruned it), or not ours to remove
            continue
    return removed


class RecordingSession:
    """A session that keeps a copy of its inputs until it holds ``limit`` (those given first included)."""

    def __init__(self, inner: Any, limit: int, inputs: list[np.ndarray] | None = None) -> None:
        self.inner, self.limit, self.inputs = inner, limit, list(inputs or [])
        self.given = len(self.inputs)

    @property
    def full(self) -> bool:
        return len(self.inputs) >= self.limit

    @property
    def recorded(self) -> int:
        """Inputs this session recorded itself."""
        return len(self.inputs) - self.given

    def run(self, names: list[str] | None, feeds: dict[str, Any]) -> list[Any]:
        if not self.full:
            self.inputs.append(np.array(feeds["x"], dtype=np.float32, copy=True))
        return self.inner.run(names, feeds)


class ExportedNet(nn.Module):
    """An exported network's session, which can record its inputs and then run the int8 file calibrated on them
    (`ropose.quantize.to_int8`), and go back to its fp32 file."""

    def __init__(self, path: Path, runtime: str, bf16: bool) -> None:
        super().__init__()
        self.path, self.fp32_path, self.int8 = path, path, False
        self.fp32: Any = session(path, runtime, bf16)
        self.session: Any = self.fp32
        self.calibration: list[np.ndarray] = []  # the inputs the int8 file now running was calibrated on

    def record(self, limit: int) -> None:
        """Run fp32 and keep the next ``limit`` inputs, after those the int8 file was calibrated on (none the
        first time): a recalibration covers the stream so far and what it became."""
        self.path, self.int8 = self.fp32_path, False
        self.session = RecordingSession(self.fp32, len(self.calibration) + limit, self.calibration)

    def run_int8(self, path: Path, inputs: list[np.ndarray], session_of: Any = None) -> None:
        """Run the int8 file ``path``, calibrated on ``inputs``, from now on; ``session_of``: what wraps its
        session (the int8 check), given it and the fp32 session."""
        # ONNX Runtime whatever ran fp32: OpenVINO on the QDQ file made later torch work segfault (docs/app.md)
        int8 = session(path, "onnx", False)
        self.path, self.int8, self.calibration = path, True, list(inputs)
        self.session = int8 if session_of is None else session_of(int8, self.fp32)

    def run_fp32(self) -> None:
        """Run the fp32 file from now on."""
        self.path, self.session, self.int8 = self.fp32_path, self.fp32, False

    def int8_error(self, int8: list[np.ndarray], fp32: list[np.ndarray]) -> float:
        """How far the int8 outputs of one input are from fp32's, as a fraction of the box the network sees."""
        raise NotImplementedError


class OnnxNet(ExportedNet):
    """A single-input, single-output exported network, called like the torch module it replaces: the pose
    network, whose output is its maps, the first ``joints`` of them the joints' heatmaps."""

    def __init__(self, path: Path, runtime: str = "onnx", bf16: bool = False, joints: int | None = None) -> None:
        super().__init__(path, runtime, bf16)
        self.joints = joints

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.session.run(None, {"x": x.float().contiguous().numpy()})[0]
        return torch.from_numpy(out)

    def int8_error(self, int8: list[np.ndarray], fp32: list[np.ndarray]) -> float:
        return peak_shift(int8[0], fp32[0], self.joints)


def onnx_pose_model(model: nn.Module, input_size: tuple[int, int], source: Path, runtime: str = "onnx",
                    bf16: bool = False, joints: int | None = None) -> OnnxNet:
    """``joints``: how many of the maps are the joints' heatmaps (the first; the rest: background, facing)."""
    return OnnxNet(ensure_exported(model, torch.zeros(1, 3, *input_size), source, ["maps"]), runtime, bf16, joints)


class _Dense(nn.Module):
    """A torchvision FCOS's backbone and head as one network: head outputs plus each level's map size."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.backbone, self.head = model.backbone, model.head

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        features = list(self.backbone(x).values())
        out = self.head(features)
        sizes = [torch._shape_as_tensor(f)[2:] for f in features]
        return out["cls_logits"], out["bbox_regression"], out["bbox_ctrness"], *sizes


class _OnnxBackbone(ExportedNet):
    """Runs the dense network and hands FCOS stand-ins of its feature maps (only their sizes are read:
    the anchors), keeping the head outputs for `_StashedHead`."""

    def __init__(self, path: Path, out_channels: int, runtime: str = "onnx", bf16: bool = False) -> None:
        super().__init__(path, runtime, bf16)
        self.out_channels, self.stash = out_channels, {}

    def forward(self, x: torch.Tensor) -> OrderedDict[str, torch.Tensor]:
        cls, reg, ctr, *sizes = self.session.run(None, {"x": x.float().contiguous().numpy()})
        self.stash = {"cls_logits": torch.from_numpy(cls), "bbox_regression": torch.from_numpy(reg),
                      "bbox_ctrness": torch.from_numpy(ctr)}
        shell = x.new_zeros(())
        return OrderedDict((str(i), shell.expand(x.shape[0], 1, int(h), int(w))) for i, (h, w) in enumerate(sizes))

    def int8_error(self, int8: list[np.ndarray], fp32: list[np.ndarray]) -> float:
        return box_shift(int8, fp32)


class _StashedHead(nn.Module):
    def __init__(self, backbone: _OnnxBackbone) -> None:
        super().__init__()
        self.backbone = [backbone]  # a list: not a submodule twice

    def forward(self, features: list[torch.Tensor]) -> dict[str, torch.Tensor]:
        return self.backbone[0].stash


def onnx_detector(model: nn.Module, input_size: tuple[int, int], source: Path, runtime: str = "onnx",
                  bf16: bool = False) -> nn.Module:
    """``model`` (a torchvision FCOS) with its backbone and head running on ONNX Runtime (or OpenVINO)."""
    from torchvision.models.detection import FCOS

    if not isinstance(model, FCOS):
        raise RoposeError(f"{source}: the ONNX runtime runs FCOS detectors, not {type(model).__name__}")
    names = [f"level{i}" for i in range(len(model.anchor_generator.sizes))]
    path = ensure_exported(_Dense(model), torch.zeros(1, 3, *input_size), source,
                           ["cls_logits", "bbox_regression", "bbox_ctrness", *names], any_size=True)
    backbone = _OnnxBackbone(path, model.backbone.out_channels, runtime, bf16)
    model.backbone, model.head = backbone, _StashedHead(backbone)
    return model


def peak_shift(maps: np.ndarray, reference: np.ndarray, joints: int | None = None) -> float:
    """How far ``maps`` move the peaks of ``reference`` (both (N, C, H, W); the first ``joints`` channels are
    heatmaps): the median over the heatmaps with a peak (a maximum of at least `PEAK_MIN`) of the distance
    between the two maxima, as a fraction of the map's diagonal, which is about the box's (the crop is the box).
    Where ``reference`` is as high at ``maps``' maximum as `PEAK_TIE` x its own, the two chose between modes of
    one height (a symmetric part: int8's rounding flips such ties on any calibration), which counts as 0."""
    a, b = maps[:, :joints], reference[:, :joints]
    n, c, h, w = b.shape
    a, b = a.reshape(n, c, -1), b.reshape(n, c, -1)
    top = b.max(axis=-1)
    peaked = top >= PEAK_MIN
    if not peaked.any():
        return 0.0
    ia, ib = a.argmax(axis=-1), b.argmax(axis=-1)
    tie = np.take_along_axis(b, ia[..., None], axis=-1)[..., 0] >= PEAK_TIE * top
    shift = np.where(tie, 0.0, np.hypot(ia // w - ib // w, ia % w - ib % w))[peaked]
    return float(np.median(shift)) / float(np.hypot(h, w))


def box_shift(head: list[np.ndarray], reference: list[np.ndarray]) -> float:
    """How far ``head`` (an FCOS head's class logits, box regression, centredness) moves the boxes of
    ``reference``: the median over the anchors ``reference`` scores at least `BOX_MIN` (else its `TOP_ANCHORS`
    best) of the change of the four edges over their sum (FCOS regresses them in anchor sizes): a fraction of
    the box."""
    cls, ctr = (torch.sigmoid(torch.from_numpy(np.asarray(x))).numpy() for x in (reference[0], reference[2]))
    score = np.sqrt(cls.max(axis=-1) * ctr[..., 0])
    kept = score >= BOX_MIN
    if not kept.any():
        k = min(TOP_ANCHORS, score.size)
        kept = score >= np.partition(score, score.size - k, axis=None)[score.size - k]
    edges = np.abs(head[1] - reference[1]).sum(axis=-1) / np.maximum(np.abs(reference[1]).sum(axis=-1), 1e-6)
    return float(np.median(edges[kept]))


def exported_nets(module: nn.Module) -> list[ExportedNet]:
    """The exported networks inside ``module`` (an `OnnxNet` itself, or a detector with an exported backbone)."""
    return [m for m in module.modules() if isinstance(m, ExportedNet)]
