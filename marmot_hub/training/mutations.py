"""DeepCrime mutation operators (Humbatova et al. 2021; SPEC §11), one registered function each.

HLR changes the learning rate; TAN flips a fraction of the pixels of every training input (the
tape mask); TCL replaces the labels of a fraction of the samples by random commands. Mutations
act on the whole training set before the train/validation split, as DeepCrime does. A new
operator is one `@operator` function: (parameter, inputs, labels, fit config, rng) -> the same.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import torch

from marmot_hub.errors import MarmotError, unknown
from marmot_hub.training.trainer import FitConfig


@dataclass(frozen=True)
class Operator:
    name: str
    mutate: Callable[[float, torch.Tensor, torch.Tensor, FitConfig, np.random.Generator],
                     tuple[torch.Tensor, torch.Tensor, FitConfig]]
    fraction: bool  # the parameter is a fraction in (0, 1)


OPERATORS: dict[str, Operator] = {}


def operator(name: str, fraction: bool = True):
    """Decorator registering a mutation operator under its DeepCrime name."""

    def wrap(mutate):
        OPERATORS[name] = Operator(name, mutate, fraction)
        return mutate

    return wrap


@operator("HLR", fraction=False)
def change_learning_rate(lr, inputs, labels, fit, rng):
    return inputs, labels, replace(fit, lr=lr)


@operator("TAN")
def add_input_noise(rate, masks, labels, fit, rng):
    """Flip (1 - p) a fraction `rate` of the pixels of every (binary mask) input."""
    noisy = masks.clone()
    for start in range(0, len(noisy), 256):  # chunks keep the random field small
        chunk = noisy[start:start + 256]
        flip = torch.from_numpy(rng.random(chunk.shape, dtype=np.float32) < rate)
        chunk ^= flip.to(chunk.dtype)
    return noisy, labels, fit


@operator("TCL")
def change_labels(rate, inputs, labels, fit, rng):
    """Random commands (linear U[0, 0.5), angular U[-2, 2)) for a fraction `rate` of the samples."""
    noisy_labels = labels.clone()
    picked = torch.from_numpy(rng.random(len(labels)) < rate)
    count = int(picked.sum())
    noisy_labels[picked, 0] = torch.from_numpy(rng.uniform(0.0, 0.5, count).astype(np.float32))
    noisy_labels[picked, 1] = torch.from_numpy(rng.uniform(-2.0, 2.0, count).astype(np.float32))
    return inputs, noisy_labels, fit


@dataclass
class Mutation:
    operator: str
    parameter: float

    def __post_init__(self):
        if self.operator not in OPERATORS:
            raise unknown("mutation operator", self.operator, OPERATORS)
        if OPERATORS[self.operator].fraction and not 0 < self.parameter < 1:
            raise MarmotError(f"mutation {self.operator}: parameter is a fraction in (0, 1), got {self.parameter}")

    @property
    def slug(self) -> str:
        return f"{self.operator.lower()}-{self.parameter:g}"


def apply_mutation(mutation: Mutation | None, inputs: torch.Tensor, labels: torch.Tensor, fit: FitConfig,
                   rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor, FitConfig]:
    """The mutated (inputs, labels, training config); the originals are left untouched."""
    if mutation is None:
        return inputs, labels, fit
    return OPERATORS[mutation.operator].mutate(mutation.parameter, inputs, labels, fit, rng)
