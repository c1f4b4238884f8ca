"""Plots of the tracking benchmark (thesis figs. 5.8-5.10), beside the pose and detector plots."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ropose.evaluate.plots import _save, plt


def similarity_histograms(series: dict[str, np.ndarray], threshold: float, path: Path, title: str) -> None:
    """Fig. 5.9: distributions of pose similarity, the matching threshold marked."""
    fig, ax = plt.subplots(figsize=(6, 4))
    bins = np.linspace(0, 1, 41)
    for name, values in series.items():
        v = values[np.isfinite(values)]
        if len(v):
            ax.hist(v, bins=bins, histtype="step", lw=1.8, density=True, label=f"{name} (n={len(v)})")
    ax.axvline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold}")
    ax.set(xlabel="pose similarity (eq. 4.9)", ylabel="density", title=title)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _save(fig, path)


def error_over_decay(decays: np.ndarray, series: dict[str, np.ndarray], chosen: float, path: Path, title: str) -> None:
    """Fig. 5.10: mean predicted-joint error over the history weight's k."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, values in series.items():
        ax.plot(decays, values, "o-", label=name)
    ax.axvline(chosen, color="k", ls="--", lw=1, label=f"chosen k = {chosen}")
    ax.set(xlabel="k of the history weights exp(-k h)", ylabel="mean joint error (px)", title=title)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, path)


def embedding(points: np.ndarray, groups: np.ndarray, path: Path, title: str) -> None:
    """Fig. 5.8: a 2-D embedding of descriptors, coloured by the stream they come from."""
    fig, ax = plt.subplots(figsize=(5.5, 5))
    for g in np.unique(groups):
        m = groups == g
        ax.scatter(points[m, 0], points[m, 1], s=4, alpha=0.6, label=str(g))
    ax.set(title=title, xticks=[], yticks=[])
    ax.legend(fontsize=6, markerscale=3, ncol=2)
    _save(fig, path)

