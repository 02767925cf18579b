"""Failures at the frontier of the model's behaviour (paper §4.2): the statistics and the search
that calibrate anomaly intensities and DeepCrime mutation parameters from closed-loop OOB rates."""

from marmot_hub.frontier.search import Bisection, frontier_intensities, killed, one_sided_fisher

__all__ = ["Bisection", "frontier_intensities", "killed", "one_sided_fisher"]
