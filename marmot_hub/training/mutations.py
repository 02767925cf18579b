"""DeepCrime mutation operators (Humbatova et al. 2021; SPEC §11), one registered function each.

The paper's three: HLR changes the learning rate; TAN flips a fraction of the pixels of every
training input (the tape mask); TCL replaces the labels of a fraction of the samples by random
commands. DeepCrime's operators of inadequate training data and training: TUD drops a fraction of
the sharp-turn samples (unbalanced data), TRD a fraction of all samples, HNE trains fewer epochs.
Mutations act on the whole training set before the train/validation split, as DeepCrime does. A
new operator is one `@operator` function: (parameter, inputs, labels, fit config, rng, steering
column) -> (inputs, labels, fit config).

DeepCrime's network mutations that ThirdEye applied to Dave-2 change the model's config instead
(`@network_operator`: (parameter, config) -> config): ACH a layer's activation, RAW adds weight
regularisation to a layer, RCD changes the dropout rate, LCH the loss; the layers are those
DeepCrime's Udacity properties name.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import torch

from marmot_hub.errors import MarmotError, unknown
from marmot_hub.training.trainer import FitConfig


def _unchanged(parameter, inputs, labels, fit, rng, steering):
    return inputs, labels, fit


@dataclass(frozen=True)
class Operator:
    name: str
    mutate: Callable[[float, torch.Tensor, torch.Tensor, FitConfig, np.random.Generator, int],
                     tuple[torch.Tensor, torch.Tensor, FitConfig]]
    parameter: str  # "fraction": in (0, 1); "rate": in (0, 1]; "positive": > 0; "count": an integer >= 1; "choice"
    weak: float | None  # the mutant search's range: from a value expected to be harmless (None: the
    strong: float | None  # recipe's epochs) to the strongest it tries (None: not searchable)
    log: bool = False  # search on a log scale (learning rates)
    configure: Callable | None = None  # network mutations: (parameter, model config) -> model config
    choices: tuple[str, ...] = ()  # the values of a "choice" parameter

    def check(self, value) -> str | None:
        """Why a parameter value is invalid, or None."""
        if self.parameter == "choice":
            return None if value in self.choices else f"one of {', '.join(self.choices)}"
        if isinstance(value, str):
            return "a number or 'auto'"
        valid = {"fraction": 0 < value < 1, "rate": 0 < value <= 1, "positive": value > 0,
                 "count": value >= 1 and float(value).is_integer()}
        return None if valid[self.parameter] else {"fraction": "a fraction in (0, 1)", "rate": "a rate in (0, 1]",
                                                   "positive": "positive", "count": "an integer >= 1"}[self.parameter]


OPERATORS: dict[str, Operator] = {}


def operator(name: str, parameter: str = "fraction", weak: float | None = 0.05, strong: float = 0.95, log: bool = False):
    """Decorator registering a mutation operator under its DeepCrime name, with the range the
    mutant search bisects."""

    def wrap(mutate):
        OPERATORS[name] = Operator(name, mutate, parameter, weak, strong, log)
        return mutate

    return wrap


def network_operator(name: str, parameter: str = "choice", choices: tuple[str, ...] = ()):
    """Decorator registering a mutation of the network itself: (parameter, config) -> config."""

    def wrap(configure):
        OPERATORS[name] = Operator(name, _unchanged, parameter, None, None, configure=configure, choices=choices)
        return configure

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
    """Random commands (linear U[0, 0.5), angular U[-2, 2)) for a fraction `rate` of the samples
    (the paper's LeoRover form). A model with the steering as its only output (Dave-2) gets
    DeepCrime's regression form instead: Gaussian noise of std(labels) x `rate` on every label."""
    if labels.shape[1] == 1:
        noise = rng.normal(0.0, float(labels.std()) * rate, labels.shape).astype(np.float32)
        return inputs, labels + torch.from_numpy(noise), fit
    noisy_labels = labels.clone()
    picked = torch.from_numpy(rng.random(len(labels)) < rate)
    count = int(picked.sum())
    noisy_labels[picked, 0] = torch.from_numpy(rng.uniform(0.0, 0.5, count).astype(np.float32))
    noisy_labels[picked, 1] = torch.from_numpy(rng.uniform(-2.0, 2.0, count).astype(np.float32))
    return inputs, noisy_labels, fit


ACTIVATION_LAYER, REGULARISED_LAYER, DROPOUT_LAYER = "4", "3", "6"  # DeepCrime's Udacity properties (Keras layer index)


@network_operator("ACH", choices=("exponential", "hard_sigmoid", "relu", "selu", "sigmoid", "softmax", "softsign", "tanh"))
def change_activation_function(activation, config):
    return replace(config, layer_activation={**config.layer_activation, ACTIVATION_LAYER: activation})


@network_operator("RAW", choices=("l1", "l2", "l1_l2"))
def add_weights_regularisation(kind, config):
    return replace(config, layer_regularisation={**config.layer_regularisation, REGULARISED_LAYER: kind})


@network_operator("RCD", parameter="rate")
def change_dropout_rate(rate, config):
    """The rate of the dropout layer (Keras layer 6, after the convolutions). Only that layer: a
    mutant's MC-dropout twin keeps its own rate after every other layer. A rate outside (0, 1) is no
    dropout, as in the Keras DeepCrime trained ThirdEye's mutants with (2.2: `Dropout.call` passes
    its input through unless 0 < rate < 1; tf.keras refuses a rate of 1), so RCD 1.0 drops nothing."""
    rate = float(rate)
    return replace(config, layer_dropout={**config.layer_dropout, DROPOUT_LAYER: rate if 0 < rate < 1 else 0.0})


@network_operator("LCH", choices=("mae",))
def change_loss_function(loss, config):
    return replace(config, loss=loss)


AUTO = "auto"  # a parameter the mutant search finds


@dataclass
class Mutation:
    operator: str
    parameter: float | str  # a number, or `auto`

    def __post_init__(self):
        if self.operator not in OPERATORS:
            raise unknown("mutation operator", self.operator, OPERATORS)
        op = OPERATORS[self.operator]
        if self.parameter == AUTO:
            if op.strong is None:
                raise MarmotError(f"mutation {self.operator}: has no search range; give its parameter")
            return
        problem = op.check(self.parameter)
        if problem:
            raise MarmotError(f"mutation {self.operator}: parameter is {problem}, got {self.parameter}")

    @property
    def slug(self) -> str:
        value = self.parameter if isinstance(self.parameter, str) else f"{self.parameter:g}"
        return f"{self.operator.lower()}-{value}"

    def configure(self, config):
        """The model config this mutation trains (network mutations change it, the others keep it)."""
        op = OPERATORS[self.operator]
        return config if op.configure is None else op.configure(self.parameter, config)


def apply_mutation(mutation: Mutation | None, inputs: torch.Tensor, labels: torch.Tensor, fit: FitConfig,
                   rng: np.random.Generator, steering: int) -> tuple[torch.Tensor, torch.Tensor, FitConfig]:
    """The mutated (inputs, labels, training config); the originals are left untouched.
    `steering`: the labels' steering column."""
    if mutation is None:
        return inputs, labels, fit
    return OPERATORS[mutation.operator].mutate(mutation.parameter, inputs, labels, fit, rng, steering)
