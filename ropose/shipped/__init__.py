"""Trained models that ship with the package, so a user can run them minutes after cloning.

A shipped model is a training run's checkpoint made compact (int8 convolution weights with a scale per
output channel, the rest in half precision, no optimiser state; the same checkpoint format otherwise, and
every loader takes it) beside a card saying where it came from (profile, commit, params, the checkpoint it
was made from) and what that run measured. The set also ships a few labelled frames and what the shipped
models scored on them through the streaming application, so a test can prove that the files are the ones
the cards describe and still score the same.
"""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path

import cv2
from pydantic import Field

from ropose.dataset.reader import open_split
from ropose.dataset.schema import METADATA_FILE, label_path
from ropose.dataset.writer import SplitWriter
from ropose.errors import DataError
from ropose.fingerprint import file_sha256
from ropose.io import atomic_write_bytes, atomic_write_model, read_model, read_rgb
from ropose.runtime import SCALES, load_state, quantize, save_state
from ropose.structures import Strict

SHIPPED_DIR = Path(__file__).parent  # the shipped files beside this module
DETECTOR, POSE_ROBOT, POSE_PERSON = "detector", "pose_robot", "pose_person"
NAMES = (DETECTOR, POSE_ROBOT, POSE_PERSON)
SAMPLE_DIR, SAMPLE_CARD = "sample", "sample.json"
SAMPLE_TOLERANCE = 0.05  # fraction found and PCK: one instance of the ~30 in the sample flipping across a cut
_JPEG_QUALITY = 92  # the sample's frames: a tenth of the PNG bytes (its scores are measured on these pixels)


class ShippedCard(Strict):
    """What one shipped file is, where it came from, and what the run that made it measured."""

    name: str
    kind: str  # the checkpoint's kind: detector | pose
    file: str
    sha256: str
    bytes: int = Field(ge=1)
    profile: str
    commit: str
    params_sha256: str
    source_sha256: str  # the full-precision checkpoint it was made from (the DVC out)
    metrics: dict[str, float]  # the pipeline's figures of this model (reports/*/metrics.json)


class SampleCard(Strict):
    """The shipped frames and what the shipped models scored on them (`ropose.evaluate.app_scores`: `ropose run`'s
    path, one view each, fp32 torch on the CPU, the same on every machine up to ``tolerance``)."""

    frames: int = Field(ge=1)
    models: dict[str, str]  # name -> sha256 of the shipped file the scores were measured with
    scores: dict[str, float]
    full_scores: dict[str, float]  # the same of the full-precision checkpoints they were made from
    tolerance: float = SAMPLE_TOLERANCE


def compact(source: Path, target: Path) -> str:
    """``source`` checkpoint -> ``target``: convolution weights to int8 with a scale per output channel, other
    floating-point tensors to float16 (`quantize`: a quarter of the bytes), the optimiser state dropped,
    everything else (kind, model config, card) kept; every loader takes it back to float32 (`load_state`).
    Returns the checkpoint's kind."""
    state = load_state(source, ("model", "kind"), "ropose")
    weights, scales = quantize(state["model"])
    save_state(target, {**state, "model": weights, SCALES: scales, "optimizer": None})
    return str(state["kind"])


def card_path(name: str, folder: Path | None = None) -> Path:
    return (folder or SHIPPED_DIR) / f"{name}.json"


def shipped_card(name: str, folder: Path | None = None) -> ShippedCard | None:
    """The card of ``name`` (detector, pose_robot, pose_person) where one ships, else None."""
    card = card_path(name, folder)
    return read_model(card, ShippedCard) if card.is_file() else None


def checked_file(card_file: Path, card: ShippedCard) -> Path:
    """The file ``card`` (read from ``card_file``) ships, beside it and with its sha256; else an error naming it."""
    if Path(card.file).name != card.file or card.file in ("", ".", ".."):
        raise DataError(card_file, f"{card.file!r} is not a file name beside the card", field="file")
    file = card_file.parent / card.file
    if not file.is_file():
        raise DataError(file, f"missing: its card {card_file.name} ships it")
    if (found := file_sha256(file)) != card.sha256:
        raise DataError(file, f"sha256 {found}, its card says {card.sha256}", field="sha256")
    return file


