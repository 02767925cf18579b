"""The expert driver of the road world: pure pursuit on the centre line, with seeded steering
perturbations for recovery data (the human drivers of Udacity's training laps weave, too)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marmot_hub.sim.drivers import SteeringPerturbations
from marmot_hub.sim.road.track import SPACING, RoadTrack


@dataclass(frozen=True)
class RoadExpertConfig:
    lookahead: float = 9.0  # m
    perturb_rate: float = 0.0  # perturbations started per second (0: a clean expert)
    perturb_steering: tuple[float, float] = (0.08, 0.25)  # added to the executed steering
    perturb_seconds: tuple[float, float] = (0.5, 1.5)
    perturb_max_cte: float = 1.8  # m; a perturbation ends once the car is this far off centre


class RoadExpert:
    def __init__(self, config: RoadExpertConfig = RoadExpertConfig()):
        self.config = config

    def reset(self, track: RoadTrack, rng: np.random.Generator, world) -> None:
        self.track, self.car, cfg = track, world.car, self.config
        self.perturbations = SteeringPerturbations(cfg.perturb_rate, cfg.perturb_steering, cfg.perturb_seconds,
                                                   cfg.perturb_max_cte, rng, world.fps)

    def command(self, pose: np.ndarray) -> float:
        """The steering that puts the car on the centre line `lookahead` metres ahead."""
        track = self.track
        s, _ = track.locate(pose[:2])
        target = track.centre[(track.index(s) + int(self.config.lookahead / SPACING)) % len(track.centre)]
        dx, dy = target - pose[:2]
        cos, sin = np.cos(pose[2]), np.sin(pose[2])
        fwd, left = cos * dx + sin * dy, -sin * dx + cos * dy
        curvature = 2 * left / max(fwd * fwd + left * left, 1e-6)
        return float(-np.degrees(np.arctan(self.car.wheelbase * curvature)) / self.car.max_steer_deg)

    def act(self, frame, pose):
        label = self.car.clip([self.command(pose)])
        offset = self.perturbations.offset(lambda: self.track.locate(pose[:2])[1])
        return label, self.car.clip(label + offset) if offset else label.copy()
