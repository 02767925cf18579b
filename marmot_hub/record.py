"""`marmot record`: driving episodes into LeRobot datasets, from a preset file.

Training recordings are driven by the expert; evaluation recordings (paper §4.2) by the run's
trained models, in closed loop, each episode filed by what happened (out of bounds or not).

Presets are YAML files shipped with each case study (or any path), parsed into the typed
dataclasses below with draccus; the case study's world builds and drives the scenarios. Every
episode's seed derives from (run seed, dataset, episode index), so a resumed recording produces
exactly the episodes a fresh one would.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import yaml
import numpy as np
from tqdm import tqdm

from marmot_hub.case_studies import get_case_study, remember_case_study
from marmot_hub.datasets import EpisodeAnnotation, EpisodeWriter, completed_episodes, oob_transitions
from marmot_hub.configs import decode_config
from marmot_hub.errors import MarmotError, one_line
from marmot_hub.executor import SERIAL, Executor, Task
from marmot_hub.frontier.calibration import CalibrationConfig, calibrated_setting
from marmot_hub.frontier.probes import CalibrationFile
from marmot_hub.models import ModelIndex, shared_model
from marmot_hub.sim.drivers import frame_by_frame

AUTO = "auto"  # a severity or intensity that `marmot calibrate` finds


@dataclass
class TrainingRecording:
    """Expert laps on the training circuits, alternating direction, from perturbed starts."""

    circuits: list[str] = field(default_factory=list)
    episodes_per_circuit: int = 2
    laps: float = 1.0
    perturb_rate: float = 0.3  # expert perturbations per second
    start_lateral: float = 0.15  # m, uniform +-
    start_heading: float = 0.3  # rad, uniform +-


@dataclass
class CorruptionDrives:
    """Image corruptions from the anomaly onset; the severities of the drives aimed at each set
    (`auto`: the one calibration found for the circuit; a kind it found none for is not driven)."""

    repeats: int = 2  # drives per (kind, severity)
    misbehaving: dict[str, list[float | str]] = field(default_factory=dict)
    non_misbehaving: dict[str, list[float | str]] = field(default_factory=dict)


@dataclass
class EnvironmentalDrives:
    """Anomalies in the world, as `kind:intensity:position:side`, for the drives aimed at each set;
    `kind:auto` (or `kind:auto:curve`, `kind:auto:straight`) as calibration placed it."""

    repeats: int = 1
    lead: float = 0.3  # lap fraction driven before the anomaly's position
    misbehaving: list[str] = field(default_factory=list)
    non_misbehaving: list[str] = field(default_factory=list)


@dataclass
class EvaluationRecording:
    """The evaluation recordings (paper §4.2): which drives, on which circuits, aimed at which set.

    A drive's set is only its aim: every episode is filed by what happened in the closed loop
    (out of bounds or not), and the report counts aims against outcomes."""

    circuits: list[str] = field(default_factory=list)
    laps: float = 1.0
    start_lateral: float = 0.05  # m, uniform +-
    start_heading: float = 0.1  # rad, uniform +-
    threshold: int = 7  # nominal laps of the first circuit that set the thresholds
    nominal: dict[str, int] = field(default_factory=dict)  # nominal drives per circuit
    nominal_laps: float | None = None  # laps of each nominal drive (None: `laps`)
    # laps of the drives aimed at the misbehaving set (None: `laps`): the paper drove them until the
    # out-of-bounds, its external anomalies lasting until then (a lab drive ends a few frames after
    # its OOB; a road drive puts the car back on the road and goes on, as the Udacity simulator does)
    misbehaving_laps: float | None = None
    internal_laps: float | None = None  # laps of each mutant's drive, whatever its aim (None: by its aim)
    external_filter: CorruptionDrives = field(default_factory=CorruptionDrives)
    external_environmental: EnvironmentalDrives = field(default_factory=EnvironmentalDrives)
    internal_per_config: int = 5  # drives per mutant configuration, its models taking turns

    def drive_laps(self, drive: Drive) -> float:
        """How far a drive goes (at most: a lab drive ends at its OOB)."""
        if drive.group == "nominal" and self.nominal_laps is not None:
            return self.nominal_laps
        if drive.group == "internal" and self.internal_laps is not None:
            return self.internal_laps
        if drive.target == "misbehaving" and self.misbehaving_laps is not None:
            return self.misbehaving_laps
        return self.laps


@dataclass
class DatasetPreset:
    training: TrainingRecording = field(default_factory=TrainingRecording)
    evaluation: EvaluationRecording = field(default_factory=EvaluationRecording)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)


def load_preset(name: str, case) -> DatasetPreset:
    """A case study's preset by name, or a YAML file by path."""
    path = case.preset_file(name)
    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise MarmotError(f"{path}: unreadable preset ({one_line(exc)})") from None
    preset = decode_config(DatasetPreset, data, f"{path}: invalid preset")
    _check_preset(preset, path, case.world)
    preset.calibration.check(str(path), case.world)
    return preset


