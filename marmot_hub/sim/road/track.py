"""Closed road tracks like the Udacity simulator's Track 1 ("Lake"): a two-lane road through grass
around a lake, with curves of varied radius.

Geometry only (metres, world frame, x right / y up), generated from a seeded spec so that a name
gives everyone the same road. The car drives the middle of the road, as on Udacity's track; its
cross-track error (CTE) is its distance from the centre line.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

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
class RoadTrack:
    """A closed road: centre line every SPACING metres, counter-clockwise unless reversed."""

    name: str
    centre: np.ndarray  # (N, 2)
    spec: RoadTrackSpec
    direction: str = "ccw"
    tangent: np.ndarray = field(init=False, repr=False)
    normal: np.ndarray = field(init=False, repr=False)  # left of the driving direction
    curvature: np.ndarray = field(init=False, repr=False)  # 1/m, left turns positive

    def __post_init__(self):
        d = np.roll(self.centre, -1, 0) - np.roll(self.centre, 1, 0)
        t = d / np.linalg.norm(d, axis=1, keepdims=True)
        nxt = np.roll(t, -1, 0)
        turn = np.arcsin(np.clip(t[:, 0] * nxt[:, 1] - t[:, 1] * nxt[:, 0], -1, 1))
        object.__setattr__(self, "tangent", t)
        object.__setattr__(self, "normal", np.stack([-t[:, 1], t[:, 0]], 1))
        object.__setattr__(self, "curvature", np.convolve(np.pad(turn, 4, mode="wrap"), np.ones(9) / 9, "valid") / SPACING)

    @property
    def length(self) -> float:
        return len(self.centre) * SPACING

    @property
    def half_width(self) -> float:
        return self.spec.lane_width

    @property
    def boundary(self) -> float:
        """The CTE limit of an out-of-bounds episode (OBE)."""
        return self.spec.max_cte

    def index(self, s: float) -> int:
        return int(round(s / SPACING)) % len(self.centre)

    def locate(self, xy) -> tuple[float, float]:
        """Arc position s (m) of the nearest centre point and the signed CTE (left +)."""
        p = np.asarray(xy, dtype=np.float64)
        i = int(np.argmin(((self.centre - p) ** 2).sum(1)))
        rel = p - self.centre[i]
        return (i * SPACING + float(rel @ self.tangent[i])) % self.length, float(rel @ self.normal[i])

    def frame_at(self, s: float) -> tuple[np.ndarray, float]:
        """Centre point and heading of the road at arc position s."""
        i = self.index(s)
        return self.centre[i], float(np.arctan2(self.tangent[i, 1], self.tangent[i, 0]))

    def pose_at(self, s: float, lateral: float = 0.0, heading_offset: float = 0.0) -> np.ndarray:
        c, yaw = self.frame_at(s)
        x, y = c + lateral * self.normal[self.index(s)]
        return np.array([x, y, yaw + heading_offset])

    def reversed(self) -> RoadTrack:
        """The same road driven the other way round."""
        return replace(self, centre=np.roll(self.centre[::-1], 1, 0), direction="cw" if self.direction == "ccw" else "ccw")

    def bounds(self, margin: float) -> tuple[float, float, float, float]:
        lo, hi = self.centre.min(0) - margin, self.centre.max(0) + margin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _resample(points: np.ndarray) -> np.ndarray:
    closed = np.vstack([points, points[:1]])
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    q = np.linspace(0, s[-1], int(round(s[-1] / SPACING)), endpoint=False)
    return np.stack([np.interp(q, s, closed[:, 0]), np.interp(q, s, closed[:, 1])], 1)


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
        track = RoadTrack(name, _resample(np.stack([radius * np.cos(phi), radius * np.sin(phi)], 1)), spec)
        if np.abs(track.curvature).max() <= 1 / spec.min_radius and _clear_of_itself(track.centre, 6 * spec.lane_width):
            return track
    raise RuntimeError(f"no drivable road loop for seed {spec.seed}")
