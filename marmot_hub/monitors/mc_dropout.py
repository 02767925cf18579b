"""MC Dropout (Gal & Ghahramani 2016): the standard deviation of the steering over stochastic passes.

The passes (the model config's `mc_passes`: the paper's 16 unless a recipe says otherwise) thin
the network with fresh dropout masks at every pass of every frame, as marmot's and ThirdEye's
Keras `Dropout(training=True)` does. A frame's masks come from its own generator, keyed by the
episode seed and the frame's place in the episode, so a frame scores the same online and in a
batch of any size. What comes before the first dropout layer sees the same input in every pass,
so it runs once and the first masks make the passes' copies of its output (a third of the cost
of a Dave-2 pass, a fifth of a LeoRover one). A mask is drawn as the positions it drops: the gaps
between them are geometric, so at the rate 0.05 one draw in twenty elements (`dropped`). The
passes run in bf16 where the CPU has bf16 units: 1.5x faster, and the scores of an episode
correlated with fp32 ones at 0.99999 (measured with masks drawn once per episode; the spread
between passes is far above bf16's rounding; MR scores, small differences of nearly equal
outputs, stay in fp32).
"""

import math

import numpy as np
import torch
from torch import nn

from marmot_hub.models.hub import bf16_supported, in_batches
from marmot_hub.monitors.base import Monitor

# Thinned networks per forward pass (frames x passes). 128 ran fastest on 2 cores in bf16 for both
# case studies' models: 8 frames of 16 passes, against 2 at the plain models' 32 (4.8-4.9 ms per frame
# against 6.4-7.4; 16 frames: 5.6-6.6); the scores do not depend on it.
PASS_BATCH = 128


def frame_generator(seed: int, position: int) -> np.random.Generator:
    """The generator of the masks of one frame: the episode's seed and the frame's place in it."""
    return np.random.Generator(np.random.SFC64(np.random.SeedSequence([seed, position])))


def dropped(n: int, p: float, rng: np.random.Generator) -> np.ndarray:
    """Sorted indices of the elements of n that a dropout of rate p drops, each one independently
    with probability p: the gaps between dropped elements are geometric, floor(E / -log(1 - p)) + 1
    of exponentials E."""
    if p <= 0:
        return np.zeros(0, np.int64)
    if p >= 1:
        return np.arange(n)
    rate, parts, last = -math.log1p(-p), [], -1
    while last < n:
        expected = (n - last) * p
        gaps = np.floor(rng.standard_exponential(int(expected + 6 * math.sqrt(expected) + 16), np.float32) / rate)
        parts.append(last + np.cumsum(gaps.astype(np.int64) + 1))
        last = parts[-1][-1]
    found = np.concatenate(parts)
    return found[found < n]


class MCDropout(Monitor):
    name = "MCDropout"

    def __init__(self, model):
        self.model, self.passes = model, model.config.mc_passes
        dropouts = [m for m in model.modules() if isinstance(m, nn.Dropout)]
        if not dropouts:
            raise ValueError("MCDropout: the model has no dropout layers")
        for module in dropouts:
            module.register_forward_hook(self._thin)
        self._active = self._repeated = False
        self.start_episode(0)

    def start_episode(self, seed: int = 0) -> None:
        self.seed, self.position, self._generators = seed, 0, []

    def _thin(self, module, inputs, output):
        if not self._active:
            return output
        # a channels-last feature map is thinned as the (N, H, W, C) array it is in memory: no transposing copies
        last = output.dim() == 4 and output.is_contiguous(memory_format=torch.channels_last)
        dense = output.permute(0, 2, 3, 1) if last else output
        frames, shape = len(self._generators), dense.shape[1:]
        if self._repeated:  # rows are frame after frame, each frame's passes together
            source = dense.reshape(frames, self.passes, *shape)
        else:  # the first dropout of this forward: from here on, one copy per pass (the masks make them)
            source, self._repeated = dense.unsqueeze(1).expand(frames, self.passes, *shape), True
        thinned = torch.empty((frames, self.passes, *shape), dtype=output.dtype)
        torch.mul(source, 1 / (1 - module.p) if module.p < 1 else 0.0, out=thinned)  # kept ones scaled as in training
        block = thinned[0].numel()
        drops = [dropped(block, module.p, rng) + f * block for f, rng in enumerate(self._generators)]
        thinned.view(-1).index_fill_(0, torch.from_numpy(np.concatenate(drops)), 0)
        thinned = thinned.reshape(-1, *shape)
        return thinned.permute(0, 3, 1, 2) if last else thinned

    def score_batch(self, frames, outputs=None):
        return in_batches(self._score_chunk, frames, max(1, PASS_BATCH // self.passes))

    @torch.no_grad()
    def _score_chunk(self, frames):
        inputs = self.model.preprocess(frames)
        self.model.eval()
        self._generators = [frame_generator(self.seed, self.position + i) for i in range(len(frames))]
        self.position += len(frames)
        self._active, self._repeated = True, False
        try:
            with torch.autocast("cpu", torch.bfloat16, enabled=bf16_supported()):
                steering = self.model(inputs)[:, self.model.steering_index].reshape(len(frames), self.passes)
        finally:
            self._active = False
        return steering.float().std(dim=1, unbiased=False).numpy().astype(np.float64)
