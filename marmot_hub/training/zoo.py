"""`marmot train`: every model of a preset's zoo from RUN/datasets into RUN/models.

Each model folder is written to a temporary name and renamed when complete (weights, config,
card), so an interrupted run keeps every finished model and a re-run trains only the rest.
RUN/models/index.json lists the zoo (SPEC §5).
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from marmot_hub.datasets import dataset_fingerprint, read_frames
from marmot_hub.errors import MarmotError
from marmot_hub.files import write_json_atomic
from marmot_hub.models import LeoRoverConfig, LeoRoverNet, SelfOracleAutoencoder, SelfOracleConfig
from marmot_hub.training.augment import selforacle_augment
from marmot_hub.training.cards import write_card
from marmot_hub.training.mutations import Mutation, apply_mutation
from marmot_hub.training.recipes import load_recipe
from marmot_hub.training.trainer import FitConfig, FitResult, fit

DRIVING = "leorover-dnn"
LOSS_WEIGHTS = (0.3, 0.7)  # linear, angular (paper)


@dataclass
class ModelSpec:
    """One model to train and how it relates to the others."""

    name: str
    role: str  # driving, mutant, ensemble_member, mcdropout, autoencoder
    family: str  # recipe file under training/
    config: LeoRoverConfig | SelfOracleConfig
    fit: FitConfig
    seed: int
    belongs_to: str | None = None  # the driving model or mutant configuration it serves
    mutation: Mutation | None = None
    mutant_set: str | None = None  # misbehaving / non_misbehaving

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


def plan_zoo(preset: str) -> list[ModelSpec]:
    """Every model of the preset, in training order."""
    driving, ensemble, mcdropout = load_recipe("driving", preset), load_recipe("ensemble", preset), load_recipe("mcdropout", preset)
    mutants, selforacle = load_recipe("mutants", preset), load_recipe("selforacle", preset)
    mc_config = LeoRoverConfig(dropout=mcdropout.dropout, mc_dropout=True)
    specs = [ModelSpec(DRIVING, "driving", "driving", LeoRoverConfig(), driving.fit, model_seed(DRIVING))]
    for i in range(1, ensemble.members + 1):
        name = f"{DRIVING}-ensemble-{i}"
        specs.append(ModelSpec(name, "ensemble_member", "ensemble", LeoRoverConfig(), ensemble.fit, model_seed(name), DRIVING))
    specs.append(ModelSpec(f"{DRIVING}-mcdropout", "mcdropout", "mcdropout", mc_config, mcdropout.fit, model_seed(f"{DRIVING}-mcdropout"), DRIVING))
    for mutant_set, mutations in (("misbehaving", mutants.misbehaving), ("non_misbehaving", mutants.non_misbehaving)):
        for mutation in mutations:
            group = f"mutant-{mutation.slug}"
            for k in range(1, mutants.models_per_config + 1):
                specs.append(ModelSpec(f"{group}-{k}", "mutant", "mutants", LeoRoverConfig(), mutants.fit,
                                       model_seed(f"{group}-{k}"), group, mutation, mutant_set))
            if mutants.mcdropout:
                specs.append(ModelSpec(f"{group}-mcdropout", "mcdropout", "mutants", mc_config, mutants.fit,
                                       model_seed(f"{group}-mcdropout"), group, mutation, mutant_set))
    for kind in selforacle.kinds:
        for s in range(1, selforacle.seeds + 1):
            name = f"selforacle-{kind.lower()}" + (f"-{s}" if selforacle.seeds > 1 else "")
            specs.append(ModelSpec(name, "autoencoder", "selforacle", SelfOracleConfig(kind=kind),
                                   selforacle.fit, model_seed(name), DRIVING))
    return specs


def driving_loss(model, masks, labels):
    error = (model(masks).float() - labels) ** 2
    return LOSS_WEIGHTS[0] * error[:, 0].mean() + LOSS_WEIGHTS[1] * error[:, 1].mean()


def autoencoder_loss(model, images, _):
    recon, kl = model(images)
    loss = ((recon.float() - images.float() / 255) ** 2).mean()
    return loss if kl is None else loss + kl.float() / recon[0].numel()


class TrainingSet:
    """The training recordings, decoded once; model inputs derived once and held as uint8."""

    def __init__(self, run: Path):
        roots = sorted((Path(run) / "datasets").glob("training-*"))
        if not roots:
            raise MarmotError(f"{Path(run) / 'datasets'}: no training datasets (run `marmot record --preset P --out {run}` first)")
        parts = [read_frames(root) for root in roots]
        self.sources = [{"name": root.name, "sha256": dataset_fingerprint(root), "frames": len(p["action"])}
                        for root, p in zip(roots, parts)]
        self.frames = np.concatenate([p["image"] for p in parts])
        self.labels = torch.from_numpy(np.concatenate([p["action"] for p in parts]))
        self._masks = self._yuv = None

    @property
    def masks(self) -> torch.Tensor:
        if self._masks is None:
            self._masks = LeoRoverNet(LeoRoverConfig()).preprocess(self.frames)
        return self._masks

    @property
    def yuv(self) -> torch.Tensor:
        if self._yuv is None:
            self._yuv = SelfOracleAutoencoder(SelfOracleConfig()).preprocess(self.frames)
        return self._yuv


def train_model(spec: ModelSpec, data: TrainingSet, augment_fraction: float) -> tuple[torch.nn.Module, FitResult]:
    """A freshly initialised model of the spec, trained on the (mutated) training set."""
    torch.manual_seed(spec.seed)
    if isinstance(spec.config, LeoRoverConfig):
        model = LeoRoverNet(spec.config)
        masks, labels, cfg = apply_mutation(spec.mutation, data.masks, data.labels, spec.fit, np.random.default_rng(spec.seed))
        return model, fit(model, driving_loss, masks, labels, cfg, spec.seed, spec.name)
    model = SelfOracleAutoencoder(spec.config)
    return model, fit(model, autoencoder_loss, data.yuv, None, spec.fit, spec.seed, spec.name, selforacle_augment(augment_fraction))


def train_zoo(preset: str, run: Path) -> list[dict]:
    """Train every model of the preset not yet in RUN/models; returns the index."""
    models = Path(run) / "models"
    models.mkdir(parents=True, exist_ok=True)
    specs = plan_zoo(preset)
    index_file = models / "index.json"
    index = {e["name"]: e for e in json.loads(index_file.read_text())} if index_file.exists() else {}
    augment_fraction = load_recipe("selforacle", preset).augment_fraction
    data = None
    for spec in tqdm(specs, desc="train zoo", unit="model"):
        final = models / spec.name
        if spec.name in index and (final / "model.safetensors").is_file():
            continue
        data = data or TrainingSet(run)
        model, result = train_model(spec, data, augment_fraction)
        tmp = models / f".tmp-{spec.name}"
        shutil.rmtree(tmp, ignore_errors=True)
        model.save_pretrained(tmp)
        write_card(tmp, spec, result, preset, data.sources)
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
        index[spec.name] = spec.index_entry(result)
        write_json_atomic(index_file, [index[s.name] for s in specs if s.name in index])
    return [index[s.name] for s in specs]

