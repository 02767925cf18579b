"""A supervised drive: the model drives, a live monitor watches it, a safety action reacts."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marmot_hub.monitors import LiveMonitor
from marmot_hub.supervision.actions import Control, SafetyAction


@dataclass(frozen=True)
class RecordedPrefix:
    """The first `frames` frames of a recorded drive: its commands and the monitor's raw scores.
    Up to the frame a safety action first takes effect, a supervised drive is the recorded one
    frame for frame (same seed, same commands), so a supervisor given this prefix computes only
    what changes. From there the monitor's random stream restarts from `seed`."""

    frames: int
    actions: np.ndarray
    scores: np.ndarray
    seed: int


class SupervisedDriver:
    """The model drives; the monitor scores every frame with the model's command (also while the
    expert has the wheel, in shadow); the action's control caps the speed (`speed_cap`, which the
    world applies) or hands the wheel to the expert."""

    def __init__(self, model_driver, expert, monitor: LiveMonitor, action: SafetyAction, seed: int,
                 prefix: RecordedPrefix | None = None):
        self.model, self.expert, self.monitor, self.action = model_driver, expert, monitor, action
        self.seed, self.prefix = seed, prefix

    def reset(self, circuit, rng, world) -> None:
        self.model.reset(circuit, rng, world)
        self.expert.reset(circuit, rng, world)
        self.clip = world.clip_command
        self.monitor.start_episode(self.seed)
        self.action.start_episode()
        self.speed_cap = 1.0
        self.alarms: list[bool] = []
        self.controls: list[Control] = []  # per frame, for the drive's accounting

    def act(self, frame, pose):
        t, prefix = len(self.alarms), self.prefix
        if prefix is not None and t < prefix.frames:
            label = prefix.actions[t]
            _, _, alarm = self.monitor.push(float(prefix.scores[t]))
        else:
            if prefix is not None and t == prefix.frames:
                self.monitor.reseed(prefix.seed)
            label, _ = self.model.act(frame, pose)
            _, _, alarm = self.monitor.step(frame, label)
        control = self.action.step(alarm)
        self.speed_cap = control.speed_cap
        self.alarms.append(alarm)
        self.controls.append(control)
        if control.expert:
            return self.expert.act(frame, pose)
        return label, self.clip(label)
