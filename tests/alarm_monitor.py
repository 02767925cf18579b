"""Hand-made monitors for the supervision tests: scores known in advance, so alarms come at known frames."""

import numpy as np

from marmot_hub.monitors import Monitor


class AlarmAt(Monitor):
    """Scores 1 on frames [start, stop) of every episode and 0 elsewhere."""

    name = "AlarmAt"

    def __init__(self, start: int, stop: int):
        self.start, self.stop = start, stop

    def start_episode(self, seed=0):
        super().start_episode(seed)
        self.frame = 0

    def score_batch(self, frames, outputs=None):
        index = self.frame + np.arange(len(frames))
        self.frame += len(frames)
        return ((index >= self.start) & (index < self.stop)).astype(np.float64)


class NeverAlarms(AlarmAt):
    name = "NeverAlarms"


def never(context):
    return NeverAlarms(0, 0)
