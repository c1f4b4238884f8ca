"""params.yaml -> validated pydantic models. An unknown or ill-typed key is an error naming the key."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml
from pydantic import BaseModel, Field, ValidationError, model_validator

from ropose.app.config import AppConfig
from ropose.calib.config import CalibrateConfig, LabelConfig
from ropose.composite.crossing import CrossingConfig
from ropose.composite.runner import CompositeConfig
from ropose.detect.config import DetectDataConfig, DetectorConfig, DetectTrainConfig
from ropose.errors import ConfigError
from ropose.finetune.config import FinetuneConfig
from ropose.pose.config import DecodeConfig, PoseDataConfig, PoseModelConfig, PoseTrainConfig
from ropose.sim.config import SimConfig
from ropose.sim.robots import HUMAN, ROBOTS
from ropose.skeleton import get_skeleton
from ropose.structures import Strict
from ropose.track.config import TrackBenchConfig, TrackerConfig
from ropose.training_config import ThreadCount

M = TypeVar("M", bound=BaseModel)


class RunParams(Strict):
    profile: str = Field(description="Hydra profile that composed this file: ci, default, full")
    seed: int = 0
    device: Literal["auto", "cpu", "cuda"] = "auto"
    cache_gb: float = Field(default=8.0, ge=0, description="decoded training frames kept in memory up to this size")
    threads: ThreadCount = Field(default="auto", description="torch's CPU threads; auto: torch's own count, no more "
                                 "than the process's CPU affinity allows (`taskset` narrows it)")


class MlflowParams(Strict):
    experiment: str = "ropose"


# pose.data settings that follow from pose.model: set in params they must agree with it
DERIVED_POSE_DATA = ("input_size", "stride", "background_map", "facing_map", "sides")
POSE_CATEGORIES = ("robot", "person")  # one keypoint network each (dvc.yaml: train_pose@robot, train_pose@person)


class PoseParams(Strict):
    model: PoseModelConfig
    data: PoseDataConfig
    train: PoseTrainConfig
    decode: DecodeConfig

    def derived_data(self) -> dict[str, object]:
        """What the data's crops and targets take from the model: its input, its heatmap stride, its maps."""
        return {"input_size": self.model.input_size, "stride": self.model.input_size[0] // self.model.heatmap_size[0],
                "background_map": self.model.background_map, "facing_map": self.model.facing_map,
                "sides": self.model.sides}

    @model_validator(mode="after")
    def _data_follows_model(self) -> PoseParams:
        derived = self.derived_data()
        for key in DERIVED_POSE_DATA:
            if key in self.data.model_fields_set and getattr(self.data, key) != derived[key]:
                raise ValueError(f"pose.data.{key} is {getattr(self.data, key)!r} but pose.model gives "
                                 f"{derived[key]!r}; leave it out (it follows pose.model)")
        return self


class DetectorParams(Strict):
    model: DetectorConfig
    data: DetectDataConfig
    train: DetectTrainConfig


class DomainParams(Strict):
    """The finetune's new domain: the pipeline's own sim and composite settings with these keys replaced
    (nested keys merge), rendered as sequences only; the first ``mining_sequences`` are mined, the rest held out."""

    sim: dict[str, Any] = Field(default_factory=dict)
    composite: dict[str, Any] = Field(default_factory=dict)
    mining_sequences: int = Field(2, ge=1)


class ShiftParams(Strict):
    """The look-shift benchmark's test split: the pipeline's test split (the same seed, count and so the same
    arms, people and cameras) with these keys over the sim and composite settings: looks and backgrounds the
    training data never uses (docs/stages/shift.md)."""

    sim: dict[str, Any] = Field(default_factory=dict)
    composite: dict[str, Any] = Field(default_factory=dict)
    photos: bool = Field(True, description="backgrounds from photos installed packages ship (not the user's "
                         "folder, not procedural)")


class FinetuneParams(FinetuneConfig):
    domain: DomainParams = DomainParams()


def deep_merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """``a`` with ``b``'s keys over it; a dict under a key merges into ``a``'s dict there."""
    return {**a, **{k: deep_merge(a[k], v) if isinstance(v, dict) and isinstance(a.get(k), dict) and v else v
                    for k, v in b.items()}}


def merged(base: M, overrides: dict[str, Any], source: str) -> M:
    """``base`` with ``overrides`` deep-merged into it, validated again (a wrong key names ``source``)."""
    return _validate(type(base), deep_merge(base.model_dump(mode="json"), overrides), source)


