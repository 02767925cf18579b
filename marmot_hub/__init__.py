"""marmot_hub: the benchmark and hub for runtime monitors of DNN-driven vehicles."""

import os

# torch's CPU threads (libgomp) busy-wait about 10 ms after every parallel region by default
# (GOMP_SPINCOUNT 300,000), so threads that run right after a forward pass, such as the MR
# transforms', find every core taken. 3,000 spins (~0.1 ms) still bridge the gaps between one
# pass's operators: `marmot bench train` and the batch-1 `predict` keep their speed. It must be
# set before torch loads libgomp; a value the user set stands.
os.environ.setdefault("GOMP_SPINCOUNT", "3000")
