"""Safety actions: what the vehicle does when its monitor alarms, a registry like the monitors'.

An action is a small state machine fed one alarm bit per frame. It answers that frame's control:
a speed cap (a fraction of the vehicle's top speed; 0 is a safe stop, which ends the drive) and
whether the fallback driver (the case study's expert) has the wheel. The vehicle reacts `latency`
frames after an alarm (perception-to-actuation delay), and hold times are in seconds.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass

from marmot_hub.errors import MarmotError, unknown


@dataclass(frozen=True)
class Control:
    speed_cap: float = 1.0
    expert: bool = False


FREE = Control()
ACTIONS: dict[str, type[SafetyAction]] = {}


def register_action(name: str):
    """Class decorator: a SafetyAction under its name."""

    def wrap(cls):
        cls.name = name
        ACTIONS[name] = cls
        return cls

    return wrap


class SafetyAction(ABC):
    name = ""
    final = False  # once in effect, nothing the monitor says later changes it

    def __init__(self, latency: int, fps: int):
        if latency < 0:
            raise MarmotError(f"latency: expected frames >= 0, got {latency}")
        self.latency, self.fps = latency, fps

    def start_episode(self) -> None:
        self._delayed = deque([False] * self.latency)
        self._was_active, self._frame, self.effect_frames = False, 0, []

    def step(self, alarm: bool) -> Control:
        """The control of the next frame, given whether the monitor alarms on it."""
        self._delayed.append(alarm)
        control = self.react(self._delayed.popleft())
        active = control != FREE
        if active and not self._was_active:
            self.effect_frames.append(self._frame)
        self._was_active, self._frame = active, self._frame + 1
        return control

    @property
    def interventions(self) -> int:
        """How many times the action took effect in this episode."""
        return len(self.effect_frames)

    @abstractmethod
    def react(self, alarm: bool) -> Control:
        """The control for an alarm bit as the vehicle sees it (`latency` frames late)."""


class _Held(SafetyAction):
    """An effect kept for `hold_s` after its trigger."""

    hold_s = 1.0

    def start_episode(self) -> None:
        super().start_episode()
        self._left = 0

    @property
    def hold_frames(self) -> int:
        return max(1, int(round(self.hold_s * self.fps)))


@register_action("slow")
class Slow(_Held):
    """Cap the speed to `fraction` of the top speed until the filtered score has stayed below the
    threshold for `hold_s`."""

    fraction, hold_s = 0.5, 1.0

    def react(self, alarm):
        if alarm:
            self._left = self.hold_frames
        if self._left:
            self._left -= 1
            return Control(speed_cap=self.fraction)
        return FREE


@register_action("stop")
class Stop(SafetyAction):
    """A safe stop: brake to a standstill; the drive ends there (`stopped`)."""

    final = True

    def start_episode(self) -> None:
        super().start_episode()
        self._stopping = False

    def react(self, alarm):
        self._stopping = self._stopping or alarm
        return Control(speed_cap=0.0) if self._stopping else FREE


@register_action("handover")
class Handover(_Held):
    """The expert drives for `hold_s`, then control returns to the model (a later alarm hands over again)."""

    hold_s = 3.0

    def react(self, alarm):
        if alarm and not self._left:
            self._left = self.hold_frames
        if self._left:
            self._left -= 1
            return Control(expert=True)
        return FREE


def build_action(name: str, latency: int, fps: int) -> SafetyAction:
    if name not in ACTIONS:
        raise unknown("safety action", name, ACTIONS)
    return ACTIONS[name](latency, fps)
