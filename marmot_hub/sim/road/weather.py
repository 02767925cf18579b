"""Weather as ThirdEye's simulator has it (Stocco et al. 2022): rain, fog or snow at an intensity of
10..100 % for the whole run, or a day/night cycle (a 60 s day starting at noon).

Weather is rendered in the world, not filtered onto the image: it sets how far one sees (fog by
distance), wets or covers the ground, adds falling rain or snow in front of the camera, and
darkens the scene at night, when the car's headlights light the road ahead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marmot_hub.errors import MarmotError

WEATHER_KINDS = ("rain", "fog", "snow", "daynight")
INTENSITY_KINDS = ("rain", "fog", "snow")  # the day/night cycle has no intensity
INTENSITY_RANGE = (10.0, 100.0)  # % : ThirdEye's scale
DAY_SECONDS = 60.0  # one day/night cycle (ThirdEye's simulator)
CLEAR_VISIBILITY = 900.0  # m: the haze of a clear day


@dataclass(frozen=True)
class Weather:
    """kind with intensity in percent (10..100; the day/night cycle has none)."""

    kind: str
    intensity: float = 100.0

    def __post_init__(self):
        if self.kind not in WEATHER_KINDS:
            raise MarmotError(f"unknown weather {self.kind!r}; valid: {', '.join(WEATHER_KINDS)}")
        if not 0 < self.intensity <= 100:
            raise MarmotError(f"weather {self.kind}: intensity {self.intensity} out of range (0, 100] %")

    @property
    def level(self) -> float:
        """Intensity as a fraction (0, 1]."""
        return self.intensity / 100.0

    @property
    def visibility(self) -> float:
        """Distance (m) at which the scene has faded to 63 % towards the sky's grey."""
        span = {"fog": (250.0, 5.0), "rain": (500.0, 25.0), "snow": (400.0, 12.0)}.get(self.kind)  # 10 % .. 100 %
        return CLEAR_VISIBILITY if span is None else float(np.exp(np.interp(self.level, [0.1, 1.0], np.log(span))))

    @property
    def overcast(self) -> float:
        """How grey the sky is (0 clear .. 1 fully overcast)."""
        return 0.0 if self.kind == "daynight" else min(1.0, 0.4 + 0.6 * self.level)

    def daylight(self, time_s: float) -> float:
        """Ambient light at a time of the run: 1 at noon; the cycle reaches night at 30 s."""
        if self.kind != "daynight":
            return 1.0
        sun = 0.5 + 0.5 * np.cos(2 * np.pi * time_s / DAY_SECONDS)
        return float(0.06 + 0.94 * np.clip(1.6 * sun - 0.3, 0, 1))


def parse_weather(text: str) -> Weather:
    """`kind[:intensity]`, e.g. `fog:70` or `daynight`."""
    kind, _, intensity = text.partition(":")
    try:
        return Weather(kind, float(intensity) if intensity else 100.0)
    except ValueError:
        raise MarmotError(f"weather {text!r}: intensity must be a number of percent, e.g. fog:70") from None
