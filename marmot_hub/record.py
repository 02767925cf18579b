"""`marmot record`: driving episodes into LeRobot datasets, from a preset file.

Training recordings are driven by the expert; evaluation recordings (paper §4.2) by the run's
trained models, in closed loop, each episode filed by what happened (out of bounds or not).

Presets are YAML files under the top-level `datasets/` folder (or any path), parsed into the
typed dataclasses below with draccus. Every episode's seed derives from (run seed, dataset,
episode index), so a resumed recording produces exactly the episodes a fresh one would.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import draccus
import numpy as np
from tqdm import tqdm

from marmot_hub.datasets import EpisodeWriter, completed_episodes
from marmot_hub.errors import MarmotError
from marmot_hub.sim.circuits import CIRCUITS
from marmot_hub.sim.drivers import Expert, ExpertConfig, ModelDriver
from marmot_hub.sim.environment import EnvironmentalAnomaly, parse_environmental
from marmot_hub.sim.episode import STATE_NAMES, Corruption, Scenario, run_episode

PRESET_DIR = Path(__file__).resolve().parents[1] / "datasets"
TASK = "Follow the lane between the two tape lines."
DRIVING_MODEL = "leorover-dnn"  # the original driving model of a run (SPEC §5)


@dataclass
class TrainingRecording:
    """Expert laps on the training circuits, alternating direction, from perturbed starts."""

    circuits: list[str] = field(default_factory=lambda: ["train-1", "train-2"])
    episodes_per_circuit: int = 2
    laps: float = 1.0
    perturb_rate: float = 0.3  # expert perturbations per second
    start_lateral: float = 0.15  # m, uniform +-
    start_heading: float = 0.3  # rad, uniform +-


# Paper §4.2 / SPEC §11: severities of the drives aimed at each set (misbehaving / non-misbehaving).
PAPER_MISBEHAVING = {"brightness": [3, 5], "contrast": [1, 3], "defocus_blur": [3, 5], "fog": [3, 5],
                     "gaussian_blur": [3, 5], "gaussian_noise": [1, 3], "impulse_noise": [3, 5], "jpeg": [3, 5],
                     "pixelate": [3, 5], "saturate": [3, 5], "shot_noise": [1, 3], "spatter": [2, 3],
                     "speckle_noise": [1, 3]}
PAPER_NON_MISBEHAVING = {"brightness": [2], "contrast": [0], "defocus_blur": [2], "fog": [2], "gaussian_blur": [2],
                         "gaussian_noise": [0], "impulse_noise": [2], "jpeg": [2], "pixelate": [2], "saturate": [1],
                         "shot_noise": [0], "spatter": [1], "speckle_noise": [0]}


@dataclass
class CorruptionDrives:
    """Image corruptions from frame 200; the severities of the drives aimed at each set."""

    repeats: int = 2  # drives per (kind, severity)
    misbehaving: dict[str, list[int]] = field(default_factory=lambda: dict(PAPER_MISBEHAVING))
    non_misbehaving: dict[str, list[int]] = field(default_factory=lambda: dict(PAPER_NON_MISBEHAVING))


@dataclass
class EnvironmentalDrives:
    """Anomalies in the world, as `kind:intensity:position:side`, for the drives aimed at each set."""

    repeats: int = 1
    lead: float = 0.3  # lap fraction driven before the anomaly's position
    misbehaving: list[str] = field(default_factory=list)
    non_misbehaving: list[str] = field(default_factory=list)


@dataclass
class EvaluationRecording:
    """The evaluation recordings (paper §4.2): which drives, on which circuits, aimed at which set.

    A drive's set is only its aim: every episode is filed by what happened in the closed loop
    (out of bounds or not), and the report counts aims against outcomes."""

    circuits: list[str] = field(default_factory=lambda: ["circuit-1", "circuit-2"])
    laps: float = 1.0
    start_lateral: float = 0.05  # m, uniform +-
    start_heading: float = 0.1  # rad, uniform +-
    threshold: int = 7  # nominal laps of the first circuit that set the thresholds
    nominal: dict[str, int] = field(default_factory=lambda: {"circuit-1": 30, "circuit-2": 35})
    external_filter: CorruptionDrives = field(default_factory=CorruptionDrives)
    external_environmental: EnvironmentalDrives = field(default_factory=EnvironmentalDrives)
    internal_per_config: int = 5  # drives per mutant configuration, its models taking turns


@dataclass
class DatasetPreset:
    training: TrainingRecording = field(default_factory=TrainingRecording)
    evaluation: EvaluationRecording = field(default_factory=EvaluationRecording)


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def load_preset(name: str) -> DatasetPreset:
    """A preset by name (datasets/<name>.yaml) or by path to a YAML file."""
    path = Path(name) if name.endswith((".yaml", ".yml")) else PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        raise MarmotError(f"unknown preset {name!r}; valid: {', '.join(preset_names())} or a path to a .yaml file")
    try:
        preset = draccus.load(DatasetPreset, path)
    except Exception as exc:  # draccus reports the field; keep it to one line
        raise MarmotError(f"{path}: invalid preset: {' '.join(str(exc).split())}") from None
    _check_preset(preset, path)
    return preset


def _check_preset(preset: DatasetPreset, path: Path) -> None:
    """Every name in the preset exists, so that a typo fails before hours of driving."""
    ev = preset.evaluation
    for where, circuits in (("training.circuits", preset.training.circuits), ("evaluation.circuits", ev.circuits),
                            ("evaluation.nominal", list(ev.nominal))):
        for circuit in circuits:
            if circuit not in CIRCUITS:
                raise MarmotError(f"{path}: {where}: unknown circuit {circuit!r}; valid: {', '.join(CIRCUITS)}")
    for target in TARGETS:
        for kind, severities in getattr(ev.external_filter, target).items():
            for severity in severities:
                try:
                    Corruption(kind, severity)
                except MarmotError as exc:
                    raise MarmotError(f"{path}: evaluation.external_filter.{target}: {exc}") from None
        for spec in getattr(ev.external_environmental, target):
            try:
                parse_environmental(spec)
            except MarmotError as exc:
                raise MarmotError(f"{path}: evaluation.external_environmental.{target}: {exc}") from None


def episode_seed(seed: int, dataset: str, index: int) -> int:
    """Independent, reproducible seed for one episode of one dataset."""
    return int(np.random.SeedSequence([seed, *dataset.encode(), index]).generate_state(1)[0])


def training_scenario(cfg: TrainingRecording, circuit: str, rng: np.random.Generator, index: int) -> Scenario:
    return Scenario(
        circuit,
        reverse=index % 2 == 1,
        laps=cfg.laps,
        start=float(rng.uniform()),
        start_lateral=float(rng.uniform(-cfg.start_lateral, cfg.start_lateral)),
        start_heading=float(rng.uniform(-cfg.start_heading, cfg.start_heading)),
    )


def record_training(preset: DatasetPreset, out: Path, seed: int = 0, *, overwrite=False, resume=False) -> list[Path]:
    """Record the preset's training datasets into out/datasets/training-<circuit>; returns their paths."""
    cfg = preset.training
    paths = []
    for circuit in cfg.circuits:
        name = f"training-{circuit}"
        root = Path(out) / "datasets" / name
        with EpisodeWriter(root, f"marmot/{name}", STATE_NAMES, resume=resume, overwrite=overwrite) as writer:
            start = completed_episodes(root) if resume else 0
            for index in tqdm(range(start, cfg.episodes_per_circuit), desc=f"record {name}", unit="episode"):
                ep_seed = episode_seed(seed, name, index)
                rng = np.random.default_rng(ep_seed)
                scenario = training_scenario(cfg, circuit, rng, index)
                expert = Expert(ExpertConfig(perturb_rate=cfg.perturb_rate))
                episode = run_episode(scenario, expert, seed=ep_seed)
                writer.add_episode(episode.frames, {
                    "group": "training", "circuit": circuit, "direction": "cw" if scenario.reverse else "ccw",
                    "anomaly": None, "severity": None, "onset_frame": episode.onset_frame,
                    "oob_frame": episode.oob_frame, "laps_completed": episode.laps_completed,
                    "num_frames": episode.num_frames, "driver": "expert", "seed": ep_seed,
                }, TASK)
        paths.append(root)
    return paths


