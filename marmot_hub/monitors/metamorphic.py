"""MarMot: the driving model's disagreement with itself on metamorphic follow-up frames."""

from __future__ import annotations

import numpy as np

from marmot_hub.monitors.base import Monitor, in_episode_batches
from marmot_hub.monitors.relations import MetamorphicRelation


class MetamorphicSuite:
    """Scores u = |OR(steering of source) - steering of follow-up| of several relations (SPEC §9)
    with one batched forward pass: the source frames (unless their outputs are given) and every
    relation's follow-ups. Each relation draws from its own per-episode random stream (keyed by
    its name), so neither batching nor the other relations change the noise a frame gets; the
    streams are SFC64, numpy's fastest generator, as drawing MR3's noise is most of its cost."""

    def __init__(self, model, relations: list[MetamorphicRelation]):
        self.model, self.relations = model, list(relations)

    def start_episode(self, seed: int = 0) -> None:
        self.rngs = [np.random.Generator(np.random.SFC64([seed, *r.name.encode()])) for r in self.relations]

    def score_all(self, frames: np.ndarray, outputs: np.ndarray | None = None) -> np.ndarray:
        """(N, relations) scores of consecutive frames of the current episode."""
        follow_ups = [r.transform_batch(frames, rng) for r, rng in zip(self.relations, self.rngs)]
        parts = follow_ups if outputs is not None else [frames, *follow_ups]
        batch = parts[0] if len(parts) == 1 else np.concatenate(parts)  # one relation offline: no copy
        steering = self.model.steering_index
        predicted = self.model.predict(batch)[:, steering].reshape(-1, len(frames))
        source = outputs[:, steering] if outputs is not None else predicted[0]
        follow = predicted if outputs is not None else predicted[1:]
        expected = np.stack([r.expected(source) for r in self.relations])
        return np.abs(expected - follow).T

    def score(self, frames: np.ndarray, outputs: np.ndarray | None = None, seed: int = 0,
              batch_size: int = 64) -> dict[str, np.ndarray]:
        """Offline: each relation's raw scores (N,) of a whole episode, by relation name."""
        self.start_episode(seed)
        columns = in_episode_batches(self.score_all, frames, outputs, batch_size, np.zeros((0, len(self.relations))))
        return {r.name: columns[:, i] for i, r in enumerate(self.relations)}


class MetamorphicMonitor(Monitor):
    """One metamorphic relation as a monitor (MR1..MR5, or any registered relation)."""

    def __init__(self, model, relation: MetamorphicRelation):
        self.suite, self.name = MetamorphicSuite(model, [relation]), relation.name

    def start_episode(self, seed: int = 0) -> None:
        self.suite.start_episode(seed)

    def score_batch(self, frames, outputs=None):
        return self.suite.score_all(frames, outputs)[:, 0]
