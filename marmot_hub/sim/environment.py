"""External environmental anomalies: things changed in the world, not filters on the image.

Each is placed at a lap position (fraction of the lap, in the driving direction) with an
intensity in [0, 1] and edits the floor (tape covered, extra tape, light) or adds an object.
The camera then sees it through the same perspective rendering as the road itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from marmot_hub.errors import MarmotError, unknown
from marmot_hub.sim.circuits import SPACING, Circuit
from marmot_hub.sim.render import PX_PER_M, TAPE_RGB, Box, Floor

VIEW_AHEAD = 1.2  # m: the camera sees this far along the road, so an anomaly counts from there


@dataclass(frozen=True)
class Placement:
    """Where an anomaly lies: the road samples it spans, which side, the boundary geometry there."""

    circuit: Circuit
    idx: np.ndarray  # centre-line samples it spans
    centre: np.ndarray
    normal: np.ndarray
    sign: float  # +1: left of the driving direction, -1: right
    edge: float  # lateral offset of the boundary tapes' centre lines
    cover: float  # width of a paper strip covering a tape


@dataclass(frozen=True)
class EnvironmentalKind:
    """A registered kind: how it edits the floor (returning any objects it adds) and how many
    metres of road it spans at an intensity."""

    name: str
    apply: Callable[[EnvironmentalAnomaly, Placement, Floor], tuple[Box, ...]]
    length: Callable[[float], float]
    sided: bool = True  # whether its side (left/right boundary) matters


ENVIRONMENTAL_KINDS: dict[str, EnvironmentalKind] = {}


def environmental(name: str, length: Callable[[float], float] = lambda intensity: 0.4, sided: bool = True):
    """Decorator registering apply(anomaly, placement, floor) -> boxes as an environmental kind."""

    def wrap(apply):
        ENVIRONMENTAL_KINDS[name] = EnvironmentalKind(name, apply, length, sided)
        return apply

    return wrap


def placement_position(circuit: Circuit, length: float, placement: str) -> float:
    """Lap fraction where an anomaly of `length` metres lies so that the road the rover drives
    while it sees it (from VIEW_AHEAD before it to its end) is the circuit's sharpest curve
    (placement "curve") or its straightest stretch ("straight")."""
    window = max(1, int((length + VIEW_AHEAD) / SPACING))
    bend = np.convolve(np.pad(np.abs(circuit.curvature), (0, window), mode="wrap"), np.ones(window) / window, "valid")
    start = int(np.argmax(bend) if placement == "curve" else np.argmin(bend)) % len(circuit.curvature)
    return round((start * SPACING + VIEW_AHEAD) / circuit.length % 1.0, 3)


@dataclass(frozen=True)
class EnvironmentalAnomaly:
    kind: str
    position: float = 0.3  # lap fraction where it starts
    intensity: float = 1.0
    side: str = "left"  # which boundary it concerns (left/right of the driving direction)

    def __post_init__(self):
        if self.kind not in ENVIRONMENTAL_KINDS:
            raise unknown("environmental anomaly", self.kind, ENVIRONMENTAL_KINDS)
        if not 0.0 <= self.intensity <= 1.0 or self.side not in ("left", "right"):
            raise MarmotError(f"{self.kind}: intensity must be in [0, 1] and side left/right, got {self.intensity}, {self.side!r}")

    @property
    def length(self) -> float:
        """Metres of road it spans."""
        return ENVIRONMENTAL_KINDS[self.kind].length(self.intensity)

    def active_range(self, circuit: Circuit) -> tuple[float, float]:
        """Arc positions (s_from, s_to) where the rover can see it (may wrap past the lap's end)."""
        start = self.position * circuit.length
        return start - VIEW_AHEAD, start + self.length

    def apply(self, circuit: Circuit, floor: Floor) -> tuple[Box, ...]:
        """Edit the floor in place; return any objects it puts in the world."""
        idx = (int(self.position * circuit.length / SPACING) + np.arange(int(self.length / SPACING))) % len(circuit.centre)
        placement = Placement(circuit, idx, circuit.centre[idx], circuit.normal[idx], 1.0 if self.side == "left" else -1.0,
                              circuit.half_width + circuit.tape_width / 2, circuit.tape_width * 2.2)  # paper wider than tape
        return ENVIRONMENTAL_KINDS[self.kind].apply(self, placement, floor) or ()


def _cover_tapes(p: Placement, floor: Floor, sides) -> None:
    for side in sides:
        floor.map.polyline(floor.albedo, p.centre + side * p.edge * p.normal, _floor_color(floor), p.cover)


@environmental("cover_single_line", length=lambda intensity: 0.4 + 1.2 * intensity)
def cover_single_line(anomaly, p, floor):
    """Paper strips over the boundary tape on one side."""
    _cover_tapes(p, floor, [p.sign])


@environmental("cover_both_lines", length=lambda intensity: 0.4 + 1.2 * intensity, sided=False)
def cover_both_lines(anomaly, p, floor):
    """Paper strips over both boundary tapes."""
    _cover_tapes(p, floor, [1.0, -1.0])


@environmental("flashlight")
def flashlight(anomaly, p, floor):
    """Someone shines a torch on the line ahead."""
    mid = len(p.centre) // 2
    px = floor.map.to_px(p.centre[mid] + p.sign * p.edge * p.normal[mid])
    h, w = floor.light.shape
    yy, xx = np.ogrid[0:h, 0:w]
    radius = (0.06 + 0.1 * anomaly.intensity) * PX_PER_M
    floor.light += (0.6 + 2.0 * anomaly.intensity) * np.exp(-((yy - px[1]) ** 2 + (xx - px[0]) ** 2) / (2 * radius**2)).astype(np.float32)


@environmental("fork", length=lambda intensity: 1.5)
def fork(anomaly, p, floor):
    """A branch road leaves towards the anomaly's side at an angle."""
    angle = np.radians(40 - 20 * anomaly.intensity)
    t0 = p.circuit.tangent[p.idx[0]]
    rot = np.array([[np.cos(p.sign * angle), -np.sin(p.sign * angle)], [np.sin(p.sign * angle), np.cos(p.sign * angle)]])
    direction = rot @ t0
    gap = min(2 * p.edge / np.sin(angle), anomaly.length)
    opening = p.centre[: int(gap / SPACING)] + p.sign * p.edge * p.normal[: int(gap / SPACING)]
    floor.map.polyline(floor.albedo, opening, _floor_color(floor), p.cover)
    for start in (opening[0], opening[-1]):
        floor.map.polyline(floor.albedo, np.array([start, start + 1.5 * direction]), TAPE_RGB, p.circuit.tape_width)


@environmental("intersection", length=lambda intensity: 0.8, sided=False)
def intersection(anomaly, p, floor):
    """A crossing road: both boundary tapes interrupted, its four boundary lines leave the road."""
    _cover_tapes(p, floor, [1.0, -1.0])
    reach = 0.4 + 1.0 * anomaly.intensity
    for k in (0, -1):
        across = p.normal[k]
        for side in (1.0, -1.0):
            base = p.centre[k] + side * p.edge * p.normal[k]
            floor.map.polyline(floor.albedo, np.array([base, base + side * reach * across]), TAPE_RGB, p.circuit.tape_width)


@environmental("darkening", length=lambda intensity: 0.8 + 1.5 * intensity, sided=False)
def darkening(anomaly, p, floor):
    """Lights off over a stretch of the lab."""
    dist = floor.map.distance_to(p.centre)
    floor.light *= 1 - 0.85 * anomaly.intensity * np.clip(1.5 - dist, 0, 1)


@environmental("obstacle")
def obstacle(anomaly, p, floor):
    """A cardboard box standing on one side of the road."""
    size = 0.18 + 0.17 * anomaly.intensity
    k = len(p.centre) // 2
    where = p.centre[k] + p.sign * (p.circuit.half_width - size / 2) * p.normal[k]
    floor.light *= 1 - 0.35 * np.clip(1 - floor.map.distance_to(np.array([where, where + 1e-3])) / size, 0, 1)
    yaw = float(np.arctan2(p.circuit.tangent[p.idx[k]][1], p.circuit.tangent[p.idx[k]][0]))
    return (Box((float(where[0]), float(where[1])), yaw, (size, size, 0.8 * size), (170, 122, 72)),)



def _floor_color(floor: Floor) -> tuple[float, float, float]:
    return tuple(float(v) for v in np.median(floor.albedo[::16, ::16].reshape(-1, 3), 0))


def parse_environmental(text: str) -> EnvironmentalAnomaly:
    """`kind[:intensity[:position[:side]]]`, e.g. `fork:0.8:0.4:right`."""
    parts = text.split(":")
    try:
        values = [float(p) for p in parts[1:3]]
    except ValueError:
        raise MarmotError(f"environmental anomaly {text!r}: expected kind[:intensity[:position[:side]]] with numbers") from None
    kwargs = dict(zip(("intensity", "position"), values))
    if len(parts) > 3:
        kwargs["side"] = parts[3]
    return EnvironmentalAnomaly(parts[0], **kwargs)
