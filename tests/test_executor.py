"""Executors: serial and Ray give the same results in task order; a Ray run of the smoke benchmark on a
two-node cluster, with one of its workers killed mid-task, gives the serial run's outputs."""

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from marmot_hub.errors import MarmotError
from marmot_hub.executor import ExecutorConfig, SerialExecutor, Task, make_executor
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


@pytest.fixture(scope="module")
def cluster():
    """A fake two-node Ray cluster on this machine, one CPU per node."""
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    nodes = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "object_store_memory": 300 * 2**20})
    nodes.add_node(num_cpus=1, object_store_memory=300 * 2**20)
    nodes.wait_for_nodes()
    yield nodes
    ray.shutdown()
    nodes.shutdown()


@pytest.mark.slow
def test_ray_tasks_come_back_in_order_and_fail_by_name(cluster):
    from marmot_hub.case_studies import get_case_study

    executor = make_executor(ExecutorConfig("ray", address=cluster.address))
    assert executor.workers == 2
    assert list(executor.map([Task(str(i), pow, (i, 2)) for i in range(9)])) == [i * i for i in range(9)]
    names = ["leorover", "dave2", "nosuch", "leorover"]  # workers import the package, not this test module
    with pytest.raises(MarmotError, match=r"^task case/2: unknown case study 'nosuch'"):
        list(executor.map([Task(f"case/{i}", get_case_study, (name,)) for i, name in enumerate(names)]))


def _running_task_workers() -> list[int]:
    """Ray worker processes running one of our tasks (Ray titles them after the function)."""
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and (entry / "cmdline").read_bytes().startswith(b"ray::_run_task"):
                pids.append(int(entry.name))
        except OSError:
            continue
    return pids


@pytest.fixture(scope="module")
def ray_smoke(cluster, tmp_path_factory):
    """(run, kills) of the smoke benchmark on the two-node cluster; one worker is killed with
    SIGKILL while it drives an evaluation episode."""
    run = tmp_path_factory.mktemp("ray") / "run"
    kills, done = [], threading.Event()

    def kill_one_evaluation_drive():
        while not done.is_set() and not kills:
            if (run / ".stages" / "mutate.json").is_file() and (pids := _running_task_workers()):
                time.sleep(0.5)  # well inside the drive
                try:
                    os.kill(pids[0], signal.SIGKILL)
                    kills.append(pids[0])
                except ProcessLookupError:
                    continue
            time.sleep(0.2)

    killer = threading.Thread(target=kill_one_evaluation_drive, daemon=True)
    killer.start()
    code, out, err = marmot("benchmark", "--preset", "smoke", "--out", str(run), "--executor", "ray",
                            "--address", cluster.address, "--threads", "1")
    done.set()
    killer.join()
    assert code == 0, err[-3000:]
    return run, kills


@pytest.mark.slow
def test_ray_smoke_benchmark_on_two_nodes_matches_serial(smoke, ray_smoke):
    """The serial run was killed 16 times and resumed (test_crash); the Ray run was not: the same
    outputs show both that the schedule and that the crashes change nothing."""
    serial, ray_run = run_outputs(smoke[0]), run_outputs(ray_smoke[0])
    assert sorted(serial) == sorted(ray_run)
    assert [name for name in serial if serial[name] != ray_run[name]] == []


@pytest.mark.slow
def test_a_ray_worker_killed_mid_drive_is_retried(ray_smoke):
    run, kills = ray_smoke
    assert len(kills) == 1  # and the outputs are the serial run's (the test above)
    assert json.loads((run / ".stages" / "evalrecord.json").read_text())["datasets"]
