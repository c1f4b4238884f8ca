"""Plots of the evaluation (matplotlib, headless): PCK curves, pixel-error violins, method comparison."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ropose.io import atomic_write_bytes


def _save(fig: plt.Figure, path: Path) -> None:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def pck_curves(alphas: np.ndarray, per_joint: np.ndarray, combined: np.ndarray, names: tuple[str, ...],
               path: Path, title: str, reference: str = "base segment J0-J1") -> None:
    fig, ax = plt.subplots(figsize=(6, 4))
    for k, name in enumerate(names):
        ax.plot(alphas, per_joint[:, k], lw=1, label=name)
    ax.plot(alphas, combined, "k-", lw=2.5, label="combined")
    ax.set(xlabel=f"alpha (x {reference})", ylabel="PCK", ylim=(0, 1.02), xlim=(alphas[0], alphas[-1]),
           title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    _save(fig, path)


def error_violins(distance: np.ndarray, names: tuple[str, ...], path: Path, title: str) -> None:
    """Absolute pixel error per joint; NaNs (joints that do not count) are left out."""
    data = [d[np.isfinite(d)] for d in distance.T]
    keep = [i for i, d in enumerate(data) if d.size]
    fig, ax = plt.subplots(figsize=(6, 4))
    if keep:
        ax.violinplot([data[i] for i in keep], positions=keep, showmedians=True)
        ax.set_yscale("symlog", linthresh=10)
    ax.set_xticks(range(len(names)), names)
    ax.set(ylabel="pixel error", title=title)
    ax.grid(alpha=0.3, axis="y")
    _save(fig, path)


def method_bars(table: dict[str, dict[str, float]], keys: tuple[str, ...], path: Path, title: str) -> None:
    """Grouped bars: one group per method (rows of ``table``), one bar per metric key."""
    methods = list(table)
    x = np.arange(len(methods))
    width = 0.8 / len(keys)
    fig, ax = plt.subplots(figsize=(max(6, len(methods) * 0.9), 4))
    for i, key in enumerate(keys):
        ax.bar(x + i * width, [table[m][key] for m in methods], width, label=key)
    ax.set_xticks(x + width * (len(keys) - 1) / 2, methods, rotation=30, ha="right", fontsize=8)
    ax.set(ylim=(0, 1.02), title=title)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    _save(fig, path)


def pr_curves(curves: dict[str, tuple[np.ndarray, np.ndarray, float]], path: Path, title: str) -> None:
    """Precision over recall per class: ``curves[name] = (precision, recall, ap)``."""
    fig, ax = plt.subplots(figsize=(5, 4))
    for name, (precision, recall, ap) in curves.items():
        ax.plot(np.concatenate([[0.0], recall]), np.concatenate([[1.0], precision]), lw=1.5,
                label=f"{name} (AP {ap:.3f})")
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1.02), ylim=(0, 1.02), title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    _save(fig, path)


def over_iou(iou: np.ndarray, series: dict[str, np.ndarray], path: Path, title: str) -> None:
    """Precision / recall / F1 over the IoU threshold (the thesis's detector figures)."""
    fig, ax = plt.subplots(figsize=(5, 4))
    for name, values in series.items():
        ax.plot(iou, values, lw=1.5, label=name)
    ax.set(xlabel="IoU threshold", ylim=(0, 1.02), xlim=(iou[0], iou[-1]), title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    _save(fig, path)
