"""Training throughput against torch threads, DataLoader workers and other processes on the same cores.

Each row is a fresh process that trains the default pose network (fp32) for a fixed time on batches from
a loader that decodes a JPEG and warps it per item, as the real one does, beside nothing, a Python loop
spinning on one core, or a second copy of the same training (as a test run or a second training would).
Prints img/s per row and the ratio to the best row measured in this run; not a test.

    python -m benchmarks.bench_threads [--seconds 25] [--out reports/bench/threads.md]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Row:
    threads: int
    neighbour: str  # "" none, "spin": a Python loop on one core, "torch N": the same training with N threads
    passive: bool = False  # OMP_WAIT_POLICY=PASSIVE in both: threads sleep at barriers instead of spinning
    workers: int = 2


ROWS = [Row(1, ""), Row(2, ""), Row(2, "", True),
        Row(1, "spin"), Row(2, "spin"), Row(2, "spin", True),
        Row(1, "torch 1"), Row(2, "torch 2"), Row(2, "torch 2", True), Row(1, "torch 2")]


def _spin() -> None:
    while True:
        pass


def _one(threads: int | None, workers: int, seconds: float, batch: int) -> float:
    """img/s of one configuration, in this process (``threads`` None: torch's own default)."""
    import cv2
    import numpy as np
    import torch
    from torch.utils.data import DataLoader, Dataset

    from ropose.pose.config import PoseModelConfig
    from ropose.pose.loss import heatmap_loss
    from ropose.pose.model import build_pose_model
    from ropose.runtime import configure_threads

    configure_threads(threads)
    cfg = PoseModelConfig(input_size=(224, 160), deconv_channels=128)
    h, w = cfg.input_size
    frame = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    jpeg = cv2.imencode(".jpg", cv2.GaussianBlur(frame, (9, 9), 3))[1]

    class Decoding(Dataset):  # what PoseDataset does per item: decode, crop-warp, normalise
        def __len__(self) -> int:
            return 10_000

        def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
            img = cv2.imdecode(jpeg, cv2.IMREAD_COLOR)
            m = np.array([[0.5, 0.02, 10.0 + i % 7], [-0.02, 0.5, 5.0]], np.float32)
            crop = cv2.warpAffine(img, m, (w, h)).astype(np.float32) / 255.0
            return {"image": torch.from_numpy(crop).permute(2, 0, 1).contiguous(),
                    "target": torch.zeros(cfg.num_maps, h // 4, w // 4),
                    "target_weight": torch.ones(cfg.num_maps)}

    torch.manual_seed(0)
    model = build_pose_model(cfg)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    loader = iter(DataLoader(Decoding(), batch_size=batch, num_workers=workers))

    def step() -> int:
        b = next(loader)
        loss = heatmap_loss(model(b["image"]), b["target"], b["target_weight"])
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        return int(b["image"].shape[0])

    step()  # warm-up: kernel selection, worker start
    start, seen = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:
        seen += step()
    return seen / (time.perf_counter() - start)


def _command(threads: int, workers: int, seconds: float, batch: int) -> list[str]:
    return [sys.executable, "-m", "benchmarks.bench_threads", "--one", json.dumps([threads, workers, seconds, batch])]


def _row(row: Row, seconds: float, batch: int) -> float:
    env = {**os.environ, **({"OMP_WAIT_POLICY": "PASSIVE"} if row.passive else {})}
    neighbour: mp.Process | subprocess.Popen[bytes] | None = None
    if row.neighbour == "spin":
        neighbour = mp.Process(target=_spin, daemon=True)
        neighbour.start()
    elif row.neighbour.startswith("torch"):
        neighbour = subprocess.Popen(_command(int(row.neighbour.split()[1]), row.workers, 10 * seconds, batch),
                                     env=env, stdout=subprocess.DEVNULL)
        time.sleep(8)  # past its start-up, so both train for the whole measurement
    try:
        out = subprocess.run(_command(row.threads, row.workers, seconds, batch), check=True, capture_output=True,
                             text=True, env=env)
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        if neighbour is not None:
            neighbour.terminate()
            neighbour.join() if isinstance(neighbour, mp.Process) else neighbour.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=25.0)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=Path("reports/bench/threads.md"))
    args = ap.parse_args()
    if args.one:
        threads, workers, seconds, batch = json.loads(args.one)
        print(_one(threads, workers, seconds, batch))
        return

    from benchmarks.machine import cpu_name
    from ropose.io import atomic_write_text
    from ropose.runtime import auto_threads

    results = []
    for row in ROWS:
        rate = _row(row, args.seconds, args.batch)
        results.append((row, rate))
        print(row, f"{rate:.1f} img/s", flush=True)
    auto = auto_threads()
    best = max(r for _, r in results)
    lines = ["# Training throughput against threads and other jobs on the same cores "
             "(`python -m benchmarks.bench_threads`)\n",
             f"cpu: {cpu_name()}, {os.cpu_count()} cores; resnet18 pose network 224x160, fp32, batch {args.batch}, "
             f"2 loader workers decoding a 640x480 JPEG per item; {args.seconds:.0f} s per row. Beside it: nothing, "
             f"a Python loop spinning on one core, or a second copy of the same training (torch N: with N threads). "
             f"`threads: auto` chooses {auto} here.\n",
             "| torch threads | beside it | OMP_WAIT_POLICY | img/s | of the best |",
             "|---|---|---|---|---|"]
    lines += [f"| {r.threads} | {r.neighbour or 'nothing'} | {'PASSIVE' if r.passive else 'default'} | {v:.1f} | "
              f"{v / best:.2f} |" for r, v in results]
    text = "\n".join(lines) + "\n"
    atomic_write_text(args.out, text)
    print(text)


if __name__ == "__main__":
    main()
