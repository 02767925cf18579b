"""A monitor on the rover: filter and threshold online, call back on alarm (e.g. slow down, stop)."""

from __future__ import annotations

from collections import deque
from typing import Callable

import numpy as np

from marmot_hub.monitors.base import Monitor


class LiveMonitor:
    def __init__(self, monitor: Monitor, threshold: float, k: int = 10, on_alarm: Callable[[int, float], None] | None = None):
        self.monitor, self.threshold, self.k, self.on_alarm = monitor, threshold, k, on_alarm
        self._weights = 1.0 / np.arange(1, k + 1)

    def start_episode(self, seed: int = 0) -> None:
        self.monitor.start_episode(seed)
        self._recent, self.frame = deque(maxlen=self.k), 0

    def reseed(self, seed: int) -> None:
        """Restart the monitor's random stream mid-episode (the filter's window is kept)."""
        self.monitor.start_episode(seed)

    def step(self, frame: np.ndarray, output: np.ndarray | None = None) -> tuple[float, float, bool]:
        """(raw score, filtered score, alarm) of the next frame; calls on_alarm(frame index, filtered) on alarm."""
        return self.push(self.monitor.score_frame(frame, output))

    def push(self, score: float) -> tuple[float, float, bool]:
        """`step` for a frame whose raw score is already known (a recorded drive's)."""
        self._recent.appendleft(score)
        filtered = float(np.dot(self._weights[: len(self._recent)], self._recent) / self._weights.sum())
        alarm = filtered > self.threshold
        if alarm and self.on_alarm is not None:
            self.on_alarm(self.frame, filtered)
        self.frame += 1
        return score, filtered, alarm
