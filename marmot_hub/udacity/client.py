"""A stand-in for the Udacity simulator: drives our road world through a `marmot serve` server.

It plays the simulator's side of the protocol as its Unity client does: a websocket straight to
`/socket.io/?EIO=4&transport=websocket` (no polling first), Engine.IO revision-3 pings from the
client, ThirdEye's telemetry fields as strings with the frame as a base64 JPEG; each `steer` reply
is applied to the car (steering and throttle), each `manual` one keeps the last command, and only
then is the next frame sent. (The simulator also sends one telemetry as the socket opens, so it
runs two such chains at once; this client runs one, so that a seed fixes the drive.) The drive is
the world's own (`RoadDrive`), so the client's account of it (frames, OOB episodes) is exact.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import numpy as np
import websocket

from marmot_hub.errors import MarmotError
from marmot_hub.sim.episode import Episode
from marmot_hub.sim.road.world import RoadDrive
from marmot_hub.udacity.telemetry import telemetry_message

SIMULATOR_PATH = "/socket.io/?EIO=4&transport=websocket"  # the Unity client's URL: EIO=4, yet revision 3
# Engine.IO revision-3 packet types (a text frame's first character) and Socket.IO's (its second)
OPEN, CLOSE, PING, PONG, MESSAGE = "0", "1", "2", "3", "4"
SIO_CONNECT, SIO_DISCONNECT, SIO_EVENT, SIO_ERROR = "0", "1", "2", "4"


@dataclass
class ClientDrive:
    """The drive as the simulator saw it."""

    episode: Episode  # frames as rendered (before JPEG), the commands applied, every OOB episode
    laps: np.ndarray  # the lapNumber sent with each frame
    replies: list[dict]  # the reply to each frame: {"event": "steer" | "manual", **its fields}
    round_trip_ms: np.ndarray  # telemetry sent -> reply received, per frame


class SimulatorConnection:
    """One websocket to the server, spoken as the simulator's Socket.IO client does."""

    def __init__(self, url: str, timeout: float = 60.0):
        try:
            self.ws = websocket.create_connection(url, timeout=timeout)
        except websocket.WebSocketBadStatusException as exc:
            raise MarmotError(f"{url}: the server refused the simulator (HTTP {exc.status_code}; "
                              "is another simulator connected?)") from None
        except OSError as exc:
            raise MarmotError(f"{url}: cannot connect ({exc})") from None
        self.ping_interval, self.last_ping = 25.0, time.monotonic()

    def emit(self, event: str, data: dict) -> None:
        if time.monotonic() - self.last_ping > self.ping_interval:  # revision 3: the client pings
            self.ws.send(PING)
            self.last_ping = time.monotonic()
        self.ws.send(MESSAGE + SIO_EVENT + json.dumps([event, data]))

    def receive(self) -> tuple[str, dict]:
        """The next event from the server (handshake, pongs and connect packets are taken in passing)."""
        while True:
            try:
                text = self.ws.recv()
            except websocket.WebSocketConnectionClosedException:
                raise MarmotError("the server closed the connection") from None
            kind, body = text[:1], text[1:]
            if kind == OPEN:
                self.ping_interval = json.loads(body)["pingInterval"] / 1000
            elif kind == CLOSE or (kind == MESSAGE and body[:1] in (SIO_DISCONNECT, SIO_ERROR)):
                raise MarmotError(f"the server ended the session ({text[:80]!r})")
            elif kind == MESSAGE and body[:1] == SIO_EVENT:
                event, *args = json.loads(body[1:])
                return event, (args[0] if args else {})

    def close(self) -> None:
        self.ws.close()


def simulator_url(port: int, host: str = "127.0.0.1") -> str:
    """Where the simulator connects to a server on host:port."""
    return f"ws://{host}:{port}{SIMULATOR_PATH}"


def drive_through_server(url: str, world, scenario, seed: int, max_frames: int | None = None,
                         timeout: float = 60.0) -> ClientDrive:
    """Drive `scenario` of the road world in closed loop through the server at `url` (simulator_url)."""
    drive = RoadDrive(scenario, seed, world)
    connection = SimulatorConnection(url, timeout)
    laps, replies, round_trips = [], [], []
    try:
        event, data = connection.receive()
        if event != "steer":
            raise MarmotError(f"the server greeted with {event!r}, not the zero 'steer' command")
        steering = throttle = 0.0
        while (max_frames is None or drive.t < max_frames) and drive.observe():
            values = {"speed": drive.speed_mph, "cte": drive.cte, "lap": drive.lap, "waypoint": drive.waypoint,
                      "crash": int(drive.oob), "tot_obes": len(drive.oob_frames) + drive.oob, "tot_crashes": 0,
                      "distance": drive.distance, "sim_time": int(drive.t * world.dt * 1000),
                      "ang_diff": float(np.degrees(drive.heading_error)), "brake": 0}
            sent = time.perf_counter()
            connection.emit("telemetry", telemetry_message(drive.image, values, steering, throttle))
            event, data = connection.receive()
            round_trips.append((time.perf_counter() - sent) * 1000)
            if event == "steer":
                steering, throttle = float(data["steering_angle"]), float(data["throttle"])
            elif event != "manual":
                raise MarmotError(f"the server answered frame {drive.t} with {event!r}")
            laps.append(drive.lap)
            replies.append({"event": event, **data})
            command = world.clip_command([steering])
            drive.act(command, float(command[0]), throttle)
    finally:
        connection.close()
    return ClientDrive(drive.episode(), np.asarray(laps), replies, np.asarray(round_trips))
