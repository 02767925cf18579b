"""One closed-loop drive: render, (corrupt), let the driver act, move, check out-of-bounds.

Everything random in an episode (exposure, sensor noise, wheel slip, the expert's
perturbations, corruption noise) comes from one seeded generator, so a seed fixes the frames.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from functools import lru_cache

import numpy as np

from marmot_hub.errors import MarmotError, unknown
from marmot_hub.sim.circuits import Circuit, CircuitSpec, get_circuit
from marmot_hub.sim.corruptions import CORRUPTIONS, corrupt, max_severity
from marmot_hub.sim.drivers import Driver, Expert, ExpertConfig, ModelDriver
from marmot_hub.sim.environment import ENVIRONMENTAL_KINDS, EnvironmentalAnomaly, parse_environmental, placement_position
from marmot_hub.sim.render import CameraConfig, Floor, Renderer
from marmot_hub.sim.vehicle import RoverConfig, is_out_of_bounds, step

STATE_NAMES = ["x", "y", "yaw", "lap_progress", "lateral_offset", "heading_error", "linear_executed", "angular_executed"]


@dataclass(frozen=True)
class LabWorld:
    """What a case study simulates: its named circuits, the rover and its camera, the frame rate.
    The lab itself (floor, tape, lights, anomalies) is the same for every case study that uses it."""

    circuits: dict[str, CircuitSpec]
    camera: CameraConfig
    rover: RoverConfig
    fps: int
    anomaly_onset_frame: int  # external filter anomalies start here

    state_names = STATE_NAMES
    weather_kinds = ()  # the lab has no weather
    corruption_kinds = CORRUPTIONS

    @property
    def dt(self) -> float:
        return 1 / self.fps

    def circuit(self, name: str) -> Circuit:
        """The named circuit (generated once per process); an unknown name names the valid ones."""
        if name not in self.circuits:
            raise unknown("circuit", name, self.circuits)
        return get_circuit(name, self.circuits[name])

    def run_episode(self, scenario: Scenario, driver: Driver, seed: int, side_cameras: bool = False) -> Episode:
        if side_cameras:
            raise MarmotError("the lab rover has one camera: no side cameras to record")
        return run_episode(scenario, driver, seed, self)

    def scenario(self, circuit: str, anomalies: list[str] = (), **options) -> Scenario:
        """A drive of a circuit under anomalies given as text (one corruption, any environmental kinds)."""
        parsed = [self.parse_anomaly(a) for a in anomalies]
        return Scenario(circuit, corruption=next((a for a in parsed if isinstance(a, Corruption)), None),
                        environment=tuple(a for a in parsed if isinstance(a, EnvironmentalAnomaly)), **options)

    def build_world(self, scenario: Scenario) -> tuple[Circuit, Renderer]:
        """The circuit as driven and the camera's renderer."""
        return build_world(scenario, self)

    def expert(self, perturb_rate: float = 0.0) -> Expert:
        return Expert(ExpertConfig(perturb_rate=perturb_rate))

    def clip_command(self, command: np.ndarray) -> np.ndarray:
        """The command the rover executes: within its limits."""
        return np.array(self.rover.clip(*command), np.float32)

    def model_driver(self, model) -> ModelDriver:
        """model: uint8 RGB frame -> (linear, angular)."""
        return ModelDriver(model)

    def corruption(self, kind: str, severity: float) -> Corruption:
        return Corruption(kind, severity, self.anomaly_onset_frame)

    def parse_anomaly(self, text: str) -> Corruption | EnvironmentalAnomaly:
        return parse_anomaly(text, self.anomaly_onset_frame)

    @staticmethod
    def environmental(text: str) -> EnvironmentalAnomaly:
        """An anomaly in the world, `kind[:intensity[:position[:side]]]`."""
        return parse_environmental(text)

    def training_scenario(self, cfg, circuit: str, rng: np.random.Generator, index: int) -> Scenario:
        """An expert lap of a training recording: direction alternating, from a perturbed start."""
        return Scenario(
            circuit,
            reverse=index % 2 == 1,
            laps=cfg.laps,
            start=float(rng.uniform()),
            start_lateral=float(rng.uniform(-cfg.start_lateral, cfg.start_lateral)),
            start_heading=float(rng.uniform(-cfg.start_heading, cfg.start_heading)),
        )

    def evaluation_scenario(self, cfg, drive, rng: np.random.Generator) -> Scenario:
        """An evaluation drive's scenario; its start (and jitter) drawn from the episode's generator."""
        corruption, environment, start = None, (), float(rng.uniform())
        if drive.group == "external_filter":
            corruption = self.corruption(drive.anomaly, float(drive.severity))
        elif drive.group == "external_environmental":
            anomaly = self.environmental(f"{drive.anomaly}:{drive.severity}" if drive.severity else drive.anomaly)
            environment = (anomaly,)
            start = (anomaly.position - cfg.external_environmental.lead + 0.05 * start) % 1.0
        return Scenario(
            drive.circuit, laps=cfg.drive_laps(drive), start=start,
            start_lateral=float(rng.uniform(-cfg.start_lateral, cfg.start_lateral)),
            start_heading=float(rng.uniform(-cfg.start_heading, cfg.start_heading)),
            corruption=corruption, environment=environment,
        )

    @property
    def calibrated_kinds(self) -> tuple[str, ...]:
        """Environmental kinds with an intensity to calibrate: every one registered, also later."""
        return tuple(ENVIRONMENTAL_KINDS)

    @staticmethod
    def intensity_range(kind: str) -> tuple[float, float]:
        """The intensities calibration searches for an environmental kind: its whole scale."""
        return 0.0, 1.0

    def placements(self, kind: str, circuit: str, placements: list[str], sides: list[str]) -> list[tuple[str, float, str | None]]:
        """Where calibration puts a kind, as (placement, lap position, side): the circuit's sharpest
        curve and its straightest stretch, on each side of the road where the kind has one."""
        track, length = self.circuit(circuit), EnvironmentalAnomaly(kind).length
        return [(placement, placement_position(track, length, placement), side) for placement in placements
                for side in (sides if ENVIRONMENTAL_KINDS[kind].sided else [None])]

    def probe_scenario(self, cfg, drive, rng: np.random.Generator, laps: float) -> Scenario:
        """A calibration probe: the evaluation drive cut to `laps`, its corruption from the first frame."""
        scenario = self.evaluation_scenario(cfg, drive, rng)
        corruption = scenario.corruption and replace(scenario.corruption, onset_frame=0)
        return replace(scenario, laps=laps, corruption=corruption)

    @staticmethod
    def scenario_record(scenario: Scenario) -> dict:
        """The scenario as stored in an episode's annotation: enough to drive it again."""
        c = scenario.corruption
        return {**{k: getattr(scenario, k) for k in ("circuit", "reverse", "laps", "start", "start_lateral",
                                                      "start_heading", "max_seconds", "frames_after_oob")},
                "corruption": None if c is None else asdict(c),
                "environment": [asdict(a) for a in scenario.environment]}

    @staticmethod
    def scenario_from_record(record: dict) -> Scenario:
        c = record["corruption"]
        return Scenario(**{k: v for k, v in record.items() if k not in ("corruption", "environment")},
                        corruption=None if c is None else Corruption(**c),
                        environment=tuple(EnvironmentalAnomaly(**a) for a in record["environment"]))


