"""DeepCrime mutation operators (Humbatova et al. 2021; SPEC §11), one registered function each.

The paper's three: HLR changes the learning rate; TAN flips a fraction of the pixels of every
training input (the tape mask); TCL replaces the labels of a fraction of the samples by random
commands. DeepCrime's operators of inadequate training data and training: TUD drops a fraction of
the sharp-turn samples (unbalanced data), TRD a fraction of all samples, HNE trains fewer epochs.
Mutations act on the whole training set before the train/validation split, as DeepCrime does. A
new operator is one `@operator` function: (parameter, inputs, labels, fit config, rng, steering
column) -> (inputs, labels, fit config).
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
    mutate: Callable[[float, torch.Tensor, torch.Tensor, FitConfig, np.random.Generator, int],
                     tuple[torch.Tensor, torch.Tensor, FitConfig]]
    parameter: str  # "fraction": in (0, 1); "positive": > 0; "count": an integer >= 1
    weak: float | None  # the mutant search's range: from a value expected to be harmless (None: the
    strong: float  # recipe's epochs) to the strongest it tries
    log: bool = False  # search on a log scale (learning rates)

    def check(self, value: float) -> str | None:
        """Why a parameter value is invalid, or None."""
        valid = {"fraction": 0 < value < 1, "positive": value > 0, "count": value >= 1 and float(value).is_integer()}
        return None if valid[self.parameter] else {"fraction": "a fraction in (0, 1)", "positive": "positive",
                                                   "count": "an integer >= 1"}[self.parameter]


OPERATORS: dict[str, Operator] = {}


def operator(name: str, parameter: str = "fraction", weak: float | None = 0.05, strong: float = 0.95, log: bool = False):
    """Decorator registering a mutation operator under its DeepCrime name, with the range the
    mutant search bisects."""

    def wrap(mutate):
        OPERATORS[name] = Operator(name, mutate, parameter, weak, strong, log)
        return mutate

    return wrap


def _keep(inputs, labels, keep: np.ndarray):
    index = torch.from_numpy(np.flatnonzero(keep))
    return inputs[index], labels if labels is None else labels[index]


@operator("HLR", parameter="positive", weak=0.002, strong=0.1, log=True)
def change_learning_rate(lr, inputs, labels, fit, rng, steering):
    return inputs, labels, replace(fit, lr=lr)


@operator("HNE", parameter="count", weak=None, strong=1)
def change_epochs(epochs, inputs, labels, fit, rng, steering):
    """Train for `epochs` epochs (early stopping as before)."""
    return inputs, labels, replace(fit, epochs=int(epochs))


@operator("TRD")
def reduce_training_data(rate, inputs, labels, fit, rng, steering):
    """Drop a fraction `rate` of the samples, uniformly at random."""
    return (*_keep(inputs, labels, rng.random(len(inputs)) >= rate), fit)


SHARP_TURN_QUANTILE = 0.75  # TUD: the samples steering hardest (top quarter of |steering|) are the sharp turns


@operator("TUD", strong=0.99)
def unbalance_training_data(rate, inputs, labels, fit, rng, steering):
    """Drop a fraction `rate` of the sharp-turn samples: the data under-represents sharp turns."""
    magnitude = labels[:, steering].abs().numpy()
    sharp = magnitude >= np.quantile(magnitude, SHARP_TURN_QUANTILE)
    return (*_keep(inputs, labels, ~sharp | (rng.random(len(inputs)) >= rate)), fit)


@operator("TAN", weak=0.02, strong=0.5)
def add_input_noise(rate, masks, labels, fit, rng, steering):
    """Flip (1 - p) a fraction `rate` of the pixels of every (binary mask) input."""
    noisy = masks.clone()
    for start in range(0, len(noisy), 256):  # chunks keep the random field small
        chunk = noisy[start:start + 256]
        flip = torch.from_numpy(rng.random(chunk.shape, dtype=np.float32) < rate)
        chunk ^= flip.to(chunk.dtype)
    return noisy, labels, fit


@operator("TCL")
def change_labels(rate, inputs, labels, fit, rng, steering):
    """Random commands (linear U[0, 0.5), angular U[-2, 2)) for a fraction `rate` of the samples."""
    noisy_labels = labels.clone()
    picked = torch.from_numpy(rng.random(len(labels)) < rate)
    count = int(picked.sum())
    noisy_labels[picked, 0] = torch.from_numpy(rng.uniform(0.0, 0.5, count).astype(np.float32))
    noisy_labels[picked, 1] = torch.from_numpy(rng.uniform(-2.0, 2.0, count).astype(np.float32))
    return inputs, noisy_labels, fit


AUTO = "auto"  # a parameter the mutant search finds


@dataclass
class Mutation:
    operator: str
    parameter: float | str  # a number, or `auto`

    def __post_init__(self):
        if self.operator not in OPERATORS:
            raise unknown("mutation operator", self.operator, OPERATORS)
        if self.parameter == AUTO:
            return
        if isinstance(self.parameter, str):
            raise MarmotError(f"mutation {self.operator}: parameter must be a number or 'auto', got {self.parameter!r}")
        problem = OPERATORS[self.operator].check(self.parameter)
        if problem:
            raise MarmotError(f"mutation {self.operator}: parameter is {problem}, got {self.parameter}")

    @property
    def slug(self) -> str:
        return f"{self.operator.lower()}-{self.parameter:g}"


def apply_mutation(mutation: Mutation | None, inputs: torch.Tensor, labels: torch.Tensor, fit: FitConfig,
                   rng: np.random.Generator, steering: int) -> tuple[torch.Tensor, torch.Tensor, FitConfig]:
    """The mutated (inputs, labels, training config); the originals are left untouched.
    `steering`: the labels' steering column."""
    if mutation is None:
        return inputs, labels, fit
    return OPERATORS[mutation.operator].mutate(mutation.parameter, inputs, labels, fit, rng, steering)