def _check_preset(preset: DatasetPreset, path: Path, world) -> None:
    """Every name in the preset exists, so that a typo fails before hours of driving."""
    ev = preset.evaluation
    for where, circuits in (("training.circuits", preset.training.circuits), ("evaluation.circuits", ev.circuits),
                            ("evaluation.nominal", list(ev.nominal))):
        for circuit in circuits:
            try:
                world.circuit(circuit)
            except MarmotError as exc:
                raise MarmotError(f"{path}: {where}: {exc}") from None
    for target in TARGETS:
        for kind, severities in getattr(ev.external_filter, target).items():
            for severity in severities:
                try:
                    world.corruption(kind, 0.0 if severity == AUTO else float(severity))
                except (MarmotError, ValueError) as exc:
                    raise MarmotError(f"{path}: evaluation.external_filter.{target}: {kind}: {exc}") from None
        for spec in getattr(ev.external_environmental, target):
            kind, _, setting = spec.partition(":")
            try:
                if setting.split(":")[0] == AUTO:
                    world.environmental(kind)
                    if kind not in world.calibrated_kinds:
                        raise MarmotError(f"{spec!r}: {kind} has no intensity to calibrate")
                    if setting.split(":")[1:] not in ([], ["curve"], ["straight"]):
                        raise MarmotError(f"{spec!r}: expected {kind}:auto[:curve|:straight]")
                else:
                    world.environmental(spec)
            except MarmotError as exc:
                raise MarmotError(f"{path}: evaluation.external_environmental.{target}: {exc}") from None


def episode_seed(seed: int, dataset: str, index: int) -> int:
    """Independent, reproducible seed for one episode of one dataset."""
    return int(np.random.SeedSequence([seed, *dataset.encode(), index]).generate_state(1)[0])


def record_training(preset: DatasetPreset, out: Path, case, seed: int = 0, *, overwrite=False, resume=False,
                    executor: Executor = SERIAL) -> list[Path]:
    """Record the preset's training datasets of a case study into out/datasets/training-<circuit>."""
    cfg, world, paths = preset.training, case.world, []
    remember_case_study(out, case)
    for circuit in cfg.circuits:
        name = f"training-{circuit}"
        root = Path(out) / "datasets" / name
        with EpisodeWriter(root, f"marmot/{name}", case, world.state_names, resume=resume, overwrite=overwrite,
                           side_cameras=case.side_cameras) as writer:
            start = completed_episodes(root) if resume else 0
            tasks = [Task(f"{name}/{index}", drive_training_episode, (case.name, cfg, circuit, episode_seed(seed, name, index), index))
                     for index in range(start, cfg.episodes_per_circuit)]
            for episode, ep_seed, reverse in tqdm(executor.map(tasks), total=len(tasks), desc=f"record {name}", unit="episode"):
                writer.add_episode(episode.frames, EpisodeAnnotation(
                    case.name, "training", circuit, episode.num_frames, "expert", ep_seed,
                    direction="cw" if reverse else "ccw", onset_frame=episode.onset_frame,
                    oob_frame=episode.oob_frame, laps_completed=episode.laps_completed), case.task)
        paths.append(root)
    return paths


def drive_training_episode(case_name: str, cfg: TrainingRecording, circuit: str, ep_seed: int, index: int):
    """One expert episode of a training recording (a task): (episode, seed, driven clockwise)."""
    case = get_case_study(case_name)
    world = case.world
    scenario = world.training_scenario(cfg, circuit, np.random.default_rng(ep_seed), index)
    return world.run_episode(scenario, world.expert(cfg.perturb_rate), ep_seed, case.side_cameras), ep_seed, scenario.reverse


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


