"""`marmot record`: expert-driven training episodes into LeRobot datasets, from a preset file.

Presets are YAML files under the top-level `datasets/` folder (or any path), parsed into the
typed dataclasses below with draccus. Every episode's seed derives from (run seed, dataset,
episode index), so a resumed recording produces exactly the episodes a fresh one would.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import draccus
import numpy as np
from tqdm import tqdm

from marmot_hub.datasets import EpisodeWriter, completed_episodes
from marmot_hub.errors import MarmotError
from marmot_hub.sim.circuits import CIRCUITS
from marmot_hub.sim.drivers import Expert, ExpertConfig
from marmot_hub.sim.episode import STATE_NAMES, Scenario, run_episode

PRESET_DIR = Path(__file__).resolve().parents[1] / "datasets"
TASK = "Follow the lane between the two tape lines."


@dataclass
class TrainingRecording:
    """Expert laps on the training circuits, alternating direction, from perturbed starts."""

    circuits: list[str] = field(default_factory=lambda: ["train-1", "train-2"])
    episodes_per_circuit: int = 2
    laps: float = 1.0
    perturb_rate: float = 0.3  # expert perturbations per second
    start_lateral: float = 0.15  # m, uniform +-
    start_heading: float = 0.3  # rad, uniform +-


@dataclass
class DatasetPreset:
    training: TrainingRecording = field(default_factory=TrainingRecording)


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
    for circuit in preset.training.circuits:
        if circuit not in CIRCUITS:
            raise MarmotError(f"{path}: training.circuits: unknown circuit {circuit!r}; valid: {', '.join(CIRCUITS)}")
    return preset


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
