"""What the finetune shows: its curve (box metrics over epochs; matplotlib, headless) and the mined frames."""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ropose.app.outputs import draw_instances
from ropose.draw import contact_sheet
from ropose.finetune.mine import MinedFrame
from ropose.instances import Instances
from ropose.io import atomic_write_bytes, encode_png


def curve_plot(rows: list[dict[str, float]], keys: dict[str, str], path: Path, title: str) -> None:
    """One line per ``keys`` item (row key -> legend) over the rows' ``epoch``."""
    fig, ax = plt.subplots(figsize=(6, 4))
    epochs = np.array([r["epoch"] for r in rows])
    for key, legend in keys.items():
        values = np.array([r.get(key, np.nan) for r in rows], dtype=np.float64)
        if np.isfinite(values).any():
            ax.plot(epochs, values, marker="o", lw=1.5, label=legend)
    ax.set_xlabel("finetune epochs (0: the parent detector)")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


MINED_COLOUR = (255, 220, 0)


def draw_mined(frame: MinedFrame, skeletons: Mapping[str, str], keypoint_score: float) -> np.ndarray:
    """An admitted frame with its self-made label: detections as the application draws them, the mined boxes
    (tracker + pose) outlined again in yellow and tagged."""
    rgb = frame.image.copy()
    for category in sorted({i.category for i in frame.instances}):
        rows = [i for i in frame.instances if i.category == category]
        k = max((len(i.keypoints) for i in rows), default=0)
        kp = np.stack([i.keypoints if len(i.keypoints) == k else np.zeros((k, 3)) for i in rows]) if k else None
        inst = Instances(np.array([i.box.as_xyxy() for i in rows]), np.array([i.score for i in rows]),
                         np.array([category] * len(rows)), kp)
        draw_instances(rgb, inst, skeletons.get(category) if k else None, keypoint_score)
    for i in frame.mined:
        x0, y0, x1, y1 = (round(v) for v in i.box.as_xyxy())
        cv2.rectangle(rgb, (x0 - 2, y0 - 2), (x1 + 2, y1 + 2), MINED_COLOUR, 1)
        cv2.putText(rgb, "mined", (x0, min(rgb.shape[0] - 4, y1 + 14)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, MINED_COLOUR,
                    1, cv2.LINE_AA)
    return rgb


def mined_sheet(frames: list[MinedFrame], skeletons: Mapping[str, str], keypoint_score: float, count: int,
                path: Path) -> None:
    """Up to ``count`` admitted frames, evenly spread over the mining, as one contact sheet (with none, a tile
    that says so: the sheet is always there to look at)."""
    if not frames:
        tile = np.full((120, 320, 3), 40, np.uint8)
        cv2.putText(tile, "no frame was mined", (60, 65), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1,
                    cv2.LINE_AA)
        atomic_write_bytes(path, encode_png(tile))
        return
    picks = [frames[int(i)] for i in np.unique(np.linspace(0, len(frames) - 1, min(count, len(frames))).round())]
    atomic_write_bytes(path, encode_png(contact_sheet([draw_mined(f, skeletons, keypoint_score) for f in picks], 4,
                                                      320)))
