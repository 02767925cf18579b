"""The smoke benchmark run, made once per test session and shared by the benchmark and hub tests."""

import pytest

from test_cli import marmot


@pytest.fixture(scope="session")
def smoke(tmp_path_factory):
    """(run folder, stdout) of `marmot benchmark --preset smoke` from an empty folder, with one torch
    thread per task as a Ray run has (test_executor compares the two)."""
    run = tmp_path_factory.mktemp("benchmark") / "run"
    code, out, err = marmot("benchmark", "--preset", "smoke", "--out", str(run), "--threads", "1")
    assert code == 0, err[-3000:]
    return run, out


@pytest.fixture(scope="session")
def dave2_smoke(tmp_path_factory):
    """(run folder, stdout) of `marmot benchmark --case-study dave2 --preset smoke` from an empty folder."""
    run = tmp_path_factory.mktemp("benchmark-dave2") / "run"
    code, out, err = marmot("benchmark", "--case-study", "dave2", "--preset", "smoke", "--out", str(run))
    assert code == 0, err[-3000:]
    return run, out
