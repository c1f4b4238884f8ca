"""Keypoint metrics of the thesis (2.7, 5.1): PCK against a reference length, absolute pixel errors.

All functions take arrays over N instances and K joints: predictions and ground truth (N,K,2) in
image pixels, a validity mask (N,K) of the joints that count (labelled in the image), and the
reference length (N,) — for the robot the base segment J0-J1 in the ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

THRESHOLDS = (0.2, 0.5, 0.8)


@dataclass(frozen=True)
class KeypointErrors:
    """Per-joint pixel distances; NaN where a joint does not count."""

    distance: NDArray[np.float64]  # (N, K)
    ref_length: NDArray[np.float64]  # (N,)

    @classmethod
    def compute(cls, pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, ref_length: np.ndarray) -> KeypointErrors:
        if pred.shape != gt.shape or pred.shape[:2] != valid.shape or ref_length.shape != pred.shape[:1]:
            raise ValueError(f"shape mismatch: pred {pred.shape}, gt {gt.shape}, valid {valid.shape}, "
                             f"ref {ref_length.shape}")
        d = np.linalg.norm(pred.astype(np.float64) - gt, axis=-1)
        ok = valid.astype(bool) & np.isfinite(gt).all(axis=-1) & (ref_length[:, None] > 0)
        # a counted joint with no finite prediction (a miss, a NaN) sits at infinity: it counts, and it is wrong
        return cls(np.where(ok, np.where(np.isfinite(d), d, np.inf), np.nan), ref_length.astype(np.float64))

    def correct(self, alpha: float) -> NDArray[np.float64]:
        """1.0 where a joint lies within alpha x reference length, 0.0 where not, NaN where it does not count."""
        within = self.distance <= alpha * self.ref_length[:, None]
        return np.where(np.isnan(self.distance), np.nan, within.astype(np.float64))

    def pck(self, alpha: float) -> tuple[NDArray[np.float64], float]:
        """PCK per joint (K,) and combined over all counted joints."""
        c = self.correct(alpha)
        counted = np.isfinite(c)
        n = counted.sum(axis=0)
        # nanmean's own arithmetic (NaN as 0, summed, over the count), without its warning for a joint never counted
        per_joint = np.where(n > 0, np.where(counted, c, 0.0).sum(axis=0) / np.maximum(n, 1), np.nan)
        combined = float(np.nanmean(c)) if np.isfinite(c).any() else float("nan")
        return per_joint, combined

    def pck_curve(self, alphas: np.ndarray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """PCK over alpha: per joint (A,K) and combined (A,)."""
        rows = [self.pck(float(a)) for a in alphas]
        return np.stack([r[0] for r in rows]), np.array([r[1] for r in rows])

    def pixel_stats(self) -> dict[str, NDArray[np.float64]]:
        """Mean, median and variance of the absolute pixel error per joint (K,) and over all joints, of the
        joints predicted (a joint at infinity counts in PCK, not here)."""
        d = np.where(np.isinf(self.distance), np.nan, self.distance)
        with np.errstate(invalid="ignore"), np.testing.suppress_warnings() as sup:
            sup.filter(RuntimeWarning)
            return {
                "mean": np.nanmean(d, axis=0),
                "median": np.nanmedian(d, axis=0),
                "var": np.nanvar(d, axis=0),
                "all_mean": np.array(np.nanmean(d)),
                "all_median": np.array(np.nanmedian(d)),
            }

    def counted(self) -> int:
        return int((~np.isnan(self.distance)).sum())


def summary(errors: KeypointErrors, joint_names: tuple[str, ...], prefix: str = "") -> dict[str, float]:
    """Flat metrics for metrics.json and MLflow: pck_0.2 ... per joint and combined, pixel errors."""
    out: dict[str, float] = {}
    for alpha in THRESHOLDS:
        per_joint, combined = errors.pck(alpha)
        out[f"{prefix}pck_{alpha}"] = round(combined, 5)
        for name, value in zip(joint_names, per_joint, strict=True):
            out[f"{prefix}pck_{alpha}.{name}"] = round(float(value), 5)
    stats = errors.pixel_stats()
    out[f"{prefix}px_mean"] = round(float(stats["all_mean"]), 3)
    out[f"{prefix}px_median"] = round(float(stats["all_median"]), 3)
    for name, mean, med, var in zip(joint_names, stats["mean"], stats["median"], stats["var"], strict=True):
        out[f"{prefix}px_mean.{name}"] = round(float(mean), 3)
        out[f"{prefix}px_median.{name}"] = round(float(med), 3)
        out[f"{prefix}px_var.{name}"] = round(float(var), 3)
    out[f"{prefix}joints_counted"] = errors.counted()
    return out
