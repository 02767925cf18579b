"""The benchmark runs the tests share: the smoke benchmark of each case study, and the LeoRover one
again on a two-node Ray cluster. The runs a session's tests need start in the background as soon as
it starts and run side by side (one torch thread each), while the modules that need no run go
first; a test that needs a run waits for it.

`make test` runs the tests in two pytest-xdist workers (`-n 2 --dist loadfile`, a module stays on one
worker). The runs are then made once, by the process that owns the session (xdist's controller, or
pytest itself without xdist), in a folder every worker sees; each run's result is a JSON file there
that the workers' fixtures wait for."""

import json
import os
import signal
import sys
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):  # two workers beside the runs on two cores: one torch thread each,
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # for this worker and the commands its tests start

from marmot_hub.faults import kill_and_resume  # noqa: E402 - after the thread setting
from test_cli import marmot  # noqa: E402


# one process (the failpoints kill the benchmark's own; no Ray workers for ray_smoke's killer to take)
# with one torch thread per task, as a Ray run has: a Ray run's bytes
SMOKE = ("--preset", "smoke", "--executor", "serial", "--threads", "1")
RUNS = {}  # fixture name -> make(folder, cluster): that run in a new folder; in the order their tests go
WAIT_LIMIT_S = 40 * 60  # the whole CI's budget: a test waiting longer for a run waits for one that will not come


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


class BenchmarkRuns:
    """The owner's side: makes the needed runs side by side in threads (and the two-node Ray cluster
    the Ray run needs), and publishes each one's result, or its error, as `<name>.json` in `folder`.
    The cluster's workers are niced by 10 (Ray's default 15 starves them next to the tests): the Ray
    run, whose own tests are few and which can use both cores alone, takes what the others leave,
    so the smoke runs and the many tests that need them come first."""

    def __init__(self, tmp_path_factory, needed: list[str]):
        self.folder, self.nodes = shared_folder(tmp_path_factory), None
        if "ray_smoke" in needed:
            self._publish_outcome("cluster", self._start_cluster)
        self.pool = ThreadPoolExecutor(max(1, len(needed)))
        for name in needed:
            folder = tmp_path_factory.mktemp(name)
            self.pool.submit(self._publish_outcome, name, lambda make=RUNS[name], folder=folder: make(folder, self.nodes))

    def _start_cluster(self) -> str:
        from ray.cluster_utils import Cluster

        os.environ["RAY_worker_niceness"] = "10"  # read by the raylets the cluster starts
        self.nodes = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "object_store_memory": 300 * 2**20})
        self.nodes.add_node(num_cpus=1, object_store_memory=300 * 2**20)
        self.nodes.wait_for_nodes()
        return self.nodes.address

    def _publish_outcome(self, name: str, make):
        try:
            try:
                _publish(self.folder / f"{name}.json", {"result": make()})
            except BaseException:  # noqa: BLE001 - the test waiting for it reports it
                _publish(self.folder / f"{name}.json", {"error": traceback.format_exc()})
        except BaseException:  # noqa: BLE001 - not even the error could be written (a full disk): say it here
            print(f"{name}: its outcome could not be published:\n{traceback.format_exc()}", file=sys.__stderr__, flush=True)

    def close(self):
        self.pool.shutdown(wait=True)
        if self.nodes is not None:
            import ray

            ray.shutdown()
            self.nodes.shutdown()


def shared_folder(tmp_path_factory) -> Path:
    """The session's folder that the owner and every xdist worker see (a worker's base is inside it)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def _publish(path: Path, payload: dict):
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(payload, default=str))  # a run's folder as its path
    tmp.rename(path)


def _wait_for(path: Path):
    """The published result; fails once the CI's budget has passed without one (its maker died mute)."""
    deadline = time.monotonic() + WAIT_LIMIT_S
    while not path.is_file():
        if time.monotonic() > deadline:
            pytest.fail(f"{path}: nothing published in {WAIT_LIMIT_S // 60} minutes; the owner's stderr says why",
                        pytrace=False)
        time.sleep(1)
    payload = json.loads(path.read_text())
    if "error" in payload:
        pytest.fail(f"{path.stem} failed:\n{payload['error']}", pytrace=False)
    return payload["result"]