def shipped(name: str, folder: Path | None = None) -> tuple[Path, ShippedCard] | None:
    """The shipped file of ``name`` and its card, where one ships; a file that is not the card's is an error."""
    card = shipped_card(name, folder)
    return None if card is None else (checked_file(card_path(name, folder), card), card)


def shipped_model(name: str, folder: Path | None = None) -> Path:
    """The shipped file of ``name``; an error saying how to get a model where none ships."""
    found = shipped(name, folder)
    if found is None:
        raise DataError(card_path(name, folder), f"no {name} ships with this checkout: train one (`dvc repro`) "
                        "and pass its model.pt")
    return found[0]


def ship(name: str, source: Path, folder: Path, provenance: Mapping[str, str], metrics: Mapping[str, float]
         ) -> ShippedCard:
    """Write ``name``'s compact file and card into ``folder`` (atomically, the file before its card)."""
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / f"{name}.pt"
    kind = compact(source, target)
    card = ShippedCard(name=name, kind=kind, file=target.name, sha256=file_sha256(target), bytes=target.stat().st_size,
                       source_sha256=file_sha256(source), metrics=dict(metrics), **provenance)
    atomic_write_model(card_path(name, folder), card)
    return card


def verify(folder: Path | None = None) -> list[ShippedCard]:
    """Every card in ``folder`` (the package's) whose file is there with the card's sha256; a missing file or
    a mismatch is an error naming the file."""
    folder = folder or SHIPPED_DIR
    cards = []
    for name in NAMES:
        path = card_path(name, folder)
        if not path.is_file():
            continue
        card = read_model(path, ShippedCard)
        checked_file(path, card)
        cards.append(card)
    return cards


def write_sample(split: Path, folder: Path, frames: int) -> Path:
    """The first ``frames`` frames of a labelled split (a sequence: the tracker runs over them) copied into
    ``folder``/sample as a split of its own, images as JPEG and no masks (they are not scored); written
    beside it and swapped in whole, so an interrupted copy never leaves a partial sample."""
    reader = open_split(split)
    out, tmp = folder / SAMPLE_DIR, folder / f".{SAMPLE_DIR}.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    camera = reader.cameras[0]
    labels = []
    for index in reader.indices(camera)[:frames]:
        frame = reader.frame(camera, index)
        image = Path(frame.label.image).with_suffix(".jpg").as_posix()
        bgr = cv2.cvtColor(read_rgb(frame.image_path), cv2.COLOR_RGB2BGR)
        jpeg = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, _JPEG_QUALITY])[1].tobytes()
        atomic_write_bytes(tmp / camera / image, jpeg)
        labels.append(frame.label.model_copy(update={"image": image, "mask": None}))
        atomic_write_model(label_path(tmp, camera, index), labels[-1])
    atomic_write_model(tmp / METADATA_FILE, reader.metadata.model_copy(
        update={"cameras": {camera: reader.metadata.cameras[camera]}}))
    SplitWriter(tmp).write_manifest(labels)
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


def write_sample_card(folder: Path, scores: Mapping[str, float], full_scores: Mapping[str, float], frames: int
                      ) -> SampleCard:
    """The sample's card; refused where the compact models score further from the full ones than the tolerance
    (what int8 weights cost is measured, not assumed)."""
    off = {k: (v, full_scores.get(k)) for k, v in scores.items() if abs(v - full_scores.get(k, v)) > SAMPLE_TOLERANCE}
    if off or set(scores) != set(full_scores):
        raise DataError(folder / SAMPLE_CARD, f"the compact models score {off or scores} against the full ones' "
                        f"{full_scores}: not shipped", field="scores")
    card = SampleCard(frames=frames, models={c.name: c.sha256 for c in verify(folder)}, scores=dict(scores),
                      full_scores=dict(full_scores))
    atomic_write_model(folder / SAMPLE_CARD, card)
    return card
