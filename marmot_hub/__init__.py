"""marmot_hub: the benchmark and hub for runtime monitors of DNN-driven vehicles."""

import os

# torch's CPU threads (libgomp) busy-wait about 10 ms after every parallel region by default
# (GOMP_SPINCOUNT 300,000), so threads that run right after a forward pass, such as the MR
# transforms', find every core taken. 3,000 spins (~0.1 ms) still bridge the gaps between one
# pass's operators: `marmot bench train` and the batch-1 `predict` keep their speed. It must be
# set before torch loads libgomp; a value the user set stands.
os.environ.setdefault("GOMP_SPINCOUNT", "3000")


def _keep_freed_memory() -> None:
    """glibc returns freed memory to the kernel as soon as 128 KB sit free at the top of the heap,
    and serves every block above its adaptive threshold with a fresh mmap: torch's per-batch
    activations then fault in their pages again on every step (millions of page faults a minute
    of training, costly on a VM). Keeping up to 1 GB free and serving blocks below 32 MB from the
    heap is what glibc's MALLOC_TRIM_THRESHOLD_ / MALLOC_MMAP_THRESHOLD_ do at start-up; set at
    run time through `mallopt`. A value the user set in the environment stands."""
    import ctypes
    import platform

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return
    mallopt = ctypes.CDLL(None).mallopt  # M_TRIM_THRESHOLD -1, M_TOP_PAD -2, M_MMAP_THRESHOLD -3
    for env, param, value in (("MALLOC_TRIM_THRESHOLD_", -1, 1 << 30), ("MALLOC_TOP_PAD_", -2, 64 << 20),
                              ("MALLOC_MMAP_THRESHOLD_", -3, 32 << 20)):
        if env not in os.environ:
            mallopt(param, value)


_keep_freed_memory()
