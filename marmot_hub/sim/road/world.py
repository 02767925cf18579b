"""The road world of the Dave-2 case study: a car on a Udacity-style track under ThirdEye's weather.

Out of bounds as in the Udacity simulator: when the car's CTE passes the track's limit, the frame
is an out-of-bounds episode (OBE); the car is put back on the centre line at the next waypoint
and drives on, so one drive holds several OOB episodes. Everything random (sensor noise, speed
noise, the expert's perturbations) comes from one seeded generator, so a seed fixes the frames.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from marmot_hub.errors import MarmotError, unknown
from marmot_hub.sim.drivers import ModelDriver
from marmot_hub.sim.episode import Episode
from marmot_hub.sim.render import CameraConfig
from marmot_hub.sim.road.car import MPH, CarConfig
from marmot_hub.sim.road.drivers import RoadExpert, RoadExpertConfig
from marmot_hub.sim.road.render import RoadRenderer, bake_ground
from marmot_hub.sim.road.track import RoadTrack, RoadTrackSpec, get_track
from marmot_hub.sim.road.weather import INTENSITY_KINDS, INTENSITY_RANGE, WEATHER_KINDS, Weather, parse_weather

STATE_NAMES = ["x", "y", "yaw", "lap_progress", "cte", "heading_error", "speed", "steering_executed", "throttle"]
SIDE_CAMERA_OFFSET = 0.8  # m: Udacity's left and right cameras either side of the centre one


@dataclass(frozen=True)
class RoadScenario:
    """Where and how long to drive, from which start, in which weather."""

    circuit: str
    reverse: bool = False
    laps: float = 1.0
    start: float = 0.0  # lap fraction
    start_lateral: float = 0.0  # m, left +
    start_heading: float = 0.0  # rad
    weather: Weather | None = None  # for the whole run
    max_seconds: float = 150.0  # per lap


@dataclass(frozen=True)
class RoadWorld:
    """What the Dave-2 case study simulates: its tracks, the car and its cameras, the frame rate."""

    tracks: dict[str, RoadTrackSpec]
    camera: CameraConfig
    car: CarConfig
    fps: int
    waypoint_spacing: float = 10.0  # m: after an OBE the car is put back at the next waypoint

    state_names = STATE_NAMES
    weather_kinds = WEATHER_KINDS
    corruption_kinds = ()  # ThirdEye's external anomalies are weather, in the world
    calibrated_kinds = INTENSITY_KINDS

    @property
    def dt(self) -> float:
        return 1 / self.fps

    def circuit(self, name: str) -> RoadTrack:
        """The named track (generated once per process); an unknown name names the valid ones."""
        if name not in self.tracks:
            raise unknown("track", name, self.tracks)
        return get_track(name, self.tracks[name])

    def expert(self, perturb_rate: float = 0.0) -> RoadExpert:
        return RoadExpert(RoadExpertConfig(perturb_rate=perturb_rate))

    def clip_command(self, command: np.ndarray) -> np.ndarray:
        return self.car.clip(command)

    def model_driver(self, model) -> ModelDriver:
        """model: uint8 RGB frame -> (steering,)."""
        return ModelDriver(model)

    @staticmethod
    def parse_anomaly(text: str) -> Weather:
        return parse_weather(text)

    environmental = parse_anomaly  # the road world's anomalies in the world are its weather

    def training_scenario(self, cfg, circuit: str, rng: np.random.Generator, index: int) -> RoadScenario:
        """An expert lap of a training recording: direction alternating, from a perturbed start."""
        return RoadScenario(circuit, reverse=index % 2 == 1, laps=cfg.laps, start=float(rng.uniform()),
                            start_lateral=float(rng.uniform(-cfg.start_lateral, cfg.start_lateral)),
                            start_heading=float(rng.uniform(-cfg.start_heading, cfg.start_heading)))

    def evaluation_scenario(self, cfg, drive, rng: np.random.Generator) -> RoadScenario:
        """An evaluation drive from the start line (where the Udacity simulator starts a run), with
        a small seeded jitter; weather drives have it from the first frame."""
        weather = None
        if drive.group == "external_environmental":
            weather = self.environmental(f"{drive.anomaly}:{drive.severity}" if drive.severity else drive.anomaly)
        return RoadScenario(drive.circuit, laps=cfg.drive_laps(drive),
                            start_lateral=float(rng.uniform(-cfg.start_lateral, cfg.start_lateral)),
                            start_heading=float(rng.uniform(-cfg.start_heading, cfg.start_heading)), weather=weather)

    @staticmethod
    def intensity_range(kind: str) -> tuple[float, float]:
        """The intensities calibration searches for a weather kind: ThirdEye's 10..100 %."""
        return INTENSITY_RANGE

    @staticmethod
    def placements(kind: str, circuit: str, placements: list[str], sides: list[str]) -> list[tuple[None, None, None]]:
        """Weather holds on the whole track for the whole run: one placement, none chosen."""
        return [(None, None, None)]

    def probe_scenario(self, cfg, drive, rng: np.random.Generator, laps: float) -> RoadScenario:
        """A calibration probe: the evaluation drive cut to `laps` (its weather holds from the first frame)."""
        return replace(self.evaluation_scenario(cfg, drive, rng), laps=laps)

    @staticmethod
    def scenario_record(scenario: RoadScenario) -> dict:
        """The scenario as stored in an episode's annotation: enough to drive it again."""
        return {**asdict(scenario), "weather": None if scenario.weather is None else asdict(scenario.weather)}

    @staticmethod
    def scenario_from_record(record: dict) -> RoadScenario:
        weather = record["weather"]
        return RoadScenario(**{**record, "weather": None if weather is None else Weather(**weather)})

    def scenario(self, circuit: str, anomalies: list[str] = (), **options) -> RoadScenario:
        """A drive of a track, in the weather given as text (at most one)."""
        if len(anomalies) > 1:
            raise MarmotError(f"one weather per drive, got {len(anomalies)}: {', '.join(anomalies)}")
        return RoadScenario(circuit, weather=self.parse_anomaly(anomalies[0]) if anomalies else None, **options)

    def build_world(self, scenario: RoadScenario) -> tuple[RoadTrack, RoadRenderer]:
        """The track as driven and the centre camera's renderer."""
        track, renderers = self.renderers(scenario)
        return track, renderers[0]

    def renderers(self, scenario: RoadScenario, side_cameras: bool = False) -> tuple[RoadTrack, list[RoadRenderer]]:
        """The track as driven and the renderers of its cameras (centre, then left and right)."""
        track = self.circuit(scenario.circuit)
        track = track.reversed() if scenario.reverse else track
        ground = bake_ground(track, scenario.weather)
        offsets = (0.0, SIDE_CAMERA_OFFSET, -SIDE_CAMERA_OFFSET) if side_cameras else (0.0,)
        cameras = [CameraConfig(**{**asdict(self.camera), "mount_left": offset}) for offset in offsets]
        return track, [RoadRenderer(track, camera, scenario.weather, ground) for camera in cameras]

    def run_episode(self, scenario: RoadScenario, driver, seed: int, side_cameras: bool = False) -> Episode:
        return run_episode(scenario, driver, seed, self, side_cameras)


