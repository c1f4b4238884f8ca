"""What every training loop shares: the device, bf16 autocast, DDP set-up, atomic checkpoint files
and the error that stops a diverged run."""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from pydantic import BaseModel
from torch import nn

from ropose.errors import RoposeError
from ropose.io import atomic_write_bytes
from ropose.training_config import ThreadCount


class TrainingDiverged(RoposeError):
    """The loss became NaN or infinite; the last good checkpoint is kept."""


def resolve_device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise RoposeError("device is 'cuda' but no CUDA device is available")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


EXPORTED_RUNTIMES = ("onnx", "openvino")  # the networks exported to ONNX (ropose/exported.py)


def resolve_runtime(runtime: str, device: str) -> str:
    """"auto": torch where the device is CUDA, else OpenVINO (the fastest CPU path measured, reports/bench/app.md),
    else ONNX Runtime, else torch, by what is installed; any other name is itself."""
    if runtime != "auto":
        return runtime
    if resolve_device(device).type == "cuda":
        return "torch"
    import importlib.util

    return next((name for name, module in (("openvino", "openvino"), ("onnx", "onnxruntime"))
                 if importlib.util.find_spec(module) is not None), "torch")


ISA_CAP_ENV = "ONEDNN_MAX_CPU_ISA"  # oneDNN's instruction-set cap (torch's and OpenVINO's copies both read it)
# the caps below AVX512_CORE_BF16: under them its bf16 is emulated
_ISA_WITHOUT_BF16 = frozenset({"SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX2_VNNI_2", "AVX512_CORE", "AVX512_CORE_VNNI"})


def bf16_supported(device: torch.device) -> bool:
    """Native bf16 arithmetic: on a CPU, AVX512-BF16 or AMX, unless ONEDNN_MAX_CPU_ISA caps oneDNN below them
    (how a faster CPU stands in for an AVX2-only one)."""
    if device.type == "cuda":
        return torch.cuda.is_bf16_supported()
    if os.environ.get(ISA_CAP_ENV, "ALL").upper() in _ISA_WITHOUT_BF16:
        return False
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def autocast(device: torch.device, enabled: bool) -> torch.autocast:
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=enabled and bf16_supported(device))


def check_finite(loss: torch.Tensor, epoch: int, step: int, last: Path) -> None:
    """Stop on a NaN or infinite loss, naming the checkpoint that is kept. Under DDP every process stops
    together (the flag is reduced first: one that raised alone would leave the others in the gradient sync)."""
    finite = bool(torch.isfinite(loss.detach()))
    if dist.is_available() and dist.is_initialized():  # one process: no tensor, no collective in the hot loop
        bad = torch.tensor([0.0 if finite else 1.0], device=loss.device)
        dist.all_reduce(bad, op=dist.ReduceOp.MAX)
        finite = bad.item() == 0
    if not finite:
        kept = f"the last good checkpoint is {last}" if last.is_file() else "no checkpoint was written yet"
        raise TrainingDiverged(f"training loss became {loss.item()} at epoch {epoch} step {step}; "
                               f"stopped, {kept} (lower the learning rate?)")


def unwrap(model: nn.Module) -> nn.Module:
    return model.module if isinstance(model, nn.parallel.DistributedDataParallel) else model


def init_distributed(device: torch.device) -> tuple[int, int]:
    """(rank, world size); joins the process group when started by torchrun with WORLD_SIZE > 1."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1 and device.type == "cuda":
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))  # one GPU per process, not all on cuda:0
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return (dist.get_rank(), dist.get_world_size()) if dist.is_initialized() else (0, 1)


def save_state(path: Path, state: dict[str, Any]) -> None:
    """Atomic (a temporary file renamed over the old one) and byte-for-byte reproducible: saved through
    a buffer, because torch.save names the archive inside after the file it writes to, and DVC hashes bytes."""
    buffer = io.BytesIO()
    torch.save(state, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def check_config(path: Path, found: BaseModel, expected: BaseModel, keys: tuple[str, ...]) -> None:
    """Refuse a checkpoint whose configuration differs from the expected one in ``keys`` (its architecture)."""
    for key in keys:
        if getattr(found, key) != getattr(expected, key):
            raise RoposeError(f"{path}: checkpoint has {key}={getattr(found, key)!r}, "
                              f"the configuration asks for {getattr(expected, key)!r}")


def load_state(path: Path, required: tuple[str, ...], what: str) -> dict[str, Any]:
    """A checkpoint loaded with weights_only=True (no pickled code runs); it must hold ``required``."""
    if not path.is_file():
        raise RoposeError(f"checkpoint not found: {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise RoposeError(f"{path}: not a loadable checkpoint ({exc})") from None
    if not isinstance(state, dict) or any(k not in state for k in required):
        raise RoposeError(f"{path}: not a ropose {what} checkpoint (needs {', '.join(required)})")
    if SCALES in state:  # a compact (shipped) checkpoint: its weights back to float32
        scales = state.pop(SCALES)
        state["model"] = dequantize(state["model"], scales)
    return state


SCALES = "int8_scales"  # a compact checkpoint's per-output-channel scales of its int8 weights


def quantize(weights: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """A state dict made compact: convolution and linear weights (2+ dims) to int8 with one symmetric float16
    scale per output channel, every other floating-point tensor to float16; (weights, scales)."""
    out, scales = {}, {}
    for name, w in weights.items():
        if not w.is_floating_point():
            out[name] = w
        elif w.dim() >= 2:
            top = w.detach().abs().flatten(1).amax(dim=1).float()
            scale = torch.where(top > 0, top / 127.0, torch.ones_like(top)).half()
            shape = (-1,) + (1,) * (w.dim() - 1)
            out[name] = torch.round(w.float() / scale.float().view(shape)).clamp_(-127, 127).to(torch.int8)
            scales[name] = scale
        else:
            out[name] = w.half()
    return out, scales


def dequantize(weights: dict[str, torch.Tensor], scales: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """`quantize`'s state dict back to float32 (a loader's `load_state_dict` takes it as any other)."""
    out = {}
    for name, w in weights.items():
        if name in scales:
            out[name] = w.float() * scales[name].float().view((-1,) + (1,) * (w.dim() - 1))
        else:
            out[name] = w.float() if w.is_floating_point() else w
    return out


_TORCH_DEFAULT_THREADS = torch.get_num_threads()  # torch's own choice: one per physical core, before any change


def auto_threads() -> int:
    """torch's own count, but no more than the CPUs this process may run on (its affinity, which containers
    and taskset narrow)."""
    allowed = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(allowed, _TORCH_DEFAULT_THREADS))


def configure_threads(threads: ThreadCount | None) -> int:
    """Set torch's intra-op threads ("auto": `auto_threads`; None: leave torch's own) and return them. A fixed
    count, not one read off the load: the count changes float sums, so it must not change between runs.
    Two jobs on shared cores each get theirs with `taskset` (reports/bench/threads.md: two 2-thread
    trainings on 2 cores run at 0.29 of one alone, two 1-thread ones at 0.62 each)."""
    if threads is not None:
        torch.set_num_threads(auto_threads() if threads == "auto" else threads)
    return torch.get_num_threads()
