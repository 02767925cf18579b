"""MC Dropout (Gal & Ghahramani 2016): the standard deviation of the steering over stochastic passes.

The passes (the model config's `mc_passes`: the paper's 16 unless a recipe says otherwise) draw
their dropout masks once per episode from its seed and share them over all its frames: every frame
still gets `passes` differently thinned networks, and a frame scores the same online and in a
batch (masks drawn per forward pass would depend on the batch size). What comes before the first
dropout layer sees the same input in every pass, so it runs once and the first masks make the
passes' copies of its output (a third of the cost of a Dave-2 pass, a fifth of a LeoRover one).
The passes run in bf16 where the CPU has bf16 units: 1.5x faster, and the scores of an episode
correlate with fp32 ones at 0.99999 (the spread between passes is far above bf16's rounding; MR
scores, small differences of nearly equal outputs, stay in fp32).
"""

import numpy as np
import torch
from torch import nn

from marmot_hub.models.hub import bf16_supported, in_batches
from marmot_hub.monitors.base import Monitor

# Thinned networks per forward pass (frames x passes). 128 ran fastest on 2 cores in bf16 for both
# case studies' models: 8 frames of 16 passes, against 2 at the plain models' 32 (4.8-4.9 ms per frame
# against 6.4-7.4; 16 frames: 5.6-6.6); the scores do not depend on it.
PASS_BATCH = 128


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
        # a channels-last feature map is thinned as the (N, H, W, C) array it is in memory: no transposing copies
        last = output.dim() == 4 and output.is_contiguous(memory_format=torch.channels_last)
        dense = output.permute(0, 2, 3, 1) if last else output
        if module not in self._masks:
            keep = 1 - module.p
            mask = (torch.rand((self.passes, 1, *output.shape[1:]), generator=self._generator) < keep).to(output.dtype) / keep
            self._masks[module] = mask.permute(0, 1, 3, 4, 2).contiguous() if last else mask
        if self._repeated:
            thinned = dense.reshape(self.passes, -1, *dense.shape[1:]) * self._masks[module]
        else:  # the first dropout of this forward: from here on, one copy per pass (the mask makes them)
            thinned, self._repeated = dense.unsqueeze(0) * self._masks[module], True
        thinned = thinned.reshape(-1, *dense.shape[1:])
        return thinned.permute(0, 3, 1, 2) if last else thinned

    def score_batch(self, frames, outputs=None):
        return in_batches(self._score_chunk, frames, max(1, PASS_BATCH // self.passes))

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
