"""A complete user monitor, loadable as `tape_monitor:build` with tests/ on the path (see README, "Add a monitor")."""

import cv2
import numpy as np

from marmot_hub.monitors import Monitor, MonitorContext


class TapeCoverage(Monitor):
    """Uncertainty from how little tape the camera sees: 1 - fraction of tape-mask pixels / nominal fraction."""

    name = "TapeCoverage"

    def __init__(self, nominal_fraction: float = 0.06):
        self.nominal_fraction = nominal_fraction

    def score_batch(self, frames, outputs=None):
        masks = [cv2.inRange(cv2.cvtColor(f, cv2.COLOR_RGB2HSV), (2, 0, 36), (35, 255, 255)) for f in frames]
        return np.array([max(0.0, 1 - (m > 0).mean() / self.nominal_fraction) for m in masks])


def build(context: MonitorContext) -> Monitor:
    return TapeCoverage()


class Exploding(TapeCoverage):
    """For the error tests: a monitor whose scores turn NaN."""

    name = "Exploding"

    def score_batch(self, frames, outputs=None):
        return np.full(len(frames), np.nan)


def build_exploding(context: MonitorContext) -> Monitor:
    return Exploding()