def plan_evaluation(cfg: EvaluationRecording, index: ModelIndex, calibrated: list[dict] | None = None) -> dict[str, list[Drive]]:
    """Every evaluation drive, by dataset, in recording order. The original model and the mutants
    come from the model index, `auto` settings from the calibration's anomaly frontiers."""
    plan: dict[str, list[Drive]] = {}
    driving, entries = index.driving_model, index.entries

    def add(drive: Drive, times: int = 1):
        if drive.severity is not None and drive.severity.split(":")[0] == AUTO:
            if calibrated is None:
                raise MarmotError(f"{drive.anomaly}: 'auto' needs the anomaly calibration (run `marmot calibrate --run RUN` first)")
            placement = drive.severity.split(":")[1] if ":" in drive.severity else None
            setting = calibrated_setting(calibrated, drive.anomaly, drive.circuit, drive.target, placement)
            if setting is None:
                return
            drive = replace(drive, severity=setting)
        plan.setdefault(drive.dataset, []).extend([drive] * times)

    add(Drive("threshold", cfg.circuits[0], driving), cfg.threshold)
    for circuit in cfg.circuits:
        add(Drive("nominal", circuit, driving), cfg.nominal.get(circuit, 0))
        for target in TARGETS:
            for kind, severities in getattr(cfg.external_filter, target).items():
                for severity in severities:
                    setting = severity if severity == AUTO else f"{severity:g}"
                    add(Drive("external_filter", circuit, driving, target, kind, setting), cfg.external_filter.repeats)
            for spec in getattr(cfg.external_environmental, target):
                kind, _, setting = spec.partition(":")
                add(Drive("external_environmental", circuit, driving, target, kind, setting or None),
                    cfg.external_environmental.repeats)
            configs: dict[str, list[dict]] = {}
            for entry in entries:
                if entry["role"] == "mutant" and entry["mutant_set"] == target:
                    configs.setdefault(entry["belongs_to"], []).append(entry)
            for models in configs.values():
                for k in range(cfg.internal_per_config):
                    m = models[k % len(models)]
                    add(Drive("internal", circuit, m["name"], target, m["operator"], str(m["parameter"])))
    return {name: drives for name, drives in plan.items() if drives}


def record_evaluation(preset: DatasetPreset, out: Path, case, seed: int = 0, *, overwrite=False, resume=False,
                      executor: Executor = SERIAL) -> list[Path]:
    """Drive the run's models through every planned evaluation drive into out/datasets/<group>-<circuit>.

    The original model drives the threshold, nominal and external drives, each mutant its internal
    ones; an episode is misbehaving when it left the road, whatever the drive aimed at. Evaluation
    recordings hold the front camera only (the one the model drives with)."""
    models_dir = Path(out) / "models"
    cfg, world, paths = preset.evaluation, case.world, []
    remember_case_study(out, case)
    file = CalibrationFile(out)
    calibrated = file.read()["anomalies"] if file.path.is_file() else None
    for name, drives in plan_evaluation(cfg, ModelIndex(models_dir), calibrated).items():
        root = Path(out) / "datasets" / name
        with EpisodeWriter(root, f"marmot/{name}", case, world.state_names, resume=resume, overwrite=overwrite) as writer:
            start = completed_episodes(root) if resume else 0
            tasks = [Task(f"{name}/{i}", drive_evaluation_episode, (case.name, str(models_dir), cfg, drives[i], episode_seed(seed, name, i)))
                     for i in range(start, len(drives))]
            for i, (episode, scenario) in enumerate(tqdm(executor.map(tasks), total=len(tasks), desc=f"record {name}",
                                                         unit="episode"), start):
                drive, ep_seed = drives[i], episode_seed(seed, name, i)
                oob_frames, recovery_frames = oob_transitions(episode.frames["oob"])
                writer.add_episode(episode.frames, EpisodeAnnotation(
                    case.name, drive.group, drive.circuit, episode.num_frames, drive.driver, ep_seed,
                    anomaly=drive.anomaly, severity=drive.severity, target=drive.target,
                    onset_frame=0 if drive.group == "internal" else episode.onset_frame, oob_frame=episode.oob_frame,
                    direction="ccw", laps_completed=episode.laps_completed, scenario=scenario,
                    oob_frames=oob_frames, recovery_frames=recovery_frames),
                    case.task)
        paths.append(root)
    return paths


def drive_evaluation_episode(case_name: str, models: str, cfg: EvaluationRecording, drive: Drive, ep_seed: int):
    """One evaluation drive by the run's model in closed loop (a task): (episode, its scenario record)."""
    world = get_case_study(case_name).world
    model = shared_model(Path(models) / drive.driver)
    scenario = world.evaluation_scenario(cfg, drive, np.random.default_rng(ep_seed))
    episode = world.run_episode(scenario, world.model_driver(frame_by_frame(model)), ep_seed)
    return episode, world.scenario_record(scenario)
