"""The smoke benchmark runs, made once per test session and shared by the benchmark, hub, crash and
executor tests."""

import json

import pytest

from marmot_hub.faults import kill_and_resume
from test_cli import marmot


SMOKE = ("--preset", "smoke", "--threads", "1")  # one torch thread per task, as a Ray run has


@pytest.fixture(scope="session")
def smoke(tmp_path_factory):
    """(run folder, stdout) of `marmot benchmark --preset smoke` from an empty folder, killed with
    SIGKILL 16 times on the way (inside every stage, marmot_hub.faults) and re-run after each kill,
    then run to the end: what every test of the smoke run sees is a run that survived them. The
    kills are listed in kills.json beside the run (test_crash); test_executor checks that its
    outputs are those of an uninterrupted run."""
    run = tmp_path_factory.mktemp("benchmark") / "run"
    kills = kill_and_resume(list(SMOKE), run, seed=0)
    (run.parent / "kills.json").write_text(json.dumps(kills, indent=1))
    code, out, err = marmot("benchmark", *SMOKE, "--out", str(run))
    assert code == 0, err[-3000:]
    return run, out


@pytest.fixture(scope="session")
def dave2_smoke(tmp_path_factory):
    """(run folder, stdout) of `marmot benchmark --case-study dave2 --preset smoke` from an empty folder."""
    run = tmp_path_factory.mktemp("benchmark-dave2") / "run"
    code, out, err = marmot("benchmark", "--case-study", "dave2", "--preset", "smoke", "--out", str(run))
    assert code == 0, err[-3000:]
    return run, out
