"""MarMot: the driving model's disagreement with itself on metamorphic follow-up frames."""

from __future__ import annotations

import numpy as np

from marmot_hub.monitors.base import Monitor
from marmot_hub.monitors.relations import MetamorphicRelation


class MetamorphicMonitor(Monitor):
    """Score u = |OR(steering of source) - steering of follow-up| for each relation (SPEC §9).

    The source frame and every relation's follow-up go through the model in one batched forward
    pass. Each relation draws from its own per-episode random stream (keyed by its name), so
    neither batching nor the other relations change the noise a frame gets.
    """

    def __init__(self, model, relations: list[MetamorphicRelation]):
        self.model, self.relations = model, list(relations)
        self.name = "+".join(r.name for r in self.relations)

    def start_episode(self, seed: int = 0) -> None:
        self.rngs = [np.random.default_rng([seed, *r.name.encode()]) for r in self.relations]

    def score_all(self, frames: np.ndarray, outputs: np.ndarray | None = None) -> np.ndarray:
        """(N, relations) scores."""
        follow_ups = [r.transform_batch(frames, rng) for r, rng in zip(self.relations, self.rngs)]
        batch = np.concatenate(follow_ups if outputs is not None else [frames, *follow_ups])
        predicted = self.model.predict(batch)[:, 1].reshape(-1, len(frames))
        source = outputs[:, 1] if outputs is not None else predicted[0]
        follow = predicted if outputs is not None else predicted[1:]
        expected = np.stack([r.expected(source) for r in self.relations])
        return np.abs(expected - follow).T

    def score_batch(self, frames, outputs=None):
        """(N,) for one relation; (N, relations) for several, one column per relation."""
        scores = self.score_all(frames, outputs)
        return scores[:, 0] if len(self.relations) == 1 else scores
