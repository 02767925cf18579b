"""The Monitor API: one uncertainty score per frame, offline (a batch) or online (frame by frame).

In the spirit of pytorch-ood's `Detector`: a small abstract class with an optional `fit`, a batch
`score`, and an online form with a per-episode reset. Everything random in a monitor comes from
the episode seed given to `start_episode`, so online and offline scores of an episode agree.
"""

from __future__ import annotations

import importlib
import os
import sys
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from marmot_hub.errors import MarmotError
from marmot_hub.models.index import ModelIndex


def in_episode_batches(score, frames: np.ndarray, outputs: np.ndarray | None, batch_size: int, empty: np.ndarray) -> np.ndarray:
    """score(frames, outputs) over consecutive batches of an episode, concatenated as float64
    (`empty` for an episode without frames)."""
    parts = [score(frames[i:i + batch_size], None if outputs is None else outputs[i:i + batch_size])
             for i in range(0, len(frames), batch_size)]
    return np.concatenate(parts).astype(np.float64) if parts else empty


class Monitor(ABC):
    name: str = ""

    def fit(self, episodes: list[np.ndarray]) -> Monitor:
        """Learn from nominal episodes (lists of uint8 frames) if the monitor needs to; most do not."""
        return self

    def start_episode(self, seed: int = 0) -> None:
        """Reset per-episode state; called before the first frame of every episode."""
        self.rng = np.random.default_rng(seed)

    @abstractmethod
    def score_batch(self, frames: np.ndarray, outputs: np.ndarray | None = None) -> np.ndarray:
        """Raw scores (N,) of consecutive frames of the current episode (uint8 RGB (N, H, W, 3), the
        case study's camera frames). `outputs` are the driving model's actions for these frames, if
        already known (recorded)."""

    def score(self, frames: np.ndarray, outputs: np.ndarray | None = None, seed: int = 0, batch_size: int = 64) -> np.ndarray:
        """Offline: raw scores (N,) of a whole episode, in batches."""
        self.start_episode(seed)
        return in_episode_batches(self.score_batch, frames, outputs, batch_size, np.zeros(0))

    def score_frame(self, frame: np.ndarray, output: np.ndarray | None = None) -> float:
        """Online: the raw score of the next frame of the current episode."""
        return float(self.score_batch(frame[None], None if output is None else output[None])[0])


@dataclass
class MonitorContext:
    """Where a monitor finds its models: the run's model folder and the driving model it watches
    (None: the run's original driving model; or a mutant); companions (ensemble members,
    MC-dropout model, autoencoders) come from the model index."""

    models: Path
    driver: str | None = None

    def __post_init__(self):
        self.index = ModelIndex(self.models)
        if self.driver is None:
            self.driver = self.index.driving_model

    @property
    def group(self) -> str:
        """The driver's family: itself for the original model, its configuration for a mutant."""
        entry = self.index.entry(self.driver)
        return entry["belongs_to"] if entry["role"] == "mutant" else self.driver

    def load(self, name: str):
        from marmot_hub.models import load_model

        return load_model(Path(self.models) / name)

    def names(self, role: str, **fields) -> list[str]:
        """Models with that role (and field values) serving the driver's family."""
        return self.index.names(role, self.group, **fields)


class MonitorUnavailable(MarmotError):
    """A monitor that cannot watch this driver: the run holds no models for it (an ensemble of a
    mutant trained with one seed, MC Dropout of a mutant without its MC-dropout twin). Its scores
    are left out for that driver's drives, and the report says so."""


BUILT_IN: dict[str, callable] = {}


def register(name: str):
    """Decorator: a factory(context) -> Monitor under a monitor name."""

    def wrap(factory):
        BUILT_IN[name] = factory
        return factory

    return wrap


def build_monitor(spec: str, context: MonitorContext) -> Monitor:
    """A built-in monitor by name, or a user monitor from a `package.module:factory` string."""
    if ":" in spec:
        module_name, _, attr = spec.partition(":")
        if os.getcwd() not in sys.path:  # like uvicorn: the user's own modules import from where they run
            sys.path.insert(0, os.getcwd())
        try:
            factory = getattr(importlib.import_module(module_name), attr)
        except (ImportError, AttributeError) as exc:
            raise MarmotError(f"monitor {spec!r}: cannot import factory ({exc})") from None
    elif spec in BUILT_IN:
        factory = BUILT_IN[spec]
    else:
        raise MarmotError(f"unknown monitor {spec!r}; valid: {', '.join(BUILT_IN)} or package.module:factory")
    monitor = factory(context)
    if not isinstance(monitor, Monitor) or not monitor.name:
        raise MarmotError(f"monitor {spec!r}: the factory must return a Monitor with a name")
    return monitor


def checked_scores(name: str, scores: np.ndarray, frames: int, episode: str) -> np.ndarray:
    """Scores of one episode by the monitor `name`, or a clear error naming monitor and episode
    (NaN is never written)."""
    scores = np.asarray(scores, dtype=np.float64)
    if scores.shape != (frames,):
        raise MarmotError(f"monitor {name}, episode {episode}: {scores.shape} scores for {frames} frames")
    if not np.isfinite(scores).all():
        bad = int(np.flatnonzero(~np.isfinite(scores))[0])
        raise MarmotError(f"monitor {name}, episode {episode}: non-finite score at frame {bad}")
    return scores
