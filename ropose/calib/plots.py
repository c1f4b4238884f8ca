"""Plots of the calibration benchmark."""

from __future__ import annotations

from pathlib import Path

import cv2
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


def draw_corners(rgb: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """A copy with the tag's outline (green) and first corner (red) where it was found."""
    out = rgb.copy()
    if np.isfinite(corners).all():
        cv2.polylines(out, [np.round(corners[:, :2]).astype(np.int32)], True, (0, 255, 0), 1, cv2.LINE_AA)
        cv2.circle(out, tuple(np.round(corners[0, :2]).astype(int).tolist()), 3, (255, 0, 0), -1)
    return out
