"""Crash anywhere, resume to the same result: the smoke benchmark killed with SIGKILL inside every
stage (inside a LeRobot episode write, a model save, a metrics write, ...) and at random times,
re-run after each kill, ends with the outputs of the uninterrupted run."""

import json

import pytest

from marmot_hub.faults import STAGES, crash_test

pytestmark = pytest.mark.slow


def test_the_smoke_benchmark_killed_in_every_stage_resumes_to_the_same_outputs(smoke, tmp_path):
    result = crash_test("smoke", tmp_path / "run", reference=smoke[0], seed=0, extra=("--threads", "1"))  # as the fixture
    listing = json.dumps(result["kills"], indent=1)
    print(listing)
    assert result["killed"] >= 12, listing
    assert result["stages_killed"] == sorted(STAGES), listing
    assert result["differ"] == [], listing