def _last_run_needed(item) -> int:
    """0 for a test that needs no run, else 1 + the place in RUNS of the last one it needs."""
    return max((1 + list(RUNS).index(name) for name in item.fixturenames if name in RUNS), default=0)


@pytest.hookimpl(trylast=True)  # after `-k` and `-m` have deselected: only the runs the selected tests need
def pytest_collection_modifyitems(session, config, items):
    """Modules that need no benchmark run first, so that the runs cook meanwhile, then by the runs they
    need (the Dave-2 run, the shortest, first); a module's tests stay together and in order (its
    module fixtures are made once). An xdist worker leaves the names of the runs needed for the
    controller, which makes them."""
    rank = {}
    for item in items:
        rank[item.module] = max(rank.get(item.module, 0), _last_run_needed(item))
    items.sort(key=lambda item: rank[item.module])
    config.stash[NEEDED] = sorted({name for item in items for name in item.fixturenames if name in RUNS})
    if os.environ.get("PYTEST_XDIST_WORKER"):
        _publish(shared_folder(config._tmp_path_factory) / "needed.json", {"result": config.stash[NEEDED]})


@pytest.hookimpl(trylast=True)  # after the temp-folder plugin's own
def pytest_configure(config):
    """`datasets`' cache in the session's temp folder, not the user's ~/.cache: for this process and
    the workers and commands it starts. The tests' own LeRobotDataset opens leave Arrow copies
    there, and a command they kill its scratch folder."""
    import datasets.config

    cache = config._tmp_path_factory.getbasetemp() / "hf-datasets-cache"
    os.environ["HF_DATASETS_CACHE"] = str(cache)
    datasets.config.HF_DATASETS_CACHE = cache


NEEDED, OWNER = pytest.StashKey[list](), pytest.StashKey[BenchmarkRuns]()


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_node_collection_finished(node, ids):
    """xdist's controller: the first worker has collected; make the runs its tests need."""
    config = node.config
    needed = shared_folder(config._tmp_path_factory) / "needed.json"  # written while the worker collected
    if OWNER not in config.stash and not config.option.collectonly and needed.is_file():
        config.stash[OWNER] = BenchmarkRuns(config._tmp_path_factory, json.loads(needed.read_text())["result"])


def pytest_sessionfinish(session):
    if (owner := session.config.stash.get(OWNER, None)) is not None:
        owner.close()


@pytest.fixture(scope="session", autouse=True)
def benchmark_runs(request, tmp_path_factory):
    """Without xdist this process owns the session: the runs its tests need start now."""
    if not os.environ.get("PYTEST_XDIST_WORKER") and OWNER not in request.config.stash:
        request.config.stash[OWNER] = BenchmarkRuns(tmp_path_factory, request.config.stash.get(NEEDED, []))


@pytest.fixture(scope="session")
def cluster(benchmark_runs, tmp_path_factory):
    """The fake two-node Ray cluster on this machine (one CPU per node) that the Ray run used."""
    pytest.importorskip("ray")
    return SimpleNamespace(address=_wait_for(shared_folder(tmp_path_factory) / "cluster.json"))


def _waiting_for(name):
    @pytest.fixture(name=name, scope="session")
    def run(benchmark_runs, tmp_path_factory):
        run, detail = _wait_for(shared_folder(tmp_path_factory) / f"{name}.json")
        return Path(run), detail

    run.__doc__ = RUNS[name].__doc__
    return run


for _name in RUNS:  # the fixtures `smoke`, `dave2_smoke`, `ray_smoke`: what their run returns, once it is made
    globals()[f"{_name}_fixture"] = _waiting_for(_name)
