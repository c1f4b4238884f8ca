"""The finetune stage on real (small) data and untrained networks: the domain stage renders its sequences;
with nothing mined it leaves the detector as it was and says why; bad folders and settings are refused."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml

from pipeline.compose import compose
from ropose.dataset import open_split
from ropose.errors import DataError
from stages import domain, finetune, sim
from tests.helpers import tiny_model_files


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory, repo_root_module: Path) -> Path:
    work = tmp_path_factory.mktemp("root")
    params = compose(repo_root_module / "params", "ci")
    params["sim"]["splits"] = {"train": 3, "test": 3}
    params["sim"]["sequences"]["count"] = 0
    params["sim"]["workers"] = params["composite"]["workers"] = 1
    params["finetune"]["domain"]["sim"]["sequences"] = {"count": 2, "frames": 4}
    params["finetune"]["domain"]["mining_sequences"] = 1
    params["finetune"]["mining"]["referee_joints"] = None  # no person network here (the ci DAG's has one)
    (work / "params.yaml").write_text(yaml.safe_dump(params))
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(work)
        sim.run(work / "params.yaml", work, out_dir=work / "data/composite")  # plain frames serve as the original
        domain.run(work / "params.yaml", work)
    detector, pose = tiny_model_files(work / "tiny")
    for src, dst in ((detector, "models/detector/model.pt"), (pose, "models/pose_robot/model.pt")):
        (work / dst).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src, work / dst)
    return work


@pytest.fixture(scope="module")
def repo_root_module() -> Path:
    return Path(__file__).resolve().parents[2]


def test_the_domain_stage_renders_only_sequences(root: Path) -> None:
    splits = sorted(p.name for p in (root / "data/domain/composite").iterdir())
    assert splits == ["seq_0", "seq_1"] and len(open_split(root / "data/domain/composite/seq_1")) == 4
    metrics = json.loads((root / "reports/domain/metrics.json").read_text())
    assert metrics["sequences"] == 2 and (root / "reports/domain/sheets/seq_0.png").is_file()


def test_nothing_mined_leaves_the_detector_unchanged_and_says_why(root: Path, monkeypatch: pytest.MonkeyPatch
                                                                  ) -> None:
    monkeypatch.chdir(root)
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["finetune"]["mining"]["min_joints"] = 7
    params["finetune"]["mining"]["keypoint_score"] = 1.0  # an untrained pose network never reaches it
    (root / "strict.yaml").write_text(yaml.safe_dump(params))
    metrics = finetune.run(root / "strict.yaml", root)
    assert metrics["finetuned"] == 0 and metrics["mining.admitted"] == 0 and metrics["mining.frames"] == 4
    parent = (root / "models/detector/model.pt").read_bytes()
    assert (root / "models/detector_finetuned/model.pt").read_bytes() == parent
    assert "no frame" in (root / "reports/finetune/report.md").read_text()
    assert len(open_split(root / "data/finetune/mined")) == 0
    assert json.loads((root / "models/detector_finetuned/card.json").read_text())["finetuned"] is False


def test_a_domain_without_sequences_or_without_a_held_out_part_is_refused(root: Path,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(root)
    params = yaml.safe_load((root / "params.yaml").read_text())
    params["finetune"]["domain"]["mining_sequences"] = 2
    (root / "all.yaml").write_text(yaml.safe_dump(params))
    with pytest.raises(DataError, match="mining_sequences"):
        finetune.run(root / "all.yaml", root)
    empty = root / "empty"
    (empty / "data/domain/composite").mkdir(parents=True)
    with pytest.raises(DataError, match="no seq_"):
        finetune.domain_splits(empty, 1)
