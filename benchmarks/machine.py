"""What a benchmark ran on, for its report header: speeds differ several-fold between CPUs with and
without native bf16 (AVX512-BF16 / AMX), so a figure without the CPU's name cannot be compared."""

from __future__ import annotations

import platform
from pathlib import Path

import torch

from ropose.runtime import bf16_supported


def cpu_name() -> str:
    """The CPU's model name with what tells its class apart (on cloud machines the name is often just 'AMD EPYC'
    or 'Intel(R) Xeon(R) Processor'): AMX, AVX512-BF16, AVX-512 or AVX2 only, and whether torch runs bf16."""
    cpuinfo = Path("/proc/cpuinfo")
    lines = cpuinfo.read_text().splitlines() if cpuinfo.is_file() else []
    names = [line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")]
    flags = next((set(line.split(":", 1)[1].split()) for line in lines if line.startswith("flags")), set())
    name = names[0] if names else platform.processor() or platform.machine()
    family, model = (next((line.split(":", 1)[1].strip() for line in lines if line.split(":")[0].strip() == key), None)
                     for key in ("cpu family", "model"))
    if family and model:  # one name covers generations (an 'AMD EPYC' of family 23 is Zen 2, of 25 Zen 3 or 4)
        name = f"{name} family {family} model {model}"
    isa = next((label for flag, label in (("amx_tile", "AMX"), ("avx512_bf16", "AVX512-BF16"),
                                          ("avx512f", "AVX-512 without bf16"), ("avx2", "AVX2 only"))
                if flag in flags), None)
    bf16 = "bf16" if bf16_supported(torch.device("cpu")) else "fp32 (no bf16)"
    return f"{name} ({isa}; torch {bf16})" if isa else f"{name} (torch {bf16})"


def describe(device: torch.device) -> str:
    """e.g. 'cpu: AMD EPYC (AVX512-BF16; torch bf16), 2 torch threads' or the CUDA device's name."""
    if device.type == "cuda":
        return f"cuda: {torch.cuda.get_device_name(device)}"
    return f"cpu: {cpu_name()}, {torch.get_num_threads()} torch threads"
