"""Crash anywhere, resume to the same result. The shared smoke run (conftest) is killed with SIGKILL
inside every stage (inside a LeRobot episode write or commit, a model save, a score, calibration,
metrics, plot or report write, and at random times) and re-run after each kill; every other smoke
test then uses it, and test_executor finds its outputs identical to those of the uninterrupted
two-node Ray run. `python -m marmot_hub.faults` does the same against a serial uninterrupted run."""

import json

import pytest

from marmot_hub.faults import STAGES, stages_killed

pytestmark = pytest.mark.slow


def test_the_smoke_run_was_killed_in_every_stage_and_resumed(smoke):
    kills = json.loads((smoke[0].parent / "kills.json").read_text())
    listing = json.dumps(kills, indent=1)
    print(listing)
    assert sum(k["died_at"] is not None for k in kills) == len(kills) == 9, listing
    assert stages_killed(kills) == sorted(STAGES), listing
    assert all(k["died_at"] for k in kills), listing  # every planned kill happened
