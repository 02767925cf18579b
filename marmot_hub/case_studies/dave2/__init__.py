"""The Dave-2 case study (paper §4.1.2): NVIDIA's Dave-2 driving a car on a Udacity-style road track
at about 30 FPS, under ThirdEye's weather (Stocco et al. 2022).

The Udacity simulator is a Unity binary that cannot run here, so the case study has its own road
world (`sim/road`): a closed two-lane track around a lake, a kinematic-bicycle car, ThirdEye's drive
loop and the simulator's out-of-bounds rule (the car is put back on the road and drives on)."""

from __future__ import annotations

from dataclasses import dataclass, replace

from marmot_hub.case_studies import CaseStudy
from marmot_hub.models import Dave2Config, Dave2Net, SelfOracleConfig
from marmot_hub.models.dave2.modeling_dave2 import FRAME_SHAPE
from marmot_hub.sim.render import CameraConfig
from marmot_hub.sim.road.car import CarConfig
from marmot_hub.sim.road.track import RoadTrackSpec
from marmot_hub.sim.road.weather import WEATHER_KINDS
from marmot_hub.sim.road.world import RoadWorld

# Udacity's Track 1 is one lake track, driven both ways for training and evaluated on itself
TRACKS = {"lake": RoadTrackSpec(seed=3)}
# the centre camera: horizon near row 53 of 160 and the bonnet in the bottom rows, as ThirdEye's
# crop (rows 60..-25) expects; a clean render like Unity's, without sensor noise (noisy frames also
# cost lerobot's level-6 PNG writer 28 ms a frame instead of 5)
CAMERA = dict(hfov_deg=80.0, mount_height=1.6, mount_forward=1.0, pitch_deg=8.0, noise_std=0.0, flicker=0.0)


@CaseStudy.register_subclass("dave2")
@dataclass
class Dave2CaseStudy(CaseStudy):
    title: str = "Dave-2 lane keeping on a Udacity-style road track with weather (MarMot paper §4.1.2)"
    fps: int = 30
    image_shape: tuple[int, int, int] = FRAME_SHAPE
    action_names: tuple[str, ...] = Dave2Net.action_names
    steering: str = Dave2Net.steering
    driving_model: str = "dave2"
    training_tracks: tuple[str, ...] = ("lake",)
    evaluation_tracks: tuple[str, ...] = ("lake",)
    protocol: str = "per_oob_episode"  # SPEC §10: several OOB episodes per recording
    anomaly_onset_s: float = 0.0  # weather holds for the whole run
    task: str = "Drive the car along the middle of the road."
    side_cameras: bool = True  # training data from the centre, left and right cameras, as Udacity records it
    drives_udacity_simulator: bool = True

    @property
    def world(self) -> RoadWorld:
        camera = CameraConfig(width=self.image_shape[1], height=self.image_shape[0], **CAMERA)
        return RoadWorld(TRACKS, camera, CarConfig(), self.fps)

    @property
    def anomaly_kinds(self) -> dict[str, tuple[str, ...]]:
        return {"external_environmental": WEATHER_KINDS}

    def driving_config(self, **changes) -> Dave2Config:
        """Dave-2; its MC-dropout variant is ThirdEye's (ReLU, dropout after every hidden layer)."""
        if changes.get("mc_dropout"):
            changes.setdefault("activation", "relu")
        return replace(Dave2Config(), **changes)

    def autoencoder_config(self, kind: str) -> SelfOracleConfig:
        """ThirdEye's SelfOracle input: the whole frame resized to 80x160 RGB."""
        h, w = self.image_shape[:2]
        return SelfOracleConfig(frame_shape=[h, w], input_shape=[h // 2, w // 2], colour="rgb", kind=kind)
