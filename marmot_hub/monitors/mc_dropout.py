"""MC Dropout (Gal & Ghahramani 2016): the standard deviation of the steering over stochastic passes.

The passes (the model config's `mc_passes`: the paper's 16 unless a recipe says otherwise) draw
their dropout masks once per episode from its seed and share them over all its frames: every frame
still gets `passes` differently thinned networks, and a frame scores the same online and in a
batch (masks drawn per forward pass would depend on the batch size). What comes before the first
dropout layer sees the same input in every pass, so it runs once and its output is repeated there
(a third of the cost of a Dave-2 pass, a fifth of a LeoRover one). The passes run in bf16 where
the CPU has bf16 units: 1.5x faster, and the scores of an episode correlate with fp32 ones at
0.99999 (the spread between passes is far above bf16's rounding; MR scores, small differences of
nearly equal outputs, stay in fp32).
"""

import numpy as np
import torch
from torch import nn

from marmot_hub.models.hub import INFERENCE_BATCH, bf16_supported, in_batches
from marmot_hub.monitors.base import Monitor


class MCDropout(Monitor):
    name = "MCDropout"

    def __init__(self, model):
        self.model, self.passes = model, model.config.mc_passes
        self._masks, self._generator = {}, torch.Generator()
        dropouts = [m for m in model.modules() if isinstance(m, nn.Dropout)]
        if not dropouts:
            raise ValueError("MCDropout: the model has no dropout layers")
        for module in dropouts:
            module.register_forward_hook(self._thin)
        self._active = self._repeated = False

    def start_episode(self, seed: int = 0) -> None:
        self._generator.manual_seed(seed)
        self._masks = {}

    def _thin(self, module, inputs, output):
        if not self._active:
            return output
        if not self._repeated:  # the first dropout of this forward: from here on, one copy per pass
            output, self._repeated = output.repeat(self.passes, *[1] * (output.dim() - 1)), True
        shape = output.shape[1:]
        if module not in self._masks:
            keep = 1 - module.p
            self._masks[module] = (torch.rand((self.passes, 1, *shape), generator=self._generator) < keep).to(output.dtype) / keep
        return (output.reshape(self.passes, -1, *shape) * self._masks[module]).reshape(output.shape)

    def score_batch(self, frames, outputs=None):
        return in_batches(self._score_chunk, frames, max(1, INFERENCE_BATCH // self.passes))

    @torch.no_grad()
    def _score_chunk(self, frames):
        masks = self.model.preprocess(frames)
        self.model.eval()
        self._active, self._repeated = True, False
        try:
            with torch.autocast("cpu", torch.bfloat16, enabled=bf16_supported()):
                steering = self.model(masks)[:, self.model.steering_index].reshape(self.passes, len(frames))
        finally:
            self._active = False
        return steering.float().std(dim=0, unbiased=False).numpy().astype(np.float64)
