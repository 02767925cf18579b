"""The benchmark runs the tests share: the smoke benchmark of each case study, and the LeoRover one
again on a two-node Ray cluster. The runs a session's tests need start in the background as soon as
it starts and run side by side (one torch thread each), while the modules that need no run go
first; a test that needs a run waits for it."""

import json
import os
import signal
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from marmot_hub.faults import kill_and_resume
from test_cli import marmot


SMOKE = ("--preset", "smoke", "--threads", "1")  # one torch thread per task, as a Ray run has
RUNS = {}  # fixture name -> make(folder, cluster): that run in a new folder; in the order their tests go


def benchmark_run(make):
    RUNS[make.__name__] = make
    return make


@benchmark_run
def dave2_smoke(folder: Path, cluster):
    """`marmot benchmark --case-study dave2 --preset smoke` from an empty folder."""
    run = folder / "run"
    code, out, err = marmot("benchmark", "--case-study", "dave2", *SMOKE, "--out", str(run))
    assert code == 0, err[-3000:]
    return run, out


@benchmark_run
def smoke(folder: Path, cluster):
    """`marmot benchmark --preset smoke` from an empty folder, killed with SIGKILL 9 times on the
    way (at a failpoint inside every stage and twice at a random time in the score stage,
    marmot_hub.faults) and re-run after each kill, then run to the end:
    what every test of the smoke run sees is a run that survived them. The kills are listed in
    kills.json beside the run (test_crash); test_executor checks that its outputs are those of an
    uninterrupted run."""
    run = folder / "run"
    kills = kill_and_resume(list(SMOKE), run, seed=0, per_stage=1)
    (folder / "kills.json").write_text(json.dumps(kills, indent=1))
    code, out, err = marmot("benchmark", *SMOKE, "--out", str(run))
    assert code == 0, err[-3000:]
    return run, out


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


@benchmark_run
def ray_smoke(folder: Path, cluster):
    """The smoke benchmark on the two-node cluster, and the pid of the worker killed with SIGKILL
    while it drove an evaluation episode (the evaluation recordings' stage, after mutate)."""
    run, kills, done = folder / "run", [], threading.Event()
    stages = run / ".stages"

    def kill_one_evaluation_drive():
        while not done.is_set() and not kills:
            if (stages / "mutate.json").is_file() and not (stages / "evalrecord.json").is_file() and (pids := _running_task_workers()):
                time.sleep(0.5)  # well inside the drive
                try:
                    os.kill(pids[0], signal.SIGKILL)
                    kills.append(pids[0])
                except ProcessLookupError:
                    continue
            time.sleep(0.2)

    killer = threading.Thread(target=kill_one_evaluation_drive, daemon=True)
    killer.start()
    code, out, err = marmot("benchmark", *SMOKE, "--out", str(run), "--executor", "ray", "--address", cluster.address)
    done.set()
    killer.join()
    assert code == 0, err[-3000:]
    return run, kills


@pytest.fixture(scope="session")
def cluster():
    """A fake two-node Ray cluster on this machine, one CPU per node. Its workers run at the tests'
    priority (Ray nices them by 15), so that its run keeps pace with the others'."""
    ray = pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    os.environ["RAY_worker_niceness"] = "0"  # read by the raylets the cluster starts
    nodes = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "object_store_memory": 300 * 2**20})
    nodes.add_node(num_cpus=1, object_store_memory=300 * 2**20)
    nodes.wait_for_nodes()
    yield nodes
    ray.shutdown()
    nodes.shutdown()


def _last_run_needed(item) -> int:
    """0 for a test that needs no run, else 1 + the place in RUNS of the last one it needs."""
    return max((1 + list(RUNS).index(name) for name in item.fixturenames if name in RUNS), default=0)


def pytest_collection_modifyitems(items):
    """Modules that need no benchmark run first, so that the runs cook meanwhile, then by the runs they
    need (the Dave-2 run, the shortest, first); a module's tests stay together and in order (its
    module fixtures are made once)."""
    rank = {}
    for item in items:
        rank[item.module] = max(rank.get(item.module, 0), _last_run_needed(item))
    items.sort(key=lambda item: rank[item.module])


@pytest.fixture(scope="session", autouse=True)
def benchmark_runs(request, tmp_path_factory):
    """The runs this session's tests need, started now, each in its own thread."""
    needed = sorted({name for item in request.session.items for name in item.fixturenames if name in RUNS})
    cluster = request.getfixturevalue("cluster") if "ray_smoke" in needed else None
    folders = {name: tmp_path_factory.mktemp(name) for name in needed}
    with ThreadPoolExecutor(max(1, len(needed))) as pool:
        yield {name: pool.submit(RUNS[name], folders[name], cluster=cluster) for name in needed}


def _waiting_for(name):
    @pytest.fixture(name=name, scope="session")
    def run(benchmark_runs):
        return benchmark_runs[name].result()

    run.__doc__ = RUNS[name].__doc__
    return run


for _name in RUNS:  # the fixtures `smoke`, `dave2_smoke`, `ray_smoke`: what their run returns, once it is made
    globals()[f"{_name}_fixture"] = _waiting_for(_name)
