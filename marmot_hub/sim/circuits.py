"""Closed lab circuits: a road between two lines of coloured tape on the floor.

Geometry only (metres, world frame, x right / y up). A circuit is generated from a seeded
procedural spec so that anyone gets the same road from the same name; the renderer paints it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import ClassVar
from functools import lru_cache

import numpy as np


SPACING = 0.01  # centre-line sample spacing (m)
HALF_WIDTH = 0.35  # centre line to the inner edge of a boundary tape (m): a 0.7 m lab lane
TAPE_WIDTH = 0.05  # width of the tape (m), ordinary 48 mm tape


class ClosedLine:
    """What every closed road shares: a centre line sampled every `spacing` metres (counter-clockwise
    unless reversed), its frames, arc positions, poses and bounds. Subclasses are frozen dataclasses
    with `name`, `centre` and `direction` fields and the `tangent`, `normal`, `curvature` set here."""

    spacing: ClassVar[float]
    smoothing: ClassVar[int]  # samples averaged into the curvature

    def __post_init__(self):
        d = np.roll(self.centre, -1, 0) - np.roll(self.centre, 1, 0)
        t = d / np.linalg.norm(d, axis=1, keepdims=True)
        nxt = np.roll(t, -1, 0)
        turn = np.arcsin(np.clip(t[:, 0] * nxt[:, 1] - t[:, 1] * nxt[:, 0], -1, 1))
        object.__setattr__(self, "tangent", t)
        object.__setattr__(self, "normal", np.stack([-t[:, 1], t[:, 0]], 1))  # left of the driving direction
        window = np.ones(self.smoothing) / self.smoothing
        object.__setattr__(self, "curvature", np.convolve(np.pad(turn, self.smoothing // 2, mode="wrap"), window, "valid") / self.spacing)

    @property
    def length(self) -> float:
        return len(self.centre) * self.spacing

    def index(self, s: float) -> int:
        """The centre sample nearest to arc position s."""
        return int(round(s / self.spacing)) % len(self.centre)

    def locate(self, xy) -> tuple[float, float]:
        """Arc position s (m) of the nearest centre point and the signed lateral offset (left +)."""
        p = np.asarray(xy, dtype=np.float64)
        i = int(np.argmin(((self.centre - p) ** 2).sum(1)))
        rel = p - self.centre[i]
        along = float(rel @ self.tangent[i])
        return (i * self.spacing + along) % self.length, float(rel @ self.normal[i])

    def frame_at(self, s: float) -> tuple[np.ndarray, float]:
        """Centre point and heading of the road at arc position s."""
        i = self.index(s)
        t = self.tangent[i]
        return self.centre[i], float(np.arctan2(t[1], t[0]))

    def pose_at(self, s: float, lateral: float = 0.0, heading_offset: float = 0.0) -> np.ndarray:
        """(x, y, yaw) at arc position s, shifted sideways (left +) and turned by heading_offset."""
        c, yaw = self.frame_at(s)
        x, y = c + lateral * self.normal[self.index(s)]
        return np.array([x, y, yaw + heading_offset])

    def reversed(self):
        """The same road driven the other way round (the same road on the ground)."""
        return replace(self, centre=np.roll(self.centre[::-1], 1, 0), direction="cw" if self.direction == "ccw" else "ccw")

    def bounds(self, margin: float) -> tuple[float, float, float, float]:
        lo, hi = self.centre.min(0) - margin, self.centre.max(0) + margin
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


@dataclass(frozen=True)
class Circuit(ClosedLine):
    """A closed lab road: centre line sampled every SPACING metres, and the tape strips on the floor."""

    name: str
    centre: np.ndarray  # (N, 2) closed polyline, counter-clockwise, uniform spacing
    tapes: tuple[np.ndarray, ...]  # open polylines of tape centre lines (gaps split a line)
    half_width: float = HALF_WIDTH
    tape_width: float = TAPE_WIDTH
    direction: str = "ccw"
    tangent: np.ndarray = field(init=False, repr=False)
    normal: np.ndarray = field(init=False, repr=False)
    curvature: np.ndarray = field(init=False, repr=False)
    spacing: ClassVar[float] = SPACING
    smoothing: ClassVar[int] = 11

    @property
    def boundary(self) -> float:
        """Lateral offset of the outer edge of the tape: beyond it a wheel is out of bounds."""
        return self.half_width + self.tape_width


def resample_closed(points: np.ndarray, spacing: float = SPACING) -> np.ndarray:
    """Closed polyline resampled to uniform `spacing` by arc length, counter-clockwise."""
    closed = np.vstack([points, points[:1]])
    seg = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    s = np.concatenate([[0], np.cumsum(seg)])
    n = int(round(s[-1] / spacing))
    q = np.linspace(0, s[-1], n, endpoint=False)
    out = np.stack([np.interp(q, s, closed[:, 0]), np.interp(q, s, closed[:, 1])], 1)
    area = np.sum(out[:, 0] * np.roll(out[:, 1], -1) - np.roll(out[:, 0], -1) * out[:, 1])
    return out if area > 0 else out[::-1].copy()


def _clearance_ok(centre: np.ndarray, min_gap: float) -> bool:
    """No two parts of the road that are far apart along it come closer than min_gap."""
    sub = centre[::5]
    n = len(sub)
    dist = np.linalg.norm(sub[:, None] - sub[None], axis=2)
    idx = np.arange(n)
    along = np.abs(idx[:, None] - idx[None]) * 5 * SPACING
    along = np.minimum(along, n * 5 * SPACING - along)
    return bool(dist[along > 1.5 * min_gap].min() >= min_gap)


def _offset_tape(centre: np.ndarray, normal: np.ndarray, offset: float, gaps=()) -> list[np.ndarray]:
    """Tape polyline(s) parallel to the centre line; gaps (fractions of a lap) split it."""
    line = centre + offset * normal
    keep = np.ones(len(line), bool)
    frac = np.arange(len(line)) / len(line)
    for a, b in gaps:
        keep &= ~((frac >= a) & (frac < b))
    if keep.all():
        return [np.vstack([line, line[:1]])]
    start = int(np.argmin(keep))  # begin at a gap so that no run wraps around
    order = np.roll(np.arange(len(line)), -start)
    runs, run = [], []
    for i in order:
        if keep[i]:
            run.append(line[i])
        elif run:
            runs.append(np.array(run))
            run = []
    if run:
        runs.append(np.array(run))
    return [r for r in runs if len(r) > 1]


@dataclass(frozen=True)
class CircuitSpec:
    """How a named circuit is generated: a radial loop (seeded harmonics) or a rounded rectangle."""

    shape: str  # "radial" or "rectangle"
    seed: int = 0
    size: tuple[float, float] = (1.5, 1.5)  # mean radius / (width, height), metres
    harmonics: int = 5
    amplitude: float = 0.25
    min_radius: float = 0.55  # sharpest allowed turn (m) of a radial loop
    corner_radius: float = 0.6
    dashes: tuple[tuple[str, float, float, float], ...] = ()  # (side, from, to, period) dashed stretches
    extra_lines: tuple[tuple[float, float, float], ...] = ()  # (from, to, lateral) tape inside the road


def _radial_centre(spec: CircuitSpec) -> np.ndarray:
    """Rejection-sample seeded harmonics until the loop's turns and clearances are drivable."""
    rng = np.random.default_rng(spec.seed)
    phi = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    for _ in range(10_000):
        k = np.arange(2, spec.harmonics + 1)
        amp = rng.uniform(0, spec.amplitude, len(k)) / np.sqrt(k - 1)
        radius = spec.size[0] * (1 + np.sum(amp[:, None] * np.cos(k[:, None] * phi + rng.uniform(0, 2 * np.pi, len(k))[:, None]), 0))
        centre = resample_closed(np.stack([radius * np.cos(phi), radius * np.sin(phi)], 1))
        circuit = Circuit("probe", centre, ())
        if np.abs(circuit.curvature).max() <= 1 / spec.min_radius and _clearance_ok(centre, 1.6):
            return centre
    raise RuntimeError(f"no drivable radial loop for seed {spec.seed}")


