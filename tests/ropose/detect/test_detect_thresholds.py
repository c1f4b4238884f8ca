"""Per-class score cuts: tuned where F1@0.5 peaks, exported with the model, applied by `Detector`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from ropose.detect.config import DetectorConfig
from ropose.detect.model import KIND, build_detector, load_detector_state, score_threshold
from ropose.detect.predict import Detector, detect_images
from ropose.detect.thresholds import LOWEST_SCORE, export_detector, tuned_thresholds
from ropose.metrics.boxes import FrameBoxes
from ropose.structures import Category
from ropose.training import save_checkpoint

BOX = np.array([[10.0, 10.0, 50.0, 50.0]])


def _frame(score: float, hit: bool) -> FrameBoxes:
    pred = BOX if hit else BOX + 200.0
    return FrameBoxes(BOX, pred, np.array([score]))


def test_the_cut_falls_where_f1_peaks() -> None:
    # one robot per frame; a miss is a box elsewhere (a false positive and a false negative)
    frames = [_frame(s, hit) for s, hit in ((0.9, True), (0.8, True), (0.6, False), (0.5, False), (0.3, True),
                                            (0.2, False))]
    # F1 down to 0.8: 0.5, 0.6: 0.444, 0.5: 0.4, 0.3: 0.545 (3 of 5 kept are right, 3 of 6 found), 0.2: 0.5
    ((cut, f1),) = tuned_thresholds({"robot": frames}).values()
    assert abs(cut - 0.3) < 1e-9 and abs(f1 - 6 / 11) < 1e-9
    assert tuned_thresholds({"robot": [_frame(0.004, True)]})["robot"][0] == LOWEST_SCORE  # never below it


def test_exported_model_runs_at_its_class_thresholds(tmp_path: Path) -> None:
    cfg = DetectorConfig(input_size=(96, 128), fpn_channels=64, score_threshold=0.3)
    torch.manual_seed(0)
    model = build_detector(cfg)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    save_checkpoint(tmp_path / "best.pt", model, opt, 3, KIND, cfg.model_dump())
    out = export_detector(tmp_path / "best.pt", tmp_path / "model.pt", {"robot": 0.02, "person": 0.05})
    assert out.class_thresholds == {"robot": 0.02, "person": 0.05} and out.score_threshold == 0.02
    state = load_detector_state(tmp_path / "model.pt")
    assert state["optimizer"] is None and state["epoch"] == 3
    detector = Detector.load(tmp_path / "model.pt", "cpu")
    assert detector.cfg.min_scores() == {Category.ROBOT: 0.02, Category.PERSON: 0.05}
    images = [np.random.default_rng(i).integers(0, 255, (120, 160, 3), dtype=np.uint8) for i in range(3)]
    with score_threshold(detector.model, 0.0):  # every box the untrained model has, uncut
        raw = detect_images(detector.model, images, cfg.input_size, torch.device("cpu"))
    cuts = {Category.ROBOT: float(np.median([d.score for f in raw for d in f if d.category == Category.ROBOT])),
            Category.PERSON: 1.0}
    detector.cfg = detector.cfg.model_copy(update={"score_threshold": 0.0, "class_thresholds": {
        c.value: t for c, t in cuts.items()}})
    with score_threshold(detector.model, 0.0):
        cut = detector.images(images)
    expected = [[d for d in f if d.score >= cuts[d.category]] for f in raw]
    assert cut == expected and any(cut) and sum(map(len, cut)) < sum(map(len, raw))  # some kept, some cut


def test_export_carries_the_test_views_and_the_single_view_cuts(tmp_path: Path) -> None:
    cfg = DetectorConfig(input_size=(96, 128), fpn_channels=64)
    save_checkpoint(tmp_path / "best.pt", build_detector(cfg), None, 0, KIND, cfg.model_dump())
    views = cfg.model_copy(update={"flip_test": True, "test_scales": [1.25]})
    out = export_detector(tmp_path / "best.pt", tmp_path / "model.pt", {"robot": 0.4, "person": 0.3}, views,
                          {"robot": 0.5, "person": 0.2})
    assert out.flip_test and out.test_scales == [1.25] and out.has_test_views
    assert out.score_threshold == 0.2  # the model's own cut keeps the boxes of both sets
    single = Detector.load(tmp_path / "model.pt", "cpu", single_view=True).cfg
    assert not single.has_test_views and single.min_scores() == {Category.ROBOT: 0.5, Category.PERSON: 0.2}
    assert Detector.load(tmp_path / "model.pt", "cpu").cfg.min_scores() == {Category.ROBOT: 0.4,
                                                                           Category.PERSON: 0.3}


def test_training_settings_leave_out_what_the_export_sets() -> None:
    from ropose.detect.config import EXPORT_FIELDS

    plain = DetectorConfig().model_dump_json(exclude=set(EXPORT_FIELDS))
    exported = DetectorConfig(flip_test=True, test_scales=[1.2], class_thresholds={"robot": 0.5},
                              single_view_thresholds={"robot": 0.6})
    assert exported.model_dump_json(exclude=set(EXPORT_FIELDS)) == plain  # a finished run is not restarted
