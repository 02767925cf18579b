"""Executors: serial and Ray give the same results in task order; a Ray run of the smoke benchmark on a
two-node cluster (conftest), with one of its workers killed mid-task, gives the serial run's outputs."""

import json
import os
import re
import shutil

import pandas as pd
import pytest

from marmot_hub.errors import MarmotError
from marmot_hub.executor import ExecutorConfig, SerialExecutor, Task, huge_page_tunables, make_executor
from marmot_hub.faults import run_outputs
from test_cli import marmot


def refuse(x):
    if x == 2:
        raise MarmotError("frames.parquet: truncated")
    return x


def test_serial_results_come_in_task_order_and_lazily():
    ran = []

    def note(x):
        ran.append(x)
        return x

    results = SerialExecutor(ExecutorConfig()).map([Task(str(i), note, (i,)) for i in range(5)])
    assert [next(results), next(results)] == [0, 1]
    results.close()
    assert ran == [0, 1]  # what the consumer did not ask for is never run


def test_a_failing_task_names_itself():
    with pytest.raises(MarmotError, match=r"^task drive/2: frames.parquet: truncated$"):
        list(SerialExecutor(ExecutorConfig()).map([Task(f"drive/{i}", refuse, (i,)) for i in range(4)]))
    with pytest.raises(ZeroDivisionError) as caught:
        list(SerialExecutor(ExecutorConfig()).map([Task("divide", divmod, (1, 0))]))
    assert caught.value.__notes__ == ["in task divide"]


def test_threads_are_pinned_per_task_and_restored():
    import torch

    before = torch.get_num_threads()
    assert list(SerialExecutor(ExecutorConfig(threads=1)).map([Task("t", torch.get_num_threads)])) == [1]
    assert torch.get_num_threads() == before


def test_bad_executor_settings_are_refused():
    with pytest.raises(MarmotError, match="--executor dask"):
        make_executor(ExecutorConfig("dask"))
    with pytest.raises(MarmotError, match="positive"):
        make_executor(ExecutorConfig("ray", workers=0))


def test_workers_ask_for_huge_pages_unless_the_user_chose(monkeypatch):
    monkeypatch.delenv("GLIBC_TUNABLES", raising=False)
    assert huge_page_tunables() == "glibc.malloc.hugetlb=1"
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.arena_max=2")
    assert huge_page_tunables() == "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.hugetlb=0")
    assert huge_page_tunables() == "glibc.malloc.hugetlb=0"


@pytest.mark.slow
def test_ray_tasks_come_back_in_order_and_fail_by_name(cluster, ray_smoke):
    """On the cluster the smoke run used (after it: its killer must not take these tasks' workers)."""
    from marmot_hub.case_studies import get_case_study

    executor = make_executor(ExecutorConfig("ray", address=cluster.address))
    assert executor.workers == 2
    assert list(executor.map([Task(str(i), pow, (i, 2)) for i in range(9)])) == [i * i for i in range(9)]
    assert list(executor.map([Task("env", os.getenv, ("GLIBC_TUNABLES",))])) == [huge_page_tunables()]
    names = ["leorover", "dave2", "nosuch", "leorover"]  # workers import the package, not this test module
    with pytest.raises(MarmotError, match=r"^task case/2: unknown case study 'nosuch'"):
        list(executor.map([Task(f"case/{i}", get_case_study, (name,)) for i, name in enumerate(names)]))


@pytest.mark.slow
def test_ray_smoke_benchmark_on_two_nodes_matches_serial(smoke, ray_smoke):
    """The serial run was killed 9 times and resumed (test_crash); the Ray run was not: the same
    outputs show both that the schedule and that the crashes change nothing."""
    serial, ray_run = run_outputs(smoke[0]), run_outputs(ray_smoke[0])
    assert sorted(serial) == sorted(ray_run)
    assert [name for name in serial if serial[name] != ray_run[name]] == []


@pytest.mark.slow
def test_a_ray_worker_killed_mid_drive_is_retried(ray_smoke):
    run, kills = ray_smoke
    assert len(kills) == 1  # and the outputs are the serial run's (the test above)
    assert json.loads((run / ".stages" / "evalrecord.json").read_text())["datasets"]


@pytest.mark.slow
def test_benchmark_starts_its_own_ray_cluster_by_default_and_gives_the_serial_scores(smoke, ray_smoke, tmp_path):
    """`marmot benchmark` without --executor: a Ray cluster of this machine, one worker per core of one
    torch thread. Its score stage, redone on a copy of the serial smoke run (run with `--threads
    1`; after ray_smoke, whose killer takes any task's worker), gives that run's scores."""
    run = tmp_path / "run"
    shutil.copytree(smoke[0], run, copy_function=os.link)  # score and evaluate replace their files, never edit them
    for stage in ("score", "evaluate"):
        (run / ".stages" / f"{stage}.json").unlink()
    code, out, err = marmot("benchmark", "--preset", "smoke", "--out", str(run))
    assert code == 0, err[-3000:]
    assert re.search(r"executor: ray, \d+ workers of 1 torch thread\n", out) and "train: cached" in out
    assert "score: cached" not in out
    pd.testing.assert_frame_equal(pd.read_parquet(run / "scores.parquet"), pd.read_parquet(smoke[0] / "scores.parquet"))
    code, out, _ = marmot("benchmark", "--preset", "smoke", "--out", str(run))
    assert code == 0 and "executor: ray, not started (nothing to run)" in out
