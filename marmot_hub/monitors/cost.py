"""What a monitor costs per frame online (paper RQ3): wall time, CPU use and resident memory."""

from __future__ import annotations

import os
import time

import numpy as np


def resident_mb() -> float:
    """The process's resident memory now (Linux /proc; peak RSS elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def online_cost(step, frames: np.ndarray) -> dict:
    """`step(frame)` run on each frame after one warm-up call: ms per frame, CPU % of one core
    (200 = both cores busy), and the resident memory with the monitor loaded."""
    step(frames[0])
    cpu, wall = time.process_time(), time.perf_counter()
    for frame in frames:
        step(frame)
    seconds = time.perf_counter() - wall
    return {"ms_per_frame": round(seconds / len(frames) * 1000, 3),
            "cpu_percent": round(100 * (time.process_time() - cpu) / seconds, 1), "rss_mb": round(resident_mb(), 1)}