class Params(Strict):
    run: RunParams
    mlflow: MlflowParams = MlflowParams()
    sim: SimConfig
    composite: CompositeConfig
    pose: PoseParams
    pose_person: dict[str, Any] = Field(default_factory=dict, description="the person network: these keys over "
                                        "`pose` (nested keys merge; pose.data.category is person)")
    detector: DetectorParams
    track: TrackerConfig = TrackerConfig()
    track_bench: TrackBenchConfig = TrackBenchConfig()
    crossings: CrossingConfig = CrossingConfig()
    calibrate: CalibrateConfig = CalibrateConfig()
    app: AppConfig = AppConfig()
    finetune: FinetuneParams = FinetuneParams()
    label_recording: LabelConfig = LabelConfig()
    shift: ShiftParams = ShiftParams()

    def sim_config(self) -> SimConfig:
        """The simulator's settings, seeded by the run's seed."""
        return self.sim.model_copy(update={"seed": self.run.seed})

    def composite_config(self) -> CompositeConfig:
        return self.composite.model_copy(update={"seed": self.run.seed})

    def domain_configs(self) -> tuple[SimConfig, CompositeConfig]:
        """The finetune's new domain: sim and composite with `finetune.domain`'s keys over the pipeline's."""
        d = self.finetune.domain
        return (merged(self.sim_config(), d.sim, "finetune.domain.sim"),
                merged(self.composite_config(), d.composite, "finetune.domain.composite"))

    def shift_configs(self, photos: Path | None = None) -> tuple[SimConfig, CompositeConfig]:
        """The shift split: only the test split (as many frames as the pipeline's), `shift`'s keys over sim and
        composite; with ``photos``, its backgrounds are that folder's images only."""
        test_only = self.sim_config().model_copy(update={"splits": {"test": self.sim.splits.get("test", 0)}})
        sim = merged(test_only, {"sequences": {"count": 0}}, "shift")
        base = self.composite_config()
        test_clutter = {k: v for k, v in base.clutter.split_probability.items() if k == "test"}  # as the test split
        composite = base.model_copy(update={"clutter": base.clutter.model_copy(update={
            "split_probability": test_clutter})})
        composite = merged(composite, self.shift.composite, "shift.composite")
        if photos is not None and self.shift.photos:
            composite = merged(composite, {"backgrounds": {"folder": str(photos), "procedural": False,
                                                           "folder_weight": 1.0, "package_photos": 0.0}},
                               "shift.photos")
        return merged(sim, self.shift.sim, "shift.sim"), composite

    def pose_params(self, category: str = "robot") -> PoseParams:
        """The keypoint network of ``category``: `pose` for the robot, `pose_person` over it for a person."""
        if category == "robot":
            return self.pose
        if category != "person":
            raise ConfigError(f"unknown pose category '{category}'; known: {', '.join(POSE_CATEGORIES)}")
        if self.pose_person.get("data", {}).get("category", "person") != "person":
            raise ConfigError("pose_person.data.category: the person network's category is person")
        base = self.pose.model_dump(mode="json")
        base["data"] = {k: v for k, v in base["data"].items() if k not in DERIVED_POSE_DATA}  # they follow the model
        return _validate(PoseParams, deep_merge(base, {**self.pose_person, "data": {
            **self.pose_person.get("data", {}), "category": "person"}}), "pose_person")

    @model_validator(mode="after")
    def _poses_fit_skeletons(self) -> Params:
        """Each category's network against the skeleton the simulator labels it with: joints and flip pairs."""
        for category in POSE_CATEGORIES:
            p = self.pose_params(category)
            source = "pose" if category == "robot" else "pose_person"
            skeleton = get_skeleton(ROBOTS[self.sim.robot].skeleton if category == "robot" else HUMAN.skeleton)
            if p.model.num_joints != skeleton.num_keypoints:
                raise ConfigError(f"{source}.model.num_joints is {p.model.num_joints} but the {category} skeleton "
                                  f"'{skeleton.name}' has {skeleton.num_keypoints} keypoints")
            if p.data.flip_pairs is not None:
                try:
                    skeleton.with_flip_pairs(p.data.flip_pairs)
                except ValueError as exc:
                    raise ConfigError(f"{source}.data.flip_pairs: {exc}") from None
            if p.model.facing_map:
                names = p.data.facing_joints
                missing = [n for n in names or () if n not in skeleton.keypoints]
                if names is None or missing:
                    raise ConfigError(f"{source}.data.facing_joints: {names}: the facing map needs four joints of "
                                      f"the {category} skeleton '{skeleton.name}' (not found: {missing})")
        return self

    def pose_configs(self, category: str = "robot") -> tuple[PoseModelConfig, PoseDataConfig, PoseTrainConfig]:
        """Model, data and training settings; the crops follow the model's input, the run sets seed and device."""
        p = self.pose_params(category)
        data = PoseDataConfig.model_validate({**p.data.model_dump(), **p.derived_data()})
        train = p.train.model_copy(update={"seed": self.run.seed, "device": self.run.device})
        return p.model, data, train

    def detector_configs(self) -> tuple[DetectorConfig, DetectDataConfig, DetectTrainConfig]:
        d = self.detector
        return d.model, d.data, d.train.model_copy(update={"seed": self.run.seed, "device": self.run.device})

    @property
    def cache_bytes(self) -> int:
        return int(self.run.cache_gb * (1 << 30))


def format_validation_error(source: str, exc: ValidationError) -> str:
    lines = []
    for err in exc.errors():
        key = ".".join(str(p) for p in err["loc"])
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        lines.append(f"{source}: {key}: {msg}")
    return "\n".join(lines)


def validate_params(data: object, source: str = "params") -> Params:
    return _validate(Params, data, source)


def _validate(model: type[M], data: object, source: str) -> M:
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(source, exc)) from None
    except ConfigError as exc:  # raised by a cross-field check: it names the key, this adds the file
        raise ConfigError(f"{source}: {exc}") from None


def load_params(path: Path) -> Params:
    if not path.is_file():
        raise ConfigError(f"{path}: params file not found (compose one with `ropose compose --profile default`)")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML ({exc})") from None
    if data is None:
        raise ConfigError(f"{path}: params file is empty (compose one with `ropose compose --profile default`)")
    return validate_params(data, str(path))