@dataclass(frozen=True)
class Corruption:
    """An image corruption applied to every frame from onset_frame on."""

    kind: str
    severity: float  # continuous: 0..5 are the paper's levels, past 5 up to the kind's cap
    onset_frame: int

    def __post_init__(self):
        if self.kind not in CORRUPTIONS:
            raise MarmotError(f"unknown corruption {self.kind!r}; valid: {', '.join(CORRUPTIONS)}")
        if not 0 <= self.severity <= max_severity(self.kind):
            raise MarmotError(f"corruption {self.kind}: severity {self.severity} out of range 0..{max_severity(self.kind):g}")


@dataclass(frozen=True)
class Scenario:
    """Where and how long to drive, from which start, under which anomalies."""

    circuit: str
    reverse: bool = False
    laps: float = 1.0
    start: float = 0.0  # lap fraction
    start_lateral: float = 0.0  # m, left +
    start_heading: float = 0.0  # rad
    corruption: Corruption | None = None
    environment: tuple[EnvironmentalAnomaly, ...] = ()
    max_seconds: float = 90.0  # per lap; a drive that neither finishes nor leaves the road stops here
    frames_after_oob: int = 5


@dataclass
class Episode:
    frames: dict[str, np.ndarray]  # image (T,H,W,3) uint8, state (T,S), action (T,2), anomaly (T,), oob (T,)
    oob_frame: int | None
    onset_frame: int | None
    laps_completed: int
    oob_frames: tuple[int, ...] = ()  # first frame of every OOB episode (the road world drives on after one)
    stopped: bool = False  # ended by a safe stop (the driver's speed cap 0, the vehicle at rest)

    @property
    def num_frames(self) -> int:
        return len(self.frames["action"])


@lru_cache(maxsize=8)
def _base_floor(name: str, spec: CircuitSpec) -> Floor:
    """The lab floor of a circuit is the same in every episode."""
    return Floor(get_circuit(name, spec), seed=1000 + spec.seed)