class RoadDrive:
    """One drive of the road world a frame at a time, as the simulator runs it between two telemetry
    messages: `observe` renders the next frame (False once the laps are done or time is up), `act`
    applies the driver's command and moves the car, or puts it back on the road after an OBE."""

    def __init__(self, scenario: RoadScenario, seed: int, world: RoadWorld, side_cameras: bool = False):
        self.scenario, self.world = scenario, world
        self.track, self.renderers = world.renderers(scenario, side_cameras)
        self.rng = np.random.default_rng(seed)
        self.pose = self.track.pose_at(scenario.start * self.track.length, scenario.start_lateral, scenario.start_heading)
        self.speed, self.s, self.progress, self.distance, self.t = 0.0, self.track.locate(self.pose[:2])[0], 0.0, 0.0, 0
        self.cameras = ["image", "image_left", "image_right"][: len(self.renderers)]
        self.out = {k: [] for k in (*self.cameras, "state", "action", "anomaly", "oob")}
        self.oob_frames: list[int] = []

    def observe(self) -> bool:
        """Render the next frame of every camera; False when the drive is over."""
        track = self.track
        if self.t >= int(self.scenario.max_seconds * self.scenario.laps / self.world.dt):
            return False
        s, self.cte = track.locate(self.pose[:2])
        self.progress += (s - self.s + track.length / 2) % track.length - track.length / 2
        self.s = s
        if self.progress >= self.scenario.laps * track.length:
            return False
        for name, renderer in zip(self.cameras, self.renderers):
            self.out[name].append(renderer.render(self.pose, self.rng, self.t * self.world.dt))
        self.heading_error = (self.pose[2] - track.frame_at(s)[1] + np.pi) % (2 * np.pi) - np.pi
        return True

    @property
    def image(self) -> np.ndarray:
        return self.out["image"][-1]

    @property
    def oob(self) -> bool:
        """The simulator's OBE: the car's distance from the lane centre passes the limit."""
        return abs(self.cte) > self.track.boundary

    @property
    def speed_mph(self) -> float:
        return self.speed * MPH

    @property
    def lap(self) -> int:
        """The lap being driven, counted from 1."""
        return int(max(self.progress, 0.0) // self.track.length) + 1

    @property
    def waypoint(self) -> int:
        return int(self.s // self.world.waypoint_spacing)

    def act(self, label: np.ndarray, steering: float, throttle: float) -> None:
        """Record the frame with the driver's label, then apply the executed steering and throttle."""
        pose, out, track = self.pose, self.out, self.track
        out["state"].append([pose[0], pose[1], pose[2], self.progress / track.length, self.cte, self.heading_error,
                             self.speed_mph, steering, throttle])
        out["action"].append(label)
        out["anomaly"].append(self.scenario.weather is not None)
        out["oob"].append(self.oob)
        if self.oob:  # the Udacity simulator's reset: back on the centre line at the next waypoint
            self.oob_frames.append(self.t)
            self.pose = track.pose_at((self.waypoint + 1) * self.world.waypoint_spacing % track.length)
        else:
            before = self.pose
            self.pose, self.speed = self.world.car.step(pose, self.speed, steering, throttle, self.world.dt, self.rng)
            self.distance += float(np.hypot(*(self.pose[:2] - before[:2])))
        self.t += 1

    def episode(self) -> Episode:
        out = self.out
        frames = {name: np.stack(out[name]) for name in self.cameras}
        frames |= {"state": np.asarray(out["state"], np.float32), "action": np.asarray(out["action"], np.float32),
                   "anomaly": np.asarray(out["anomaly"], bool), "oob": np.asarray(out["oob"], bool)}
        first = self.oob_frames[0] if self.oob_frames else None
        onset = 0 if self.scenario.weather is not None else None
        return Episode(frames, first, onset, int(max(self.progress, 0.0) // self.track.length), tuple(self.oob_frames))


def run_episode(scenario: RoadScenario, driver, seed: int, world: RoadWorld, side_cameras: bool = False) -> Episode:
    """Drive until the laps are done, time runs out or a safe stop; each OBE puts the car back on the road."""
    drive = RoadDrive(scenario, seed, world, side_cameras)
    driver.reset(drive.track, drive.rng, world)
    stopped = False
    while not stopped and drive.observe():
        label, executed = driver.act(drive.image, drive.pose)
        steering, cap = float(executed[0]), getattr(driver, "speed_cap", 1.0)
        drive.act(label, steering, world.car.throttle(steering, drive.speed_mph, cap))
        stopped = cap == 0.0 and drive.speed == 0.0
    return replace(drive.episode(), stopped=stopped)
