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
    """transform(frames (N,H,W,3) uint8, rng) -> follow-up frames; expected(source steering) -> follow-up steering.

    row_reach: how many rows above and below a follow-up row the transform reads (0: it works on
    each pixel or each row alone), so that only the rows the model reads need transforming; None
    (the default): a row may depend on the whole frame, which is then always transformed."""

    name: str
    transform_batch: Callable[[np.ndarray, np.random.Generator], np.ndarray]
    expected: Callable[[np.ndarray], np.ndarray] = lambda steering: steering
    row_reach: int | None = None

    def transform(self, frame: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One frame (H, W, 3) -> its follow-up (SPEC §12)."""
        return self.transform_batch(frame[None], rng)[0]


def as_rows(frames: np.ndarray) -> np.ndarray:
    """(N, H, W, 3) frames as one (N*H, W, 3) image: one OpenCV call serves a whole batch for the
    operations that act on each pixel or each row alone."""
    return frames.reshape(-1, *frames.shape[2:])


def reduce_brightness(frames, rng, amount: int = 77):
    """Subtract `amount` from every channel value, saturating at 0 (OpenCV's saturating subtract of
    a constant image: a third of numpy's maximum-then-subtract)."""
    flat = frames.reshape(len(frames), -1)
    return cv2.subtract(flat, np.full_like(flat, amount)).reshape(frames.shape)


def increase_contrast(frames, rng, saturation: int = 50):
    """HSV (OpenCV), saturation of every pixel set to `saturation`, back to RGB (OpenCV's
    `insertChannel` writes the plane in a third of numpy's strided assignment)."""
    hsv = cv2.cvtColor(as_rows(frames), cv2.COLOR_RGB2HSV)
    cv2.insertChannel(np.full(hsv.shape[:2], saturation, np.uint8), hsv, 1)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB, dst=hsv).reshape(frames.shape)  # in place: no second buffer


def add_noise(frames, rng, max_rate: float = 0.2):
    """Each value changes by a rate uniform in [-max_rate, max_rate] of full scale, rounded and clipped.

    The rate comes from a 16-bit uniform integer per value: the generator's raw 64-bit words cut in
    four, the cheapest draw numpy has. Frames take them from `rng` in order and a frame has a
    multiple of four values, so a frame gets the same noise alone or in a batch. Two OpenCV calls
    on 8-bit data do the rest: the draw scaled and rounded to an offset in [0, 2 * max_rate * 255],
    then frame + offset - max_rate * 255, saturating: the same values as one mixed-type
    `addWeighted` of frame and draw, in half its time, where max_rate * 255 is whole (0.2: 51).
    """
    flat = frames.reshape(len(frames), -1)
    bits = rng.bit_generator.random_raw(-(-frames.size // 4)).view("<u2")[:frames.size].reshape(flat.shape)
    span = 2 * max_rate * 255
    offset = cv2.convertScaleAbs(bits, alpha=span / 2**16, beta=span / 2**17)
    return cv2.addWeighted(flat, 1.0, offset, 1.0, -span / 2, dst=offset).reshape(frames.shape)


BLUR_KSIZE = (1, 5)  # OpenCV's (width, height)


def blur(frames, rng, ksize: tuple[int, int] = BLUR_KSIZE):
    """Normalised box filter, OpenCV `blur` with ksize (1, 5): 1 pixel wide, 5 rows tall.

    One OpenCV call blurs the whole batch stacked as one tall image, which gives every row whose
    window stays inside its frame; the rows within reach of a frame's top or bottom are redone from
    the frames' edge strips laid side by side (a kernel 1 pixel wide never mixes columns), so each
    frame gets its own border, as alone. Per-frame calls cost up to twice as much (OpenCV threads
    each small call; measured on two cores, see the README's micro-benchmarks)."""
    assert ksize[0] == 1, "frames side by side need a kernel 1 pixel wide"
    n, height, width, channels = frames.shape
    reach, out = ksize[1] // 2, cv2.blur(as_rows(frames), ksize).reshape(frames.shape)
    edge = min(height, 2 * reach)  # the rows a frame's first (last) `reach` rows read
    for strip, kept in ((slice(0, edge), slice(0, reach)), (slice(height - edge, height), slice(edge - reach, edge))):
        beside = np.ascontiguousarray(frames[:, strip].transpose(1, 0, 2, 3)).reshape(edge, n * width, channels)
        blurred = cv2.blur(beside, ksize).reshape(edge, n, width, channels)
        out[:, strip][:, kept] = blurred[kept].transpose(1, 0, 2, 3)
    return out


def flip(frames, rng):
    """Mirror the image horizontally."""
    return cv2.flip(as_rows(frames), 1).reshape(frames.shape)


RELATIONS: dict[str, MetamorphicRelation] = {}


def register_mr(relation: MetamorphicRelation) -> MetamorphicRelation:
    RELATIONS[relation.name] = relation
    return relation


for _mr in (MetamorphicRelation("MR1", reduce_brightness, row_reach=0), MetamorphicRelation("MR2", increase_contrast, row_reach=0),
            MetamorphicRelation("MR3", add_noise, row_reach=0), MetamorphicRelation("MR4", blur, row_reach=BLUR_KSIZE[1] // 2),
            MetamorphicRelation("MR5", flip, expected=lambda steering: -steering, row_reach=0)):
    register_mr(_mr)


def get_mr(name: str) -> MetamorphicRelation:
    if name not in RELATIONS:
        raise unknown("metamorphic relation", name, RELATIONS)
    return RELATIONS[name]
