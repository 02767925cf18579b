"""External environmental anomalies: things changed in the world, not filters on the image.

Each is placed at a lap position (fraction of the lap, in the driving direction) with an
intensity in [0, 1] and edits the floor (tape covered, extra tape, light) or adds an object.
The camera then sees it through the same perspective rendering as the road itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marmot_hub.errors import MarmotError, unknown
from marmot_hub.sim.circuits import SPACING, Circuit
from marmot_hub.sim.render import PX_PER_M, TAPE_RGB, Box, Floor

ENVIRONMENTAL = ("cover_single_line", "cover_both_lines", "flashlight", "fork", "intersection", "darkening", "obstacle")
VIEW_AHEAD = 1.2  # m: the camera sees this far along the road, so an anomaly counts from there


@dataclass(frozen=True)
class EnvironmentalAnomaly:
    kind: str
    position: float = 0.3  # lap fraction where it starts
    intensity: float = 1.0
    side: str = "left"  # which boundary it concerns (left/right of the driving direction)

    def __post_init__(self):
        if self.kind not in ENVIRONMENTAL:
            raise unknown("environmental anomaly", self.kind, ENVIRONMENTAL)
        if not 0.0 <= self.intensity <= 1.0 or self.side not in ("left", "right"):
            raise MarmotError(f"{self.kind}: intensity must be in [0, 1] and side left/right, got {self.intensity}, {self.side!r}")

    @property
    def length(self) -> float:
        """Metres of road it spans."""
        return {"cover_single_line": 0.4 + 1.2 * self.intensity, "cover_both_lines": 0.4 + 1.2 * self.intensity,
                "darkening": 0.8 + 1.5 * self.intensity, "fork": 1.5, "intersection": 0.8}.get(self.kind, 0.4)

    def active_range(self, circuit: Circuit) -> tuple[float, float]:
        """Arc positions (s_from, s_to) where the rover can see it (may wrap past the lap's end)."""
        start = self.position * circuit.length
        return start - VIEW_AHEAD, start + self.length

    def apply(self, circuit: Circuit, floor: Floor) -> tuple[Box, ...]:
        """Edit the floor in place; return any objects it puts in the world."""
        sign = 1.0 if self.side == "left" else -1.0
        idx = (int(self.position * circuit.length / SPACING) + np.arange(int(self.length / SPACING))) % len(circuit.centre)
        centre, normal = circuit.centre[idx], circuit.normal[idx]
        edge = circuit.half_width + circuit.tape_width / 2
        cover = circuit.tape_width * 2.2  # paper strips wider than the tape

        if self.kind in ("cover_single_line", "cover_both_lines", "intersection"):
            sides = [sign] if self.kind == "cover_single_line" else [1.0, -1.0]
            for side in sides:
                floor.map.polyline(floor.albedo, centre + side * edge * normal, _floor_color(floor), cover)
        if self.kind == "intersection":  # a crossing road: its four boundary lines leave the road
            reach = 0.4 + 1.0 * self.intensity
            for k in (0, -1):
                across = normal[k]
                for side in (1.0, -1.0):
                    base = centre[k] + side * edge * normal[k]
                    floor.map.polyline(floor.albedo, np.array([base, base + side * reach * across]), TAPE_RGB, circuit.tape_width)
        elif self.kind == "fork":  # a branch road leaves towards `side` at an angle
            angle = np.radians(40 - 20 * self.intensity)
            t0 = circuit.tangent[idx[0]]
            rot = np.array([[np.cos(sign * angle), -np.sin(sign * angle)], [np.sin(sign * angle), np.cos(sign * angle)]])
            direction = rot @ t0
            gap = min(2 * edge / np.sin(angle), self.length)
            opening = centre[: int(gap / SPACING)] + sign * edge * normal[: int(gap / SPACING)]
            floor.map.polyline(floor.albedo, opening, _floor_color(floor), cover)
            for start in (opening[0], opening[-1]):
                floor.map.polyline(floor.albedo, np.array([start, start + 1.5 * direction]), TAPE_RGB, circuit.tape_width)
        elif self.kind == "darkening":  # lights off over a stretch of the lab
            dist = floor.map.distance_to(centre)
            floor.light *= 1 - 0.85 * self.intensity * np.clip(1.5 - dist, 0, 1)
        elif self.kind == "flashlight":  # someone shines a torch on the line ahead
            spot = centre[len(centre) // 2] + sign * edge * normal[len(centre) // 2]
            px = floor.map.to_px(spot)
            h, w = floor.light.shape
            yy, xx = np.ogrid[0:h, 0:w]
            radius = (0.06 + 0.1 * self.intensity) * PX_PER_M
            floor.light += (0.6 + 2.0 * self.intensity) * np.exp(-((yy - px[1]) ** 2 + (xx - px[0]) ** 2) / (2 * radius**2)).astype(np.float32)
        elif self.kind == "obstacle":  # a cardboard box standing on one side of the road
            size = 0.18 + 0.17 * self.intensity
            k = len(centre) // 2
            where = centre[k] + sign * (circuit.half_width - size / 2) * normal[k]
            floor.light *= 1 - 0.35 * np.clip(1 - floor.map.distance_to(np.array([where, where + 1e-3])) / size, 0, 1)
            yaw = float(np.arctan2(circuit.tangent[idx[k]][1], circuit.tangent[idx[k]][0]))
            return (Box((float(where[0]), float(where[1])), yaw, (size, size, 0.8 * size), (170, 122, 72)),)
        return ()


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
