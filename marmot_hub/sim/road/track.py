"""Closed road tracks like the Udacity simulator's Track 1 ("Lake"): a two-lane road through grass
around a lake, with curves of varied radius.

Geometry only (metres, world frame, x right / y up), generated from a seeded spec so that a name
gives everyone the same road. The car drives the middle of the road, as on Udacity's track; its
cross-track error (CTE) is its distance from the centre line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar
from functools import lru_cache

import numpy as np

from marmot_hub.sim.circuits import ClosedLine, resample_closed

SPACING = 0.5  # centre-line sample spacing (m)


@dataclass(frozen=True)
class RoadTrackSpec:
    """A seeded loop: mean radius plus random harmonics, rejected until its curves are drivable."""

    seed: int = 0
    radius: float = 80.0  # mean radius (m)
    harmonics: int = 5
    amplitude: float = 0.3
    min_radius: float = 18.0  # sharpest allowed curve (m)
    lane_width: float = 4.0  # two lanes
    max_cte: float = 3.0  # ThirdEye's MAX_CTE_ERROR: beyond it the car is out of bounds
    kerb_curvature: float = 1 / 45  # curves sharper than this get red/white kerbs


@dataclass(frozen=True)
class RoadTrack(ClosedLine):
    """A closed road: centre line every SPACING metres, counter-clockwise unless reversed."""

    name: str
    centre: np.ndarray  # (N, 2)
    spec: RoadTrackSpec
    direction: str = "ccw"
    tangent: np.ndarray = field(init=False, repr=False)
    normal: np.ndarray = field(init=False, repr=False)
    curvature: np.ndarray = field(init=False, repr=False)
    spacing: ClassVar[float] = SPACING
    smoothing: ClassVar[int] = 9

    @property
    def boundary(self) -> float:
        """The CTE limit of an out-of-bounds episode (OBE)."""
        return self.spec.max_cte


def _clear_of_itself(centre: np.ndarray, gap: float) -> bool:
    """No two stretches that are far apart along the road come closer than `gap`."""
    sub = centre[::4]
    n = len(sub)
    dist = np.linalg.norm(sub[:, None] - sub[None], axis=2)
    along = np.abs(np.arange(n)[:, None] - np.arange(n)[None]) * 4 * SPACING
    along = np.minimum(along, n * 4 * SPACING - along)
    return bool(dist[along > 2 * gap].min() >= gap)


@lru_cache(maxsize=None)
def get_track(name: str, spec: RoadTrackSpec) -> RoadTrack:
    """The track a spec generates (once per process)."""
    rng = np.random.default_rng(spec.seed)
    phi = np.linspace(0, 2 * np.pi, 3000, endpoint=False)
    k = np.arange(2, spec.harmonics + 1)
    for _ in range(10_000):
        amp = rng.uniform(0, spec.amplitude, len(k)) / np.sqrt(k - 1)
        phase = rng.uniform(0, 2 * np.pi, len(k))
        radius = spec.radius * (1 + np.sum(amp[:, None] * np.cos(k[:, None] * phi + phase[:, None]), 0))
        track = RoadTrack(name, resample_closed(np.stack([radius * np.cos(phi), radius * np.sin(phi)], 1), SPACING), spec)
        if np.abs(track.curvature).max() <= 1 / spec.min_radius and _clear_of_itself(track.centre, 6 * spec.lane_width):
            return track
    raise RuntimeError(f"no drivable road loop for seed {spec.seed}")
