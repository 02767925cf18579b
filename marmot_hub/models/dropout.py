"""Dropout for the MC-dropout twins' extra layers, with its training masks drawn as 15-bit integers.

torch's CPU `bernoulli_` draws one 64-bit random number per element (about 10 ns on 2 cores), and
the twins put dropout after every convolution: drawing those masks took half a LeoRover twin's
training step. Here one 64-bit draw gives four masks' worth of 15-bit integers, and an element is
kept where its integer is below `round((1 - p) * 2**15)`: the kept fraction is within 2e-5 of
1 - p, and the kept values are scaled by the inverse of that fraction, so the expected output is
the input, as in `nn.Dropout`. The masks come from torch's seeded CPU generator like
`nn.Dropout`'s, so a seeded training gives the same model. In eval mode it passes its input on,
and the MC Dropout monitor thins it like any `nn.Dropout`.
"""

import torch
from torch import nn

_BITS = 15  # a 64-bit draw holds 63 random bits: four 15-bit integers


class IntegerMaskDropout(nn.Dropout):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or self.p == 0:
            return x
        n, threshold = x.numel(), round((1 - self.p) * 2**_BITS)
        if threshold == 0:
            return torch.zeros_like(x)
        words = torch.empty((n + 3) // 4, dtype=torch.int64).random_()  # uniform on [0, 2**63)
        keep = (words.view(torch.int16)[:n] & (2**_BITS - 1)) < threshold
        dense = x.is_contiguous() or x.is_contiguous(memory_format=torch.channels_last)
        x = x if dense else x.contiguous()
        keep = keep.as_strided(x.shape, x.stride())  # the mask in the input's own memory layout
        return x * keep.to(x.dtype).mul_(2**_BITS / threshold)