TARGETS = ("misbehaving", "non_misbehaving")


@dataclass(frozen=True)
class Drive:
    """One planned evaluation drive: who drives where, under which anomaly, aimed at which set."""

    group: str
    circuit: str
    driver: str  # model name in RUN/models
    target: str | None = None  # misbehaving / non_misbehaving; None for nominal drives
    anomaly: str | None = None  # corruption kind, environmental kind, or mutant operator
    severity: str | None = None  # corruption severity, environmental intensity:position:side, or mutant parameter

    @property
    def dataset(self) -> str:
        return f"{self.group}-{self.circuit}"


def plan_evaluation(cfg: EvaluationRecording, index: list[dict]) -> dict[str, list[Drive]]:
    """Every evaluation drive, by dataset, in recording order. Mutants come from the model index."""
    plan: dict[str, list[Drive]] = {}

    def add(drive: Drive, times: int = 1):
        plan.setdefault(drive.dataset, []).extend([drive] * times)

    add(Drive("threshold", cfg.circuits[0], DRIVING_MODEL), cfg.threshold)
    for circuit in cfg.circuits:
        add(Drive("nominal", circuit, DRIVING_MODEL), cfg.nominal.get(circuit, 0))
        for target in TARGETS:
            for kind, severities in getattr(cfg.external_filter, target).items():
                for severity in severities:
                    add(Drive("external_filter", circuit, DRIVING_MODEL, target, kind, str(severity)), cfg.external_filter.repeats)
            for spec in getattr(cfg.external_environmental, target):
                kind, _, setting = spec.partition(":")
                add(Drive("external_environmental", circuit, DRIVING_MODEL, target, kind, setting or None),
                    cfg.external_environmental.repeats)
            configs: dict[str, list[dict]] = {}
            for entry in index:
                if entry["role"] == "mutant" and entry["mutant_set"] == target:
                    configs.setdefault(entry["belongs_to"], []).append(entry)
            for models in configs.values():
                for k in range(cfg.internal_per_config):
                    m = models[k % len(models)]
                    add(Drive("internal", circuit, m["name"], target, m["operator"], str(m["parameter"])))
    return {name: drives for name, drives in plan.items() if drives}


