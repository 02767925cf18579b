"""MarMot's metamorphic relations (paper §3, SPEC §9): an input relation on the uint8 RGB frame
and an output relation on the steering. Add one by registering a `MetamorphicRelation`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

from marmot_hub.errors import unknown


@dataclass(frozen=True)
class MetamorphicRelation:
    """transform(frames (N,H,W,3) uint8, rng) -> follow-up frames; expected(source steering) -> follow-up steering."""

    name: str
    transform_batch: Callable[[np.ndarray, np.random.Generator], np.ndarray]
    expected: Callable[[np.ndarray], np.ndarray] = lambda steering: steering

    def transform(self, frame: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One frame (H, W, 3) -> its follow-up (SPEC §12)."""
        return self.transform_batch(frame[None], rng)[0]


def reduce_brightness(frames, rng, amount: int = 77):
    """Subtract `amount` from every channel value, saturating at 0."""
    return np.maximum(frames, np.uint8(amount)) - np.uint8(amount)


def increase_contrast(frames, rng, saturation: int = 50):
    """HSV (OpenCV), saturation of every pixel set to `saturation`, back to RGB."""
    flat = frames.reshape(-1, frames.shape[2], 3)
    hsv = cv2.cvtColor(flat, cv2.COLOR_RGB2HSV)
    hsv[..., 1] = saturation
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).reshape(frames.shape)


def add_noise(frames, rng, max_rate: float = 0.2):
    """Each value changes by a rate uniform in [-max_rate, max_rate] of full scale, rounded and clipped.
    OpenCV draws the noise (twice numpy's speed) from a seed per frame taken from rng, so a frame
    gets the same noise whether it comes alone or in a batch."""
    seeds = (rng.random(len(frames)) * 2**31).astype(np.int64)
    out, noise = np.empty_like(frames), np.empty(frames.shape[1:], np.float32)
    for frame, seed, dst in zip(frames, seeds, out):
        cv2.setRNGSeed(int(seed))
        cv2.randu(noise, -max_rate * 255, max_rate * 255)
        cv2.add(frame, noise, dst=dst, dtype=cv2.CV_8U)
    return out


def blur(frames, rng, ksize: tuple[int, int] = (1, 5)):
    """Normalised box filter, OpenCV `blur` with ksize (1, 5): 1 pixel wide, 5 rows tall."""
    return np.stack([cv2.blur(f, ksize) for f in frames])


def flip(frames, rng):
    """Mirror the image horizontally."""
    return np.stack([cv2.flip(f, 1) for f in frames])


RELATIONS: dict[str, MetamorphicRelation] = {}


def register_mr(relation: MetamorphicRelation) -> MetamorphicRelation:
    RELATIONS[relation.name] = relation
    return relation


for _mr in (MetamorphicRelation("MR1", reduce_brightness), MetamorphicRelation("MR2", increase_contrast),
            MetamorphicRelation("MR3", add_noise), MetamorphicRelation("MR4", blur),
            MetamorphicRelation("MR5", flip, expected=lambda steering: -steering)):
    register_mr(_mr)


def get_mr(name: str) -> MetamorphicRelation:
    if name not in RELATIONS:
        raise unknown("metamorphic relation", name, RELATIONS)
    return RELATIONS[name]