def build_world(scenario: Scenario, world: LabWorld) -> tuple[Circuit, Renderer]:
    """The circuit in the driving direction and a renderer of its floor with the anomalies in place."""
    circuit = world.circuit(scenario.circuit)
    if scenario.reverse:
        circuit = circuit.reversed()
    base = _base_floor(scenario.circuit, world.circuits[scenario.circuit])
    if not scenario.environment:
        return circuit, Renderer(base, world.camera)
    floor = base.copy()
    boxes = sum((a.apply(circuit, floor) for a in scenario.environment), ())
    return circuit, Renderer(floor, world.camera, boxes)


def _in_range(s: float, rng_: tuple[float, float], length: float) -> bool:
    return (s - rng_[0]) % length <= rng_[1] - rng_[0]


def run_episode(scenario: Scenario, driver: Driver, seed: int, world: LabWorld) -> Episode:
    """Drive until the laps are done, a few frames after out-of-bounds, or time runs out."""
    circuit, renderer = build_world(scenario, world)
    rover = world.rover
    rng = np.random.default_rng(seed)
    driver.reset(circuit, rng, world)
    pose = circuit.pose_at(scenario.start * circuit.length, scenario.start_lateral, scenario.start_heading)
    exposure = 1.0 + 0.04 * rng.standard_normal()
    ranges = [a.active_range(circuit) for a in scenario.environment]
    max_frames = int(scenario.max_seconds * scenario.laps / world.dt)
    s_prev, progress = circuit.locate(pose[:2])[0], 0.0
    out = {k: [] for k in ("image", "state", "action", "anomaly", "oob")}
    oob_frame = onset = None
    executed, cap = np.zeros(2, np.float32), 1.0
    for t in range(max_frames):
        s, lateral = circuit.locate(pose[:2])
        progress += (s - s_prev + circuit.length / 2) % circuit.length - circuit.length / 2
        s_prev = s
        if progress >= scenario.laps * circuit.length and oob_frame is None:
            break
        frame = renderer.render(pose, rng, exposure)
        active = any(_in_range(s, r, circuit.length) for r in ranges)
        c = scenario.corruption
        if c is not None and t >= c.onset_frame:
            frame, active = corrupt(frame, c.kind, c.severity, rng), True
        if active and onset is None:
            onset = t
        oob = is_out_of_bounds(circuit, pose, rover)
        if oob and oob_frame is None:
            oob_frame = t
        label, executed = driver.act(frame, pose)
        cap = getattr(driver, "speed_cap", 1.0)
        if cap < 1.0:  # a supervisor's speed cap; at 0 the rover stands still
            executed = np.array([min(executed[0], cap * rover.max_linear), executed[1] if cap > 0 else 0.0], np.float32)
        heading_error = (pose[2] - circuit.frame_at(s)[1] + np.pi) % (2 * np.pi) - np.pi
        out["image"].append(frame)
        out["state"].append([pose[0], pose[1], pose[2], progress / circuit.length, lateral, heading_error, executed[0], executed[1]])
        out["action"].append(label)
        out["anomaly"].append(active)
        out["oob"].append(oob)
        if cap == 0.0:
            break
        if oob_frame is not None and t - oob_frame >= scenario.frames_after_oob:
            break
        slip = 1 + rover.slip * rng.standard_normal(2)
        pose = step(pose, executed[0] * slip[0], executed[1] * slip[1], world.dt)
    frames = {
        "image": np.stack(out["image"]),
        "state": np.asarray(out["state"], np.float32),
        "action": np.asarray(out["action"], np.float32),
        "anomaly": np.asarray(out["anomaly"], bool),
        "oob": np.asarray(out["oob"], bool),
    }
    laps = int(max(progress, 0.0) // circuit.length)
    return Episode(frames, oob_frame, onset, laps, () if oob_frame is None else (oob_frame,), stopped=cap == 0.0)


def parse_anomaly(text: str, onset_frame: int) -> Corruption | EnvironmentalAnomaly:
    """`KIND:SEVERITY` for a corruption (severity 0..5 or past it up to the kind's cap, from onset_frame on), `KIND[:INTENSITY[:POSITION[:SIDE]]]`
    for the world."""
    kind, _, rest = text.partition(":")
    if kind in ENVIRONMENTAL_KINDS:
        return parse_environmental(text)
    if kind not in CORRUPTIONS:
        raise MarmotError(f"unknown anomaly {kind!r}; valid: {', '.join((*CORRUPTIONS, *ENVIRONMENTAL_KINDS))}")
    try:
        return Corruption(kind, float(rest), onset_frame)
    except ValueError:
        raise MarmotError(f"anomaly {text!r}: expected {kind}:SEVERITY with a number") from None


def summary(episode: Episode) -> dict:
    """What `marmot drive --json` prints."""
    return {"frames": episode.num_frames, "laps_completed": episode.laps_completed,
            "oob": episode.oob_frame is not None, "oob_frame": episode.oob_frame, "oob_frames": list(episode.oob_frames),
            "onset_frame": episode.onset_frame}
