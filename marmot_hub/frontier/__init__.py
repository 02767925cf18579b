"""Failures at the frontier of the model's behaviour (paper §4.2): the statistics and the search
(`search.py`), seeded probe laps and RUN/calibration.json (`probes.py`), and the two stages that use
them: anomaly calibration (`calibration.py`, `marmot calibrate`) and the DeepCrime mutant search
(`mutants.py`, `marmot mutate`)."""

from marmot_hub.frontier.search import Bisection, frontier_intensities, killed, one_sided_fisher

__all__ = ["Bisection", "frontier_intensities", "killed", "one_sided_fisher"]
