"""SelfOracle's auto-regressive filter and the alarm thresholds (paper §4.4, SPEC §9)."""

from __future__ import annotations

import numpy as np
import torch


def ar_filter(scores, k: int = 10) -> np.ndarray:
    """filtered_t = sum_{i<k} u_{t-i}/(i+1) / sum_{i<k} 1/(i+1), with u = 0 before the episode."""
    u = np.asarray(scores, dtype=np.float64)
    weights = 1.0 / np.arange(1, k + 1)
    return np.convolve(u, weights)[: len(u)] / weights.sum()


def paper_threshold(filtered_episodes, margin: float = 1.1) -> float:
    """margin x the largest filtered score over all frames of the threshold recordings."""
    return float(margin * max(np.max(e) for e in filtered_episodes))


def false_alarm_threshold(filtered_episodes, rate: float) -> float:
    """The per-frame (1 - rate) quantile of the nominal filtered scores."""
    return float(np.quantile(np.concatenate(filtered_episodes), 1 - rate))


def gamma_threshold(filtered_episodes, rate: float = 0.05) -> float:
    """SelfOracle: fit a gamma distribution to the nominal scores, take its (1 - rate) quantile.
    Shape from Minka's closed-form approximation of the maximum-likelihood estimate."""
    x = np.concatenate(filtered_episodes)
    x = x[x > 0]
    mean = x.mean()
    s = np.log(mean) - np.log(x).mean()
    shape = (3 - s + np.sqrt((s - 3) ** 2 + 24 * s)) / (12 * s)
    scale = mean / shape
    lo, hi = 0.0, float(x.max()) * 10 + 10 * scale
    a = torch.tensor(shape, dtype=torch.float64)
    for _ in range(200):  # bisection on the regularised lower incomplete gamma function
        mid = (lo + hi) / 2
        if torch.special.gammainc(a, torch.tensor(mid / scale, dtype=torch.float64)).item() < 1 - rate:
            lo = mid
        else:
            hi = mid
    return float((lo + hi) / 2)
