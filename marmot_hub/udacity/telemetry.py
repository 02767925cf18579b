"""The messages of the Udacity simulator protocol, both ways.

`telemetry` (simulator -> server): ThirdEye's simulator build sends every field of TELEMETRY_FIELDS
as a string (Unity's "N4" numbers) and the centre camera frame as a base64 JPEG; Udacity's original
build sends only image, speed, steering_angle and throttle. `steer` (server -> simulator): the
command and ase22's extra fields, every value a string, as the simulator parses them."""

from __future__ import annotations

import base64
import binascii
from dataclasses import dataclass

import cv2
import numpy as np

from marmot_hub.errors import MarmotError
from marmot_hub.importers.frames import decode_frame

# telemetry field -> the recorded state it becomes (ThirdEye's simulator; absent ones are NaN)
TELEMETRY_FIELDS = {"speed": "speed", "cte": "cte", "lapNumber": "lap", "currentWayPoint": "waypoint", "crash": "crash",
                    "tot_obes": "tot_obes", "tot_crashes": "tot_crashes", "distance": "distance", "sim_time": "sim_time",
                    "ang_diff": "ang_diff", "brake": "brake"}
REQUIRED = ("image", "speed")  # what driving needs; the rest only describes the drive
STATE_NAMES = [*TELEMETRY_FIELDS.values(), "throttle"]  # the recorded state: telemetry, then the throttle sent back
JPEG_QUALITY = 75  # Unity's Texture2D.EncodeToJPG default


class TelemetryError(MarmotError):
    """A telemetry message the server cannot drive from (named field, what was expected)."""


@dataclass
class Telemetry:
    image: np.ndarray  # uint8 RGB (H, W, 3)
    values: dict[str, float]  # TELEMETRY_FIELDS' state names -> value (NaN where the simulator sent none)

    @property
    def speed(self) -> float:
        return self.values["speed"]

    @property
    def lap(self) -> int:
        lap = self.values["lap"]
        return 1 if np.isnan(lap) else int(lap)  # Udacity's original build counts no laps: one long lap

    @property
    def crash(self) -> bool:
        return bool(self.values["crash"] == 1)


def encode_frame(frame: np.ndarray) -> str:
    """An RGB frame as the simulator sends it: a base64 JPEG."""
    ok, buffer = cv2.imencode(".jpg", cv2.cvtColor(frame, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    return base64.b64encode(buffer.tobytes()).decode("ascii")


def _number(data: dict, field: str) -> float:
    try:
        value = float(data[field])
    except (TypeError, ValueError):
        raise TelemetryError(f"field {field!r}: expected a number, got {str(data[field])[:40]!r}") from None
    if not np.isfinite(value):
        raise TelemetryError(f"field {field!r}: expected a finite number, got {data[field]!r}")
    return value


def parse_telemetry(data, shape: tuple[int, ...]) -> Telemetry:
    """A telemetry event's data, or TelemetryError naming the field that is missing or wrong."""
    if not isinstance(data, dict):
        raise TelemetryError(f"expected an object of fields, got {type(data).__name__}")
    missing = [f for f in REQUIRED if f not in data]
    if missing:
        raise TelemetryError(f"missing field(s) {', '.join(map(repr, missing))}")
    try:
        raw = base64.b64decode(str(data["image"]), validate=True)
    except (binascii.Error, ValueError):
        raw = b""
    image = decode_frame(raw, shape)
    if image is None:
        raise TelemetryError("field 'image': expected a base64-encoded JPEG or PNG frame; it does not decode")
    return Telemetry(image, {state: _number(data, f) if f in data else np.nan for f, state in TELEMETRY_FIELDS.items()})


def absent_fields(data: dict) -> list[str]:
    """The ThirdEye telemetry fields a message lacks (recorded as NaN)."""
    return [f for f in TELEMETRY_FIELDS if f not in data]


def steer_message(steering: float, throttle: float, confidence: int = 1, loss: float = 0.0, max_laps: int = 1,
                  uncertainty: float = -1.0) -> dict[str, str]:
    """The `steer` reply, every value a string (ase22's `send_control`)."""
    return {"steering_angle": str(steering), "throttle": str(throttle), "confidence": str(confidence), "loss": str(loss),
            "max_laps": str(max_laps), "uncertainty": str(uncertainty)}


def telemetry_message(frame: np.ndarray, values: dict[str, float], steering: float, throttle: float) -> dict[str, str]:
    """What the simulator sends for one frame: ThirdEye's fields, numbers formatted as Unity's "N4"."""
    def text(value):
        return str(int(value)) if float(value).is_integer() else f"{value:.4f}"

    return {"steering_angle": text(steering), "throttle": text(throttle), "image": encode_frame(frame),
            **{field: text(values[state]) for field, state in TELEMETRY_FIELDS.items()}}