def _rectangle_centre(spec: CircuitSpec) -> np.ndarray:
    """Four straights joined by four left-hand curves of the same radius."""
    w, h, r = spec.size[0] / 2 - spec.corner_radius, spec.size[1] / 2 - spec.corner_radius, spec.corner_radius
    corners = [(w, h, 0.0), (-w, h, np.pi / 2), (-w, -h, np.pi), (w, -h, 1.5 * np.pi)]
    pts = []
    for cx, cy, a0 in corners:
        a = np.linspace(a0, a0 + np.pi / 2, 200)
        pts.append(np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], 1))
    return resample_closed(np.vstack(pts))


def _dash_gaps(start: float, end: float, period: float) -> list[tuple[float, float]]:
    """Gaps of a dashed stretch: tape for the first 60% of every period, floor for the rest."""
    edges = np.arange(start, end, period)
    return [(a + 0.6 * period, min(a + period, end)) for a in edges]


def build_circuit(name: str, spec: CircuitSpec) -> Circuit:
    centre = _radial_centre(spec) if spec.shape == "radial" else _rectangle_centre(spec)
    probe = Circuit(name, centre, ())
    offset = HALF_WIDTH + TAPE_WIDTH / 2
    gaps = {"left": [], "right": []}
    for side, a, b, period in spec.dashes:
        gaps[side] += _dash_gaps(a, b, period)
    tapes = _offset_tape(centre, probe.normal, offset, gaps["left"]) + _offset_tape(centre, probe.normal, -offset, gaps["right"])
    for a, b, lateral in spec.extra_lines:
        i, j = int(a * len(centre)), int(b * len(centre))
        tapes.append(centre[i:j] + lateral * probe.normal[i:j])
    return Circuit(name, centre, tuple(tapes))


@lru_cache(maxsize=None)
def get_circuit(name: str, spec: CircuitSpec) -> Circuit:
    """The circuit a spec generates (once per process)."""
    return build_circuit(name, spec)
