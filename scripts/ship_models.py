"""Ship the pipeline's trained models with the package (ropose/shipped/): each made compact (int8 convolution
weights with a scale per output channel, the rest float16, no optimiser state) with a card (profile, commit,
params, source checkpoint, the run's metrics), a labelled sample of the test sequence, and what the shipped
and the full models score on it. Run it right after the README's results table is regenerated from the same
`dvc repro` (`python -m scripts.results_table`), and commit both together; a profile other than `default` is
refused unless asked for.

    python -m scripts.ship_models [--frames 20] [--allow-profile ci] [--out ropose/shipped]
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import tempfile
from pathlib import Path

import yaml

from pipeline.paths import DETECTOR_MODEL, MODEL_FILE, PERSON_MODEL, POSE_MODEL, report_dir
from ropose.evaluate.app_scores import app_scores
from ropose.fingerprint import file_sha256
from ropose.shipped import (
    DETECTOR,
    NAMES,
    POSE_PERSON,
    POSE_ROBOT,
    SAMPLE_CARD,
    SAMPLE_DIR,
    SHIPPED_DIR,
    SampleCard,
    card_path,
    ship,
    write_sample,
    write_sample_card,
)

MAX_BYTES = 60 * 2**20  # issue 28: the shipped models at most ~60 MB in all
SOURCES = {DETECTOR: (DETECTOR_MODEL, ("evaluate_detector", None)),
           POSE_ROBOT: (POSE_MODEL, ("evaluate", "robot")),
           POSE_PERSON: (PERSON_MODEL, ("evaluate", "person"))}
SAMPLE_SPLIT = "data/composite/seq_0"  # a held-out sequence: the tracker runs over the sample too
CODE = ("ropose", "pipeline", "stages", "params", "dvc.yaml", "params.yaml")  # what made the models


def numbers(path: Path) -> dict[str, float]:
    data = json.loads(path.read_text()) if path.is_file() else {}
    return {k: float(v) for k, v in data.items()
            if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)}


def provenance(root: Path) -> dict[str, str]:
    params = root / "params.yaml"
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True)
    # the run's own outputs (dvc.lock, reports, README, the shipped files) are uncommitted at this point; the code
    # and params that made the models must not be
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", *CODE, ":!ropose/shipped"],
                           cwd=root, capture_output=True, text=True, check=True).stdout.strip()
    return {"profile": str(yaml.safe_load(params.read_text())["run"]["profile"]),
            "commit": commit.stdout.strip() + ("-dirty" if dirty else ""),
            "params_sha256": file_sha256(params)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", type=Path, default=Path("."))
    ap.add_argument("--out", type=Path, default=SHIPPED_DIR)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--allow-profile", default="default", help="the profile whose models may ship")
    args = ap.parse_args()
    root = args.root.resolve()
    origin = provenance(root)
    if origin["profile"] != args.allow_profile:
        raise SystemExit(f"params.yaml is profile {origin['profile']}: only {args.allow_profile}'s models ship")
    args.out.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".shipping-", dir=args.out.parent))  # every check before the swap
    try:
        card, total, names = build(root, staging, origin, args.frames)
        publish(staging, args.out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    print(f"shipped {', '.join(names)} ({total / 2**20:.1f} MiB) into {args.out}; sample scores {card.scores}")


def build(root: Path, out: Path, origin: dict[str, str], frames: int) -> tuple[SampleCard, int, list[str]]:
    """The whole shipped set in ``out``: compact files, cards, the sample and its scores; refused (nothing
    kept) where a model the set needs is untrained, the set is too big, or the compact models score off."""
    shipped, sources = {}, {}
    for name, (model_dir, (stage, item)) in SOURCES.items():
        source = root / model_dir / MODEL_FILE
        if not source.is_file():
            print(f"{name}: {source} not trained, not shipped")
            continue
        shipped[name] = ship(name, source, out, origin, numbers(report_dir(stage, root, item) / "metrics.json"))
        sources[name] = source
    if DETECTOR not in shipped or POSE_ROBOT not in shipped:
        raise SystemExit("the detector and the robot pose network must both be trained to ship")
    total = sum(c.bytes for c in shipped.values())
    if total > MAX_BYTES:
        raise SystemExit(f"the shipped models take {total / 2**20:.1f} MiB, more than {MAX_BYTES / 2**20:.0f}")
    sample = write_sample(root / SAMPLE_SPLIT, out, frames)
    names = [n for n in (POSE_ROBOT, POSE_PERSON) if n in shipped]
    compact = app_scores(out / shipped[DETECTOR].file, [out / shipped[n].file for n in names], sample)
    full = app_scores(sources[DETECTOR], [sources[n] for n in names], sample)
    return write_sample_card(out, compact, full, frames), total, list(shipped)


def publish(staging: Path, out: Path) -> None:
    """The staged set in place of the old one: the old sample card and every old card go first (a card never
    names a file that is not there), then the model files, the cards and the sample move in, the sample's
    card last; a model not shipped this time leaves nothing behind."""
    (out / SAMPLE_CARD).unlink(missing_ok=True)
    for name in NAMES:
        card_path(name, out).unlink(missing_ok=True)
    staged = {item.name: item for item in staging.iterdir()}
    for name in NAMES:  # files before their cards
        for file_name in (f"{name}.pt", card_path(name, staging).name):
            if file_name in staged:
                staged.pop(file_name).replace(out / file_name)
            elif file_name.endswith(".pt"):
                (out / file_name).unlink(missing_ok=True)
    shutil.rmtree(out / SAMPLE_DIR, ignore_errors=True)
    if SAMPLE_DIR in staged:
        staged.pop(SAMPLE_DIR).rename(out / SAMPLE_DIR)
    for file_name in sorted(staged, key=lambda n: n == SAMPLE_CARD):  # anything else, the sample's card last
        staged[file_name].replace(out / file_name)


if __name__ == "__main__":
    main()
