"""Who drives: an expert that knows the road (pure pursuit), or any model from frame to command.

A driver returns two commands per frame: the one recorded as the label and the one executed.
They differ only for the perturbed expert, which drifts off the centre now and then the way a
remote-control driver does and is labelled with the expert's correction, so that training data
also covers off-centre states and their recoveries.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from marmot_hub.sim.circuits import SPACING, Circuit


class Driver(Protocol):
    """A driver may also set `speed_cap` (a fraction of the vehicle's top speed, read every frame;
    0 brings it to a safe stop, which ends the drive): what a supervisor's safety action does.
    Drivers without it drive uncapped."""

    def reset(self, circuit: Circuit, rng: np.random.Generator, world) -> None:
        """Before the first frame: the circuit as driven, the episode's generator and its LabWorld."""

    def act(self, frame: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(label, executed) commands, each float32 (linear, angular)."""


@dataclass(frozen=True)
class ExpertConfig:
    """Pure pursuit on the centre line, slowing for the sharpest curvature just ahead."""

    lookahead: float = 0.35  # m
    cruise: float = 0.36  # m/s on straights
    slow_down: float = 0.4  # speed divided by 1 + slow_down * |curvature| ahead (1/m)
    preview: float = 0.6  # m of road ahead whose curvature sets the speed
    perturb_rate: float = 0.0  # perturbations started per second (0: a clean expert)
    perturb_angular: tuple[float, float] = (0.4, 1.0)  # rad/s added to the executed steering
    perturb_seconds: tuple[float, float] = (0.5, 1.5)
    perturb_max_offset: float = 0.22  # m; a perturbation ends once the rover is this far off centre


class SteeringPerturbations:
    """Seeded perturbations of an expert's executed steering, for recovery data: started at `rate`
    per second, each of a `magnitude` drawn from a range (either sign) for a drawn number of
    `seconds`, ended early once the vehicle is `max_offset` off the centre line."""

    def __init__(self, rate: float, magnitude: tuple[float, float], seconds: tuple[float, float], max_offset: float,
                 rng: np.random.Generator, fps: int):
        self.rate, self.magnitude, self.seconds, self.max_offset = rate, magnitude, seconds, max_offset
        self.rng, self.fps = rng, fps
        self._offset, self._left = 0.0, 0

    def offset(self, lateral: Callable[[], float]) -> float:
        """The steering to add this frame (0.0 when none runs); `lateral()` gives the offset from centre."""
        if self.rate <= 0:
            return 0.0
        if self._left == 0 and self.rng.random() < self.rate * (1 / self.fps):
            self._offset = self.rng.choice([-1, 1]) * self.rng.uniform(*self.magnitude)
            self._left = int(self.rng.uniform(*self.seconds) * self.fps)
        if self._left > 0:
            if abs(lateral()) > self.max_offset:
                self._left = 0
            else:
                self._left -= 1
                return self._offset
        return 0.0


class Expert:
    """The expert driver; with perturb_rate > 0 it also injects seeded steering perturbations."""

    def __init__(self, config: ExpertConfig = ExpertConfig()):
        self.config = config

    def reset(self, circuit: Circuit, rng: np.random.Generator, world) -> None:
        self.circuit, self.rover, cfg = circuit, world.rover, self.config
        self.perturbations = SteeringPerturbations(cfg.perturb_rate, cfg.perturb_angular, cfg.perturb_seconds,
                                                   cfg.perturb_max_offset, rng, world.fps)

    def command(self, pose: np.ndarray) -> np.ndarray:
        """The expert's (linear, angular) at pose."""
        c, cfg = self.circuit, self.config
        s, lateral = c.locate(pose[:2])
        n = len(c.centre)
        i = int(round(s / SPACING))
        target = c.centre[(i + int(cfg.lookahead / SPACING)) % n]
        dx, dy = target - pose[:2]
        cos, sin = np.cos(pose[2]), np.sin(pose[2])
        fwd, left = cos * dx + sin * dy, -sin * dx + cos * dy
        curvature = 2 * left / max(fwd * fwd + left * left, 1e-6)
        ahead = np.abs(c.curvature[(i + np.arange(int(cfg.preview / SPACING))) % n]).max()
        linear = cfg.cruise / (1 + cfg.slow_down * ahead)
        angular = linear * curvature
        if abs(angular) > self.rover.max_angular:  # keep the arc, slow down
            linear *= self.rover.max_angular / abs(angular)
            angular = np.sign(angular) * self.rover.max_angular
        return np.array(self.rover.clip(linear, angular), np.float32)

    def act(self, frame, pose):
        label = self.command(pose)
        executed = label.copy()
        offset = self.perturbations.offset(lambda: self.circuit.locate(pose[:2])[1])
        if offset:
            executed[1] = np.float32(self.rover.clip(executed[0], executed[1] + offset)[1])
        return label, executed


def frame_by_frame(model) -> Callable[[np.ndarray], np.ndarray]:
    """A model's batched `predict` as the one-frame callable a ModelDriver drives with."""
    return lambda frame: model.predict(frame[None])[0]


class ModelDriver:
    """Drives with any callable from an RGB camera frame (H, W, 3) uint8 to (linear, angular)."""

    def __init__(self, model: Callable[[np.ndarray], np.ndarray]):
        self.model = model

    def reset(self, circuit: Circuit, rng: np.random.Generator, world) -> None:
        self.clip = world.clip_command

    def act(self, frame, pose):
        out = np.asarray(self.model(frame), np.float32).reshape(-1)
        if not np.isfinite(out).all():
            raise ValueError(f"driving model returned a non-finite command {out.tolist()}")
        return out, self.clip(out)
