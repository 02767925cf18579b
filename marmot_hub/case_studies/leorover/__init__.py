"""The LeoRover case study (paper §4.1.1): a rover following taped lab circuits at 10 FPS.

Every LeoRover fact lives here: its circuits, camera, frame rate, driving model and the paper's
severities; the presets, recipes and model-card templates ship beside this file."""

from __future__ import annotations

from dataclasses import dataclass, replace

from marmot_hub.case_studies import CaseStudy
from marmot_hub.models import LeoRoverConfig, LeoRoverNet, SelfOracleConfig
from marmot_hub.models.leorover.modeling_leorover import FRAME_SHAPE
from marmot_hub.sim.circuits import CircuitSpec
from marmot_hub.sim.corruptions import CORRUPTIONS
from marmot_hub.sim.environment import ENVIRONMENTAL_KINDS
from marmot_hub.sim.episode import LabWorld
from marmot_hub.sim.render import CameraConfig
from marmot_hub.sim.vehicle import RoverConfig

CIRCUITS: dict[str, CircuitSpec] = {
    # training circuits: turns both ways (driven in both directions when recording)
    "train-1": CircuitSpec("radial", seed=11, size=(1.6, 1.6), harmonics=4, amplitude=0.3, min_radius=0.6),
    "train-2": CircuitSpec("radial", seed=23, size=(1.5, 1.5), harmonics=6, amplitude=0.35, min_radius=0.5,
                           dashes=(("left", 0.55, 0.7, 0.02),)),
    # evaluation circuit with many curves and sharp turns
    "circuit-1": CircuitSpec("radial", seed=7, size=(1.5, 1.5), harmonics=6, amplitude=0.4, min_radius=0.5),
    # four curves in the same direction, dashed boundary lines and an extra line inside the road
    "circuit-2": CircuitSpec("rectangle", size=(3.2, 1.9), corner_radius=0.6,
                             dashes=(("right", 0.05, 0.22, 0.03), ("left", 0.55, 0.7, 0.025)),
                             extra_lines=((0.33, 0.42, 0.18),)),
}
# The severities the paper drove each corruption at (jonayerdi/marmot leorover_scripts/
# HendrycksAnomalies{Misbehave,NoMisbehave}.csv): what calibration's frontier is compared with.
PAPER_SEVERITIES = {
    "brightness": ((3, 5), (2,)), "contrast": ((1, 3), (0,)), "defocus_blur": ((3, 5), (2,)), "fog": ((3, 5), (2,)),
    "gaussian_blur": ((3, 5), (2,)), "gaussian_noise": ((1, 3), (0,)), "impulse_noise": ((3, 5), (2,)),
    "jpeg": ((3, 5), (2,)), "pixelate": ((3, 5), (2,)), "saturate": ((3, 5), (1,)), "shot_noise": ((1, 3), (0,)),
    "spatter": ((2, 3), (1,)), "speckle_noise": ((1, 3), (0,)),
}
# SelfOracle sees the whole frame resized to 80x160, as the reference's autoencoders see the driver's
# crop (jonayerdi/marmot utils/images.py preprocess_selforacle)
AUTOENCODER_INPUT = (80, 160)


@CaseStudy.register_subclass("leorover")
@dataclass
class LeoRoverCaseStudy(CaseStudy):
    title: str = "LeoRover lane keeping on taped lab circuits (MarMot paper §4.1.1)"
    fps: int = 10
    image_shape: tuple[int, int, int] = FRAME_SHAPE
    action_names: tuple[str, ...] = LeoRoverNet.action_names
    steering: str = LeoRoverNet.steering
    driving_model: str = "leorover-dnn"
    training_tracks: tuple[str, ...] = ("train-1", "train-2")
    evaluation_tracks: tuple[str, ...] = ("circuit-1", "circuit-2")
    task: str = "Follow the lane between the two tape lines."

    @property
    def world(self) -> LabWorld:
        return LabWorld(CIRCUITS, CameraConfig(width=self.image_shape[1], height=self.image_shape[0]), RoverConfig(),
                        self.fps, self.anomaly_onset_frame)

    @property
    def anomaly_kinds(self) -> dict[str, tuple[str, ...]]:
        return {"external_filter": CORRUPTIONS, "external_environmental": tuple(ENVIRONMENTAL_KINDS)}

    def paper_severities(self, kind: str, role: str) -> tuple[int, ...]:
        return PAPER_SEVERITIES.get(kind, ((), ()))[role == "non_misbehaving"]

    def driving_config(self, **changes) -> LeoRoverConfig:
        return replace(LeoRoverConfig(), **changes)

    def autoencoder_config(self, kind: str) -> SelfOracleConfig:
        h, w = self.image_shape[:2]
        return SelfOracleConfig(frame_shape=[h, w], input_shape=list(AUTOENCODER_INPUT), kind=kind)
