"""Training recipes: one YAML file per model family, shipped with each case study, one section per preset."""

from __future__ import annotations

from dataclasses import dataclass, field
import yaml

from marmot_hub.configs import decode_config
from marmot_hub.errors import MarmotError, one_line
from marmot_hub.frontier.mutants import MutantSearchConfig
from marmot_hub.models import AUTOENCODERS
from marmot_hub.training.mutations import Mutation
from marmot_hub.training.trainer import FitConfig


@dataclass
class DrivingRecipe:
    """The case study's original driving model."""

    augment_fraction: float = 0.0  # ThirdEye's driving augmentation on this fraction of samples (Dave-2: 0.6)
    fit: FitConfig = field(default_factory=FitConfig)


@dataclass
class EnsembleRecipe:
    """Members differing in initialisation seed and train/validation split."""

    members: int = 10
    augment_fraction: float = 0.0
    fit: FitConfig = field(default_factory=FitConfig)


@dataclass
class MCDropoutRecipe:
    """A driving model with dropout between all layers, sampled `passes` times at inference (the
    paper: 16; the number travels in the model's config, so every user of the model samples alike)."""

    dropout: float = 0.1
    passes: int = 16
    augment_fraction: float = 0.0
    fit: FitConfig = field(default_factory=FitConfig)

    def config_changes(self) -> dict:
        """What makes a driving model's config this recipe's MC-dropout variant."""
        return {"dropout": self.dropout, "mc_dropout": True, "mc_passes": self.passes}


@dataclass
class MutantRecipe:
    """DeepCrime mutants: strong parameters for the misbehaving set, milder ones for the rest;
    `parameter: auto` takes the mutant search's (weakest killed, strongest not killed)."""

    models_per_config: int = 10
    search: MutantSearchConfig = field(default_factory=MutantSearchConfig)
    misbehaving: list[Mutation] = field(default_factory=list)
    non_misbehaving: list[Mutation] = field(default_factory=list)
    mcdropout: bool = True  # an MC-dropout counterpart per mutant configuration
    # After the evaluation drives, every configuration whose drive left the road is trained up to
    # this many seeds, with its MC-dropout counterpart: what the Ensemble and MC Dropout monitors
    # of that drive need where `models_per_config` is 1 (0: nothing more is trained).
    companion_seeds: int = 0
    augment_fraction: float = 0.0
    fit: FitConfig = field(default_factory=FitConfig)


@dataclass
class SelfOracleRecipe:
    kinds: list[str] = field(default_factory=lambda: list(AUTOENCODERS))
    seeds: int = 1
    augment_fraction: float = 0.6
    fit: FitConfig = field(default_factory=FitConfig)


FAMILIES = {"driving": DrivingRecipe, "ensemble": EnsembleRecipe, "mcdropout": MCDropoutRecipe,
            "mutants": MutantRecipe, "selforacle": SelfOracleRecipe}


def load_recipe(family: str, preset: str, case):
    """The preset's section of the case study's recipe <family>.yaml as its typed recipe."""
    path = case.recipe_file(family)
    try:
        sections = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise MarmotError(f"{path}: unreadable recipe ({one_line(exc)})") from None
    if not isinstance(sections, dict) or preset not in sections:
        valid = ", ".join(sections) if isinstance(sections, dict) else "none"
        raise MarmotError(f"{path}: no section for preset {preset!r}; valid: {valid}")
    recipe = decode_config(FAMILIES[family], sections[preset], f"{path}: [{preset}]")
    if family == "selforacle" and set(recipe.kinds) - set(AUTOENCODERS):
        raise MarmotError(f"{path}: [{preset}] kinds: unknown {sorted(set(recipe.kinds) - set(AUTOENCODERS))}; "
                          f"valid: {', '.join(AUTOENCODERS)}")
    return recipe
