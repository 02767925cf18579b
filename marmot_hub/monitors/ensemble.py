"""Deep Ensemble: the standard deviation of the members' steering (paper §4.5, eq. 2)."""

import numpy as np

from marmot_hub.monitors.base import Monitor


class Ensemble(Monitor):
    name = "Ensemble"

    def __init__(self, members):
        if len(members) < 2:
            raise ValueError(f"Ensemble: needs at least 2 members, got {len(members)}")
        self.members = list(members)

    def score_batch(self, frames, outputs=None):
        steering = np.stack([m.predict(frames)[:, m.steering_index] for m in self.members])
        return steering.std(axis=0)
