"""params/ (Hydra) composes into the committed params.yaml; bad values fail naming the key."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from pipeline.compose import compose
from pipeline.params import load_params, validate_params
from ropose.errors import ConfigError


def test_composing_params_reproduces_params_yaml(repo_root: Path) -> None:
    committed = yaml.safe_load((repo_root / "params.yaml").read_text())
    assert compose(repo_root / "params", "default") == committed


@pytest.mark.parametrize("profile", ["ci", "default", "full"])
def test_every_profile_validates(repo_root: Path, profile: str) -> None:
    params = validate_params(compose(repo_root / "params", profile), profile)
    assert params.run.profile == profile


def test_ci_profile_is_smaller_than_default(repo_root: Path) -> None:
    ci = validate_params(compose(repo_root / "params", "ci"))
    default = validate_params(compose(repo_root / "params", "default"))
    assert sum(ci.sim.splits.values()) < sum(default.sim.splits.values())


@pytest.mark.parametrize(
    ("override", "key"),
    [
        (["sim.camera.radius=[-1.0,3.0]"], "sim.camera.radius"),
        (["sim.intrinsics.width=0"], "sim.intrinsics.width"),
        (["sim.robot=r2d2"], "sim.robot"),
        (["+sim.colour=red"], "sim.colour"),
        (["sim.workers=two"], "sim.workers"),
        (["composite.chroma.hsv_low=[90,0,0]"], "composite.chroma"),
        (["composite.clutter.probability=1.5"], "composite.clutter.probability"),
        (["sim.humans.count=[-1,1]"], "sim.humans.count.0"),
        (["composite.clutter.count=[-2,1]"], "composite.clutter.count.0"),
    ],
)
def test_invalid_params_name_the_key(repo_root: Path, tmp_path: Path, override: list[str], key: str) -> None:
    data = compose(repo_root / "params", "ci", override)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        load_params(path)
    assert f"{path}: {key}:" in str(err.value)


def test_missing_params_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="params file not found"):
        load_params(tmp_path / "nope.yaml")


def test_run_seed_reaches_the_simulator(repo_root: Path) -> None:
    params = validate_params(compose(repo_root / "params", "ci", ["run.seed=42"]))
    assert params.sim_config().seed == 42


def test_the_pose_data_follows_the_model(repo_root: Path) -> None:
    params = validate_params(compose(repo_root / "params", "default", ["pose.model.deconv_layers=2",
                                                                      "pose.model.background_map=false"]))
    _, data, _ = params.pose_configs()
    assert data.input_size == params.pose.model.input_size and data.stride == 8 and not data.background_map


@pytest.mark.parametrize("override", ["+pose.data.stride=8", "+pose.data.background_map=false",
                                      "+pose.data.input_size=[256,192]"])
def test_a_pose_data_setting_against_the_model_is_refused(repo_root: Path, override: str) -> None:
    key = override.split("=")[0].lstrip("+")
    with pytest.raises(ConfigError, match=rf"{key} is .* but pose.model gives"):
        validate_params(compose(repo_root / "params", "default", [override]))


@pytest.mark.parametrize(("section", "key", "value", "where"), [
    ("sim", "camera", {"radius": [float("nan"), 3.0]}, "sim.camera.radius.0"),
    ("sim", "camera", {"radius": [2.0, float("inf")]}, "sim.camera.radius.1"),
    ("pose", "train", {"lr": float("nan")}, "pose.train.lr"),
    ("detector", "train", {"weight_decay": float("inf")}, "detector.train.weight_decay"),
])
def test_non_finite_params_name_the_key(repo_root: Path, tmp_path: Path, section: str, key: str,
                                         value: dict[str, object], where: str) -> None:
    data = compose(repo_root / "params", "ci")
    data[section][key].update(value)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(data))  # YAML's .nan / .inf
    with pytest.raises(ConfigError) as err:
        load_params(path)
    assert f"{path}: {where}: Input should be a finite number" in str(err.value)


def test_an_empty_params_file_says_so(tmp_path: Path) -> None:
    (tmp_path / "params.yaml").write_text("# nothing yet\n")
    with pytest.raises(ConfigError, match=r"params\.yaml: params file is empty"):
        load_params(tmp_path / "params.yaml")


def test_the_person_network_takes_pose_with_pose_person_over_it(repo_root: Path) -> None:
    params = validate_params(compose(repo_root / "params", "ci", ["pose.train.batch_size=3",
                                                                 "+pose_person.train.lr=0.0005"]))
    model, data, train = params.pose_configs("person")
    assert model.num_joints == 15 and data.category == "person" and data.input_size == params.pose.model.input_size
    assert train.batch_size == 3 and train.lr == 0.0005  # pose's value where pose_person is silent, else its own
    assert train.epochs == params.pose_person["train"]["epochs"] != params.pose.train.epochs  # the ci profile's
    assert params.pose_configs("robot")[2].lr == params.pose.train.lr and params.pose.data.category == "robot"
    assert dict(data.flip_pairs)["right_wrist"] == "left_wrist"


@pytest.mark.parametrize(("override", "message"), [
    ("pose_person.model.num_joints=7", "pose_person.model.num_joints is 7 but the person skeleton 'humanoid15' has 15"),
    ("pose.model.num_joints=5", "pose.model.num_joints is 5 but the robot skeleton 'arm7' has 7"),
    ("pose_person.data.flip_pairs=[[right_wrist,left_hand]]", "pose_person.data.flip_pairs: 'left_hand' is not a "
                                                              "keypoint of skeleton humanoid15"),
    ("pose_person.data.flip_pairs=[[right_wrist,left_wrist],[left_wrist,right_hip]]",
     "'left_wrist' is in more than one flip pair"),
    ("+pose_person.data.category=robot", "pose_person.data.category: the person network's category is person"),
    ("+pose_person.model.depth=3", "pose_person: model.depth: unknown key"),
])
def test_a_person_network_that_does_not_fit_its_skeleton_is_refused(repo_root: Path, override: str,
                                                                    message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("[", r"\[")):
        validate_params(compose(repo_root / "params", "ci", [override]))


def test_the_shift_split_is_the_test_split_with_other_looks(repo_root: Path, tmp_path: Path) -> None:
    params = validate_params(compose(repo_root / "params", "default"))
    sim, composite = params.shift_configs(tmp_path / "photos")
    assert sim.splits == {"test": params.sim.splits["test"]} and sim.sequences.count == 0
    assert sim.seed == params.run.seed and sim.camera == params.sim.camera  # the same geometry...
    assert sim.appearance.mesh_materials == 1.0 > params.sim.appearance.mesh_materials  # ...other looks
    assert composite.backgrounds.folder == str(tmp_path / "photos") and not composite.backgrounds.procedural
    assert composite.backgrounds.package_photos == 0.0  # never the training's photos
    assert composite.clutter.split_probability == {}  # the test split's clutter: it is not in split_probability


def test_a_cross_field_refusal_names_the_params_file(repo_root: Path) -> None:
    with pytest.raises(ConfigError, match=r"^params\.yaml: pose\.model\.num_joints is 5"):
        validate_params(compose(repo_root / "params", "ci", ["pose.model.num_joints=5"]), "params.yaml")


def test_the_facing_map_needs_four_joints_of_the_person_skeleton(repo_root: Path) -> None:
    params = validate_params(compose(repo_root / "params", "default"))
    model, data, _ = params.pose_configs("person")
    assert model.facing_map and data.facing_map and model.sides == data.sides == "viewer"
    with pytest.raises(ConfigError, match=r"pose_person.data.facing_joints: .*not found: \['left_hand'\]"):
        validate_params(compose(repo_root / "params", "default",
                                ["pose_person.data.facing_joints=[pelvis,neck,right_shoulder,left_hand]"]))
    with pytest.raises(ConfigError, match="sides: viewer needs facing_map"):
        validate_params(compose(repo_root / "params", "default", ["pose_person.model.facing_map=false"]))
