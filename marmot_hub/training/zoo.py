"""`marmot train`: every model of a preset's zoo from RUN/datasets into RUN/models.

Each model folder is written to a temporary name and renamed when complete (weights, config,
card), so an interrupted run keeps every finished model and a re-run trains only the rest.
RUN/models/index.json lists the zoo (SPEC §5).
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from marmot_hub.datasets import dataset_fingerprint, read_episodes, read_frames
from marmot_hub.errors import MarmotError
from marmot_hub.executor import SERIAL, Executor, Task
from marmot_hub.faults import failpoint
from marmot_hub.models import ModelIndex, build_model
from marmot_hub.training.augment import driving_augment, selforacle_augment
from marmot_hub.training.cards import write_card
from marmot_hub.training.mutations import AUTO, Mutation, apply_mutation
from marmot_hub.training.recipes import MCDropoutRecipe, load_recipe
from marmot_hub.training.trainer import FitConfig, FitResult, fit


@dataclass
class ModelSpec:
    """One model to train and how it relates to the others."""

    name: str
    role: str  # driving, mutant, ensemble_member, mcdropout, autoencoder
    family: str  # recipe file of the case study
    config: object  # the model's config dataclass (its `architecture` names the class)
    fit: FitConfig
    seed: int
    belongs_to: str | None = None  # the driving model or mutant configuration it serves
    mutation: Mutation | None = None
    mutant_set: str | None = None  # misbehaving / non_misbehaving
    augment: float = 0.0  # fraction of training samples augmented (SelfOracle's or, for driving models, ThirdEye's)

    def index_entry(self, result: FitResult) -> dict:
        return {
            "name": self.name, "role": self.role, "architecture": self.config.architecture,
            "kind": getattr(self.config, "kind", None), "mc_dropout": getattr(self.config, "mc_dropout", False),
            "operator": self.mutation.operator if self.mutation else None,
            "parameter": self.mutation.parameter if self.mutation else None,
            "mutant_set": self.mutant_set, "seed": self.seed, "belongs_to": self.belongs_to,
            "val_loss": round(result.val_loss, 6), "epochs": result.epochs, "train_seconds": round(result.seconds, 1),
        }


def model_seed(name: str) -> int:
    return int(np.random.SeedSequence(list(name.encode())).generate_state(1)[0] % 2**31)


def plan_zoo(preset: str, case) -> list[ModelSpec]:
    """Every model of the case study's preset, in training order: the autoencoders first, since
    SelfOracle's CAE is a zoo's longest training (about 4x a Dave-2 mutant's) and a pool of workers
    finishes soonest when its longest task starts first."""
    recipe = {family: load_recipe(family, preset, case) for family in ("driving", "ensemble", "mcdropout", "mutants", "selforacle")}
    driving, ensemble, mcdropout = recipe["driving"], recipe["ensemble"], recipe["mcdropout"]
    mutants, selforacle = recipe["mutants"], recipe["selforacle"]
    original, config = case.driving_model, case.driving_config()
    mc_config = case.driving_config(**mcdropout.config_changes())
    specs = []
    for kind in selforacle.kinds:
        for s in range(1, selforacle.seeds + 1):
            name = f"selforacle-{kind.lower()}" + (f"-{s}" if selforacle.seeds > 1 else "")
            specs.append(ModelSpec(name, "autoencoder", "selforacle", case.autoencoder_config(kind), selforacle.fit,
                                   model_seed(name), original, augment=selforacle.augment_fraction))
    specs.append(ModelSpec(original, "driving", "driving", config, driving.fit, model_seed(original),
                           augment=driving.augment_fraction))
    for i in range(1, ensemble.members + 1):
        name = f"{original}-ensemble-{i}"
        specs.append(ModelSpec(name, "ensemble_member", "ensemble", config, ensemble.fit, model_seed(name), original,
                               augment=ensemble.augment_fraction))
    specs.append(ModelSpec(f"{original}-mcdropout", "mcdropout", "mcdropout", mc_config, mcdropout.fit,
                           model_seed(f"{original}-mcdropout"), original, augment=mcdropout.augment_fraction))
    for mutant_set, mutations in (("misbehaving", mutants.misbehaving), ("non_misbehaving", mutants.non_misbehaving)):
        for mutation in mutations:
            if mutation.parameter != AUTO:  # `auto` ones come from the mutant search
                specs += mutant_specs(mutation, mutant_set, mutants, case, mcdropout=mcdropout if mutants.mcdropout else None)
    return specs


def mutant_specs(mutation: Mutation, mutant_set: str | None, recipe, case, *, seeds: bool = True,
                 mcdropout: MCDropoutRecipe | None = None) -> list[ModelSpec]:
    """The models of one mutant configuration: its seeds and (optionally) its MC-dropout counterpart."""
    group, specs = f"mutant-{mutation.slug}", []
    for k in range(1, recipe.models_per_config + 1 if seeds else 1):
        specs.append(ModelSpec(f"{group}-{k}", "mutant", "mutants", mutation.configure(case.driving_config()), recipe.fit,
                               model_seed(f"{group}-{k}"), group, mutation, mutant_set, recipe.augment_fraction))
    if mcdropout is not None:
        specs.append(ModelSpec(f"{group}-mcdropout", "mcdropout", "mutants",
                               mutation.configure(case.driving_config(**mcdropout.config_changes())),
                               recipe.fit, model_seed(f"{group}-mcdropout"), group, mutation, mutant_set, recipe.augment_fraction))
    return specs


class TrainingSet:
    """The training recordings, decoded once; each model family's inputs derived once and held as uint8."""

    def __init__(self, run: Path):
        roots = sorted((Path(run) / "datasets").glob("training-*"))
        if not roots:
            raise MarmotError(f"{Path(run) / 'datasets'}: no training datasets (run `marmot record --preset P --out {run}` first)")
        parts = [read_frames(root) for root in roots]
        self.sources = [{"name": root.name, "sha256": dataset_fingerprint(root), "frames": len(p["action"])}
                        for root, p in zip(roots, parts)]
        self.frames = np.concatenate([p["image"] for p in parts])
        self.labels = torch.from_numpy(np.concatenate([p["action"] for p in parts]))
        sides = all("image_left" in p for p in parts)  # Udacity-style data: left and right cameras too
        self.sides = [np.concatenate([p[name] for p in parts]) for name in ("image_left", "image_right")] if sides else []
        self._inputs = {}

    def inputs(self, model) -> torch.Tensor:
        """The frames as the model's preprocessing gives them (shared by models of one input config);
        for a driving model on data with side cameras (N, 3, ...): centre, left, right."""
        key = (type(model), *(repr(getattr(model.config, f)) for f in model.preprocess_fields))
        if key not in self._inputs:
            cameras = [self.frames, *self.sides] if model.drives else [self.frames]
            inputs = [model.preprocess(frames) for frames in cameras]
            self._inputs[key] = torch.stack(inputs, 1) if len(inputs) > 1 else inputs[0]
        return self._inputs[key]


def train_model(spec: ModelSpec, data: TrainingSet) -> tuple[torch.nn.Module, FitResult]:
    """A freshly initialised model of the spec, trained on the (mutated) training set."""
    torch.manual_seed(spec.seed)
    model = build_model(spec.config)
    labels = data.labels if model.drives else None
    inputs, labels, cfg = apply_mutation(spec.mutation, data.inputs(model), labels, spec.fit, np.random.default_rng(spec.seed),
                                         model.steering_index if model.drives else None)
    augment = None
    if spec.augment and model.drives:
        augment = driving_augment(spec.augment, model.steering_index, data.frames.shape[1:3], model.input_span[0])
    elif spec.augment:
        augment = selforacle_augment(spec.augment, model.config.colour)
    return model, fit(model, type(model).training_loss, inputs, labels, cfg, spec.seed, spec.name, augment)


def train_models(specs: list[ModelSpec], preset: str, run: Path, case, desc: str = "train zoo",
                 executor: Executor = SERIAL) -> list[dict]:
    """Train the specs not yet in RUN/models and add them to the index, keeping its other entries;
    returns the specs' entries. Each model is trained (a task) into a temporary folder that is
    renamed into place here once complete, in spec order."""
    models = Path(run) / "models"
    models.mkdir(parents=True, exist_ok=True)
    index_file = ModelIndex(models)
    order = [e["name"] for e in index_file.entries] if index_file.exists() else []
    index = {e["name"]: e for e in index_file.entries} if index_file.exists() else {}
    todo = [s for s in specs if not (s.name in index and (models / s.name / "model.safetensors").is_file())]
    tasks = [Task(spec.name, train_into_folder, (spec, preset, str(run), case.name)) for spec in todo]
    for spec, entry in tqdm(zip(todo, executor.map(tasks)), total=len(todo), desc=desc, unit="model", leave=False):
        final = models / spec.name
        shutil.rmtree(final, ignore_errors=True)
        os.replace(models / f".tmp-{spec.name}", final)
        index[spec.name] = entry
        order += [spec.name] if spec.name not in order else []
        index_file.write([index[name] for name in order])
    return [index[s.name] for s in specs]


def train_into_folder(spec: ModelSpec, preset: str, run: str, case_name: str) -> dict:
    """Train one model (a task) into RUN/models/.tmp-<name> (weights, config, card); its index entry."""
    from marmot_hub.case_studies import get_case_study

    data = training_set(Path(run))
    model, result = train_model(spec, data)
    tmp = Path(run) / "models" / f".tmp-{spec.name}"
    shutil.rmtree(tmp, ignore_errors=True)
    model.save_pretrained(tmp)
    failpoint("model-save")
    write_card(tmp, spec, result, preset, data.sources, get_case_study(case_name))
    return spec.index_entry(result)


@lru_cache(maxsize=1)
def _training_set(run: str, stamp: tuple) -> TrainingSet:
    return TrainingSet(Path(run))


def training_set(run: Path) -> TrainingSet:
    """The run's training set, decoded once per process (again when its data files change)."""
    files = sorted((Path(run) / "datasets").glob("training-*/data/**/*.parquet"))
    return _training_set(str(run), tuple((str(f), f.stat().st_mtime_ns, f.stat().st_size) for f in files))


def release_training_set() -> None:
    """Free this process's decoded training set once a stage's trainings are done (the later
    stages do not need it)."""
    _training_set.cache_clear()


def train_zoo(preset: str, run: Path, case, executor: Executor = SERIAL) -> list[dict]:
    """Train every model of the case study's preset not yet in RUN/models; returns their entries."""
    entries = train_models(plan_zoo(preset, case), preset, run, case, executor=executor)
    release_training_set()
    return entries


def failing_mutants(run: Path) -> list[str]:
    """The mutant models whose evaluation drive left the road, from the run's recorded annotations."""
    drivers = [e["driver"] for root in sorted((Path(run) / "datasets").glob("*/meta/info.json"))
               for e in read_episodes(root.parent.parent) if e.get("group") == "internal" and e.get("oob_frame") is not None]
    return list(dict.fromkeys(drivers))


def plan_companions(preset: str, run: Path, case) -> list[ModelSpec]:
    """The seeds up to the mutants recipe's `companion_seeds`, and the MC-dropout counterpart, of
    every mutant configuration whose evaluation drive left the road: the models a zoo with that
    many seeds per configuration would hold for it (same names, so the same seeds and weights)."""
    recipe = load_recipe("mutants", preset, case)
    if recipe.companion_seeds <= 0:
        return []
    seeds = replace(recipe, models_per_config=max(recipe.companion_seeds, recipe.models_per_config))
    mcdropout = load_recipe("mcdropout", preset, case)
    index = ModelIndex(Path(run) / "models")
    configs = {index.entry(name)["belongs_to"]: index.entry(name) for name in failing_mutants(run)}
    return [spec for entry in configs.values()
            for spec in mutant_specs(Mutation(entry["operator"], entry["parameter"]), entry["mutant_set"], seeds, case,
                                     mcdropout=mcdropout)]


def train_companions(preset: str, run: Path, case, executor: Executor = SERIAL) -> list[dict]:
    """Train the companions of the failing mutant configurations (plan_companions) not yet in RUN/models."""
    entries = train_models(plan_companions(preset, run, case), preset, run, case, desc="mutant companions", executor=executor)
    release_training_set()
    return entries