def evaluation_scenario(cfg: EvaluationRecording, drive: Drive, rng: np.random.Generator) -> Scenario:
    """The drive's scenario; its start (and jitter) drawn from the episode's generator."""
    corruption, environment, start = None, (), float(rng.uniform())
    if drive.group == "external_filter":
        corruption = Corruption(drive.anomaly, int(drive.severity))
    elif drive.group == "external_environmental":
        anomaly = parse_environmental(f"{drive.anomaly}:{drive.severity}" if drive.severity else drive.anomaly)
        environment = (anomaly,)
        start = (anomaly.position - cfg.external_environmental.lead + 0.05 * start) % 1.0
    return Scenario(
        drive.circuit, laps=cfg.laps, start=start,
        start_lateral=float(rng.uniform(-cfg.start_lateral, cfg.start_lateral)),
        start_heading=float(rng.uniform(-cfg.start_heading, cfg.start_heading)),
        corruption=corruption, environment=environment,
    )


def scenario_record(scenario: Scenario) -> dict:
    """The scenario as stored in an episode's annotation: enough to drive it again."""
    c = scenario.corruption
    return {**{k: getattr(scenario, k) for k in ("circuit", "reverse", "laps", "start", "start_lateral",
                                                  "start_heading", "max_seconds", "frames_after_oob")},
            "corruption": None if c is None else {"kind": c.kind, "severity": c.severity, "onset_frame": c.onset_frame},
            "environment": [asdict(a) for a in scenario.environment]}


def scenario_from_record(record: dict) -> Scenario:
    c = record["corruption"]
    return Scenario(**{k: v for k, v in record.items() if k not in ("corruption", "environment")},
                    corruption=None if c is None else Corruption(**c),
                    environment=tuple(EnvironmentalAnomaly(**a) for a in record["environment"]))


def record_evaluation(preset: DatasetPreset, out: Path, seed: int = 0, *, overwrite=False, resume=False) -> list[Path]:
    """Drive the run's models through every planned evaluation drive into out/datasets/<group>-<circuit>.

    The original model drives the threshold, nominal and external drives, each mutant its internal
    ones; an episode is misbehaving when it left the road, whatever the drive aimed at."""
    from marmot_hub.models import load_model

    models_dir = Path(out) / "models"
    index_file = models_dir / "index.json"
    try:
        index = json.loads(index_file.read_text())
    except FileNotFoundError:
        raise MarmotError(f"{index_file}: no model index (run `marmot train --out {out}` first)") from None
    cfg, loaded, paths = preset.evaluation, {}, []
    for name, drives in plan_evaluation(cfg, index).items():
        root = Path(out) / "datasets" / name
        with EpisodeWriter(root, f"marmot/{name}", STATE_NAMES, resume=resume, overwrite=overwrite) as writer:
            start = completed_episodes(root) if resume else 0
            for i in tqdm(range(start, len(drives)), desc=f"record {name}", unit="episode"):
                drive = drives[i]
                if drive.driver not in loaded:
                    loaded = {drive.driver: load_model(models_dir / drive.driver)}  # one model in memory at a time
                model = loaded[drive.driver]
                ep_seed = episode_seed(seed, name, i)
                scenario = evaluation_scenario(cfg, drive, np.random.default_rng(ep_seed))
                episode = run_episode(scenario, ModelDriver(lambda frame: model.predict(frame[None])[0]), seed=ep_seed)
                onset = 0 if drive.group == "internal" else episode.onset_frame
                writer.add_episode(episode.frames, {
                    "group": drive.group, "circuit": drive.circuit, "direction": "ccw",
                    "anomaly": drive.anomaly, "severity": drive.severity, "target": drive.target,
                    "onset_frame": onset, "oob_frame": episode.oob_frame,
                    "misbehaved": episode.oob_frame is not None, "laps_completed": episode.laps_completed,
                    "num_frames": episode.num_frames, "driver": drive.driver, "seed": ep_seed,
                    "scenario": scenario_record(scenario),
                }, TASK)
        paths.append(root)
    return paths
