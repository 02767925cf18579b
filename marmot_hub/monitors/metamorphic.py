"""MarMot: the driving model's disagreement with itself on metamorphic follow-up frames."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from marmot_hub.models.hub import INFERENCE_BATCH
from marmot_hub.monitors.base import Monitor, in_episode_batches
from marmot_hub.monitors.relations import MetamorphicRelation

STREAM_FRAMES = 32  # frames per random stream: a batch's streams are transformed in parallel
PARALLEL_FRAMES = 8  # smaller batches (online) transform in the caller's thread: a hand-off costs more


class MetamorphicSuite:
    """Scores u = |OR(steering of source) - steering of follow-up| of several relations (SPEC §9)
    with one batched forward pass: the source frames (unless their outputs are given) and every
    relation's follow-ups. Each relation draws from its own random streams, one per block of
    STREAM_FRAMES frames of the episode (keyed by episode seed, block and relation name), so neither
    batching nor the other relations change the noise a frame gets, and a batch's blocks are
    transformed on as many threads as torch uses (the transforms' OpenCV and numpy calls release
    the GIL; MR3's noise draw is one thread's work per block). The streams are SFC64, numpy's
    fastest generator. A relation that reads only nearby rows (`row_reach`) transforms only the
    rows the model reads (Dave-2 keeps rows 60..135): the model sees the same follow-up."""

    def __init__(self, model, relations: list[MetamorphicRelation]):
        self.model, self.relations = model, list(relations)
        self.pool, self.buffers = None, {}

    def start_episode(self, seed: int = 0) -> None:
        self.seed, self.position, self.streams = seed, 0, {}

    def _stream(self, relation: MetamorphicRelation, block: int) -> np.random.Generator:
        """The relation's generator for one block; a block's draws continue across batches."""
        current = self.streams.get(relation.name)
        if current is None or current[0] != block:
            current = self.streams[relation.name] = (block, np.random.Generator(np.random.SFC64([self.seed, block, *relation.name.encode()])))
        return current[1]

    def _rows(self, relation: MetamorphicRelation, height: int) -> tuple[int, int, int, int]:
        """(read from, read to, write from, write to): the frame rows a relation's transform needs
        to produce the rows the model reads, and those rows."""
        if self.model.input_rows is None or relation.row_reach is None:
            return 0, height, 0, height
        top, bottom = self.model.input_rows
        return max(0, top - relation.row_reach), min(height, bottom + relation.row_reach), top, bottom

    def _follow_ups(self, frames: np.ndarray) -> list[np.ndarray]:
        """Every relation's follow-ups of `frames`, relation after relation, as arrays of consecutive
        frames (one per block). A relation transformed on the model's rows only has them put in a
        kept full-frame buffer (a fresh array costs its page faults), the other rows black."""
        start, end = self.position, self.position + len(frames)
        edges = [start, *range((start // STREAM_FRAMES + 1) * STREAM_FRAMES, end, STREAM_FRAMES), end]
        tasks = [(i, j, relation, self._stream(relation, a // STREAM_FRAMES), a - start, b - start)
                 for i, relation in enumerate(self.relations) for j, (a, b) in enumerate(zip(edges, edges[1:]))]

        def transform(task):
            i, j, relation, rng, a, b = task
            read_from, read_to, top, bottom = self._rows(relation, frames.shape[1])
            out = relation.transform_batch(np.ascontiguousarray(frames[a:b, read_from:read_to]), rng)
            if (read_from, read_to) == (0, frames.shape[1]):
                return out
            full = self.buffers.get((i, j))
            if full is None or full.shape != (b - a, *frames.shape[1:]):
                full = self.buffers[i, j] = np.zeros((b - a, *frames.shape[1:]), frames.dtype)
            full[:, top:bottom] = out[:, top - read_from:bottom - read_from]
            return full

        self.position = end
        if len(frames) < PARALLEL_FRAMES or len(tasks) == 1:
            return list(map(transform, tasks))
        if self.pool is None:
            self.pool = ThreadPoolExecutor(torch.get_num_threads(), thread_name_prefix="mr")
        return list(self.pool.map(transform, tasks))

    def _predict(self, parts: list[np.ndarray]) -> np.ndarray:
        """The model's outputs for consecutive arrays of frames, passed in batches of at most
        INFERENCE_BATCH frames: small arrays are joined (the online frame and its follow-ups go in
        one pass), large ones go as they are (no copy)."""
        groups, size = [[]], 0
        for part in parts:
            if groups[-1] and size + len(part) > INFERENCE_BATCH:
                groups.append([])
                size = 0
            groups[-1].append(part)
            size += len(part)
        return np.concatenate([self.model.predict(g[0] if len(g) == 1 else np.concatenate(g)) for g in groups])

    def score_all(self, frames: np.ndarray, outputs: np.ndarray | None = None) -> np.ndarray:
        """(N, relations) scores of consecutive frames of the current episode."""
        source_given = outputs is not None
        parts = self._follow_ups(frames)
        steering = self.model.steering_index
        predicted = self._predict(parts if source_given else [frames, *parts])[:, steering].reshape(-1, len(frames))
        source = outputs[:, steering] if source_given else predicted[0]
        follow = predicted if source_given else predicted[1:]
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
