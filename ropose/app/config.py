"""The application's settings (`params.yaml: app`), apart from the application so that reading params
does not import the networks' code."""

from __future__ import annotations

from enum import StrEnum

from pydantic import Field, ValidationInfo, field_validator, model_validator

from ropose.detect.config import check_class_scores
from ropose.structures import Strict


class Views(StrEnum):
    SINGLE = "single"  # one pass: what a live stream can afford
    CARD = "card"  # the test-time views the model card was tuned with (what the evaluation runs)


class Runtime(StrEnum):
    AUTO = "auto"  # torch on CUDA, else OpenVINO (else ONNX Runtime, else torch: whichever is installed)
    TORCH = "torch"  # eager torch: bf16 + channels_last where the CPU has bf16, CUDA where there is one
    ONNX = "onnx"  # ONNX Runtime on the CPU, fp32: the faster path on CPUs without bf16 (reports/bench/app.md)
    OPENVINO = "openvino"  # OpenVINO's CPU plugin: bf16 on AMX where the CPU has it, else fp32


class AppConfig(Strict):
    """`params.yaml: app`; every field has a `ropose run` option."""

    detector_views: Views = Views.SINGLE
    pose_views: Views = Views.SINGLE
    min_scores: dict[str, float] = Field(default_factory=dict, description="a class's detector score cut in the "
                                         "app, in place of the one tuned on val that the model card holds "
                                         "(robot: 0.4); a class not named keeps its tuned cut")
    tracking: bool = True
    tracking_first: bool = False
    redetect_every: int = Field(10, ge=1, description="tracking-first: frames between detector runs at most")
    track_confidence: float = Field(0.5, ge=0, le=1, description="tracking-first: a track's mean keypoint "
                                    "score over all its joints (one not found: 0) under this runs the detector")
    min_joints: int = Field(3, ge=1, description="joints a tracker-predicted box's pose needs to be kept")
    min_pose_score: float = Field(0.0, ge=0, le=1, description="and the mean keypoint score over all its joints "
                                  "(one not found: 0) it needs")
    referee_joints: int | None = Field(None, ge=1, description="a robot the person network poses with this many "
                                       "joints at track.keypoint_score or more is a person taken for one, and left "
                                       "out (None: no referee; `ropose.app.referee`)")
    referee_margin: float = Field(0.1, ge=0, le=1, description="... where the person network's mean joint score is "
                                  "at least the robot network's less this")
    cover_iou: float = Field(0.5, ge=0, le=1, description="a detection overlapping a predicted box this much "
                             "covers it")
    refit_enlarge: float | None = Field(None, ge=0, le=1, description="a pose found in a tracker-predicted box "
                                        "takes its joints' box grown by this x its diagonal per side (0.075: "
                                        "reports/bench/mined_box*.md); null: it keeps the tracker's box")
    bf16: bool = True
    runtime: Runtime = Runtime.TORCH
    int8: bool = Field(False, description="the exported networks (runtime onnx or openvino) in int8, each "
                       "calibrated on its first calibration_frames inputs of the stream, which run in fp32")
    calibration_frames: int = Field(16, ge=1, description="int8: inputs each network records to calibrate on")
    int8_check_every: int = Field(64, ge=0, description="int8: a network also runs in fp32 on its 1st, 2nd, "
                                  "4th ... input after a calibration, then on every this many, to compare "
                                  "(0: never)")
    int8_drift: float = Field(0.025, gt=0, lt=1, description="int8: keypoint peaks or box edges moved this "
                              "fraction of their box from fp32's, in two checks in a row, recalibrate the network "
                              "(on its inputs so far and the next calibration_frames)")
    int8_recalibrations: int = Field(2, ge=0, description="int8: recalibrations of a network before it runs "
                                     "fp32 for good")
    pipeline: bool = Field(False, description="the detector runs on the next frame while this frame's poses and "
                           "tracks are found: two workers, each with half the threads (not with tracking_first, "
                           "which decides per frame whether the detector runs)")

    @field_validator("min_scores")
    @classmethod
    def _known_classes(cls, v: dict[str, float], info: ValidationInfo) -> dict[str, float]:
        return check_class_scores(v, info.field_name)

    def worker_threads(self, threads: int) -> int:
        """The threads each worker gets of the process's ``threads``: half with the pipeline, whose two workers
        run at once (two sessions of all the threads each on the same cores fight over them)."""
        return max(1, threads // 2) if self.pipeline else threads

    @model_validator(mode="after")
    def _one_way_to_skip_waiting(self) -> AppConfig:
        if self.pipeline and self.tracking_first:
            raise ValueError("pipeline runs the detector ahead on every frame; tracking_first skips it on frames "
                             "whose tracks are confident: choose one")
        return self
