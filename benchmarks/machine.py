"""What a benchmark ran on, for its report header: speeds differ several-fold between CPUs with and
without native bf16 (AVX512-BF16 / AMX), so a figure without the CPU's name cannot be compared."""

from __future__ import annotations

import platform
from pathlib import Path

import torch


def cpu_name() -> str:
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def describe(device: torch.device) -> str:
    """e.g. 'cpu: Intel(R) Xeon(R) Processor @ 2.00GHz, 2 torch threads' or the CUDA device's name."""
    if device.type == "cuda":
        return f"cuda: {torch.cuda.get_device_name(device)}"
    return f"cpu: {cpu_name()}, {torch.get_num_threads()} torch threads"
