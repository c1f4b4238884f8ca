"""The person network as a referee of the robots: on the shipped sample, people posed as robots are called people
and real robots are not; the application leaves the called ones out."""

from __future__ import annotations

import numpy as np
import pytest

from ropose.app.config import AppConfig
from ropose.app.referee import taken_for
from ropose.app.stream import Models, StreamApp
from ropose.instances import Instances
from ropose.track.config import TrackerConfig


@pytest.fixture(scope="module")
def shipped_models() -> Models:
    from ropose.shipped import DETECTOR, POSE_PERSON, POSE_ROBOT, shipped, shipped_model

    if any(shipped(n) is None for n in (DETECTOR, POSE_PERSON, POSE_ROBOT)):
        pytest.skip("the networks do not ship in this checkout")
    return Models.load(shipped_model(DETECTOR), [shipped_model(POSE_ROBOT), shipped_model(POSE_PERSON)],
                       AppConfig(bf16=False), "cpu")


def sample_rows(models: Models) -> list[tuple[np.ndarray, Instances, np.ndarray]]:
    """Per sample frame: the image, its labelled people and robots as robots posed by the robot network, and
    which of them are people."""
    from ropose.dataset import open_split
    from ropose.shipped import DETECTOR, SAMPLE_DIR, card_path

    out = []
    for frame in open_split(card_path(DETECTOR).parent / SAMPLE_DIR):
        labelled = [i for i in frame.label.instances if i.box]
        if not labelled:
            continue
        boxes = np.array([i.box.as_xyxy() for i in labelled])  # type: ignore[union-attr]
        asked = Instances(boxes, np.ones(len(boxes)), np.full(len(boxes), "robot"))
        image = frame.rgb()
        out.append((image, models.poses["robot"].predict([image], [asked])[0],
                    np.array([i.category == "person" for i in labelled])))
    return out


def test_people_posed_as_robots_are_taken_for_people_and_robots_are_not(shipped_models: Models) -> None:
    called: dict[bool, list[bool]] = {True: [], False: []}
    for image, posed, person in sample_rows(shipped_models):
        wrong = taken_for(shipped_models.poses["person"], image, posed, 12, 0.1, 0.5)
        for p, w in zip(person.tolist(), wrong.tolist(), strict=True):
            called[p].append(w)
    # the sample's 40 people and 20 robots: 40 and 0 when this was written
    assert np.mean(called[True]) >= 0.9 and np.mean(called[False]) <= 0.05, called


@pytest.mark.parametrize("joints", [12, None])
def test_the_application_leaves_out_the_robots_the_referee_calls_people(shipped_models: Models,
                                                                        joints: int | None) -> None:
    app = StreamApp(shipped_models, AppConfig(bf16=False, referee_joints=joints), TrackerConfig())
    for image, posed, person in sample_rows(shipped_models):
        got, extra = {"robot": posed}, {"robot": np.zeros(len(posed), bool)}
        app._referee(image, got, extra)
        kept = {tuple(b) for b in got["robot"].boxes.tolist()}
        people = {tuple(b) for b in posed.boxes[person].tolist()}
        robots = {tuple(b) for b in posed.boxes[~person].tolist()}
        assert robots <= kept and len(extra["robot"]) == len(got["robot"])
        assert (kept & people == set()) if joints else kept == robots | people
    assert (app.counts["refereed"] >= 36) if joints else app.counts["refereed"] == 0
