"""DeepCrime mutation operators used by the paper (Humbatova et al. 2021; SPEC §11).

HLR changes the learning rate; TAN flips a fraction of the pixels of every training input (the
tape mask); TCL replaces the labels of a fraction of the samples by random commands. Mutations
act on the whole training set before the train/validation split, as DeepCrime does.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from marmot_hub.errors import MarmotError, unknown
from marmot_hub.training.trainer import FitConfig

OPERATORS = ("HLR", "TAN", "TCL")


@dataclass
class Mutation:
    operator: str
    parameter: float

    def __post_init__(self):
        if self.operator not in OPERATORS:
            raise unknown("mutation operator", self.operator, OPERATORS)
        if self.operator != "HLR" and not 0 < self.parameter < 1:
            raise MarmotError(f"mutation {self.operator}: parameter is a fraction in (0, 1), got {self.parameter}")

    @property
    def slug(self) -> str:
        return f"{self.operator.lower()}-{self.parameter:g}"


def apply_mutation(mutation: Mutation | None, masks: torch.Tensor, labels: torch.Tensor, fit: FitConfig,
                   rng: np.random.Generator) -> tuple[torch.Tensor, torch.Tensor, FitConfig]:
    """The mutated (inputs, labels, training config); the originals are left untouched."""
    if mutation is None:
        return masks, labels, fit
    if mutation.operator == "HLR":
        return masks, labels, replace(fit, lr=mutation.parameter)
    if mutation.operator == "TAN":
        noisy = masks.clone()
        for start in range(0, len(noisy), 256):  # chunks keep the random field small
            chunk = noisy[start:start + 256]
            flip = torch.from_numpy(rng.random(chunk.shape, dtype=np.float32) < mutation.parameter)
            chunk ^= flip.to(chunk.dtype)
        return noisy, labels, fit
    noisy_labels = labels.clone()
    picked = torch.from_numpy(rng.random(len(labels)) < mutation.parameter)
    count = int(picked.sum())
    noisy_labels[picked, 0] = torch.from_numpy(rng.uniform(0.0, 0.5, count).astype(np.float32))
    noisy_labels[picked, 1] = torch.from_numpy(rng.uniform(-2.0, 2.0, count).astype(np.float32))
    return masks, noisy_labels, fit
