"""Plots of the calibration benchmark."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ropose.evaluate.plots import _save, plt


def error_over_frames(frames: np.ndarray, series: dict[str, np.ndarray], path: Path, title: str) -> None:
    """Calibration error over the number of frames used, one line per 2D source (log-log)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, values in series.items():
        ax.plot(frames[: len(values)], values, "o-", label=name)
    ax.set(xlabel="frames used", title=title, xscale="log", yscale="log")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    _save(fig, path)
