"""Executors: how a stage's independent tasks run, one after the other or on a Ray cluster.

A stage hands its tasks (drives, probe laps, model trainings, per-dataset scorings) to
`Executor.map`, which gives their results in task order, lazily: a consumer that stops early (a
probe whose verdict is settled) leaves the rest unrun (serial) or cancels them (Ray). Every task's
seed derives from what it is, and every write happens in the calling process in task order (a
training task writes its model to a temporary folder that the caller renames), so outputs do not
depend on the schedule or the worker count.

Torch's float reductions depend on its thread count (a batch of 64 through either driving model
differs by 1.5e-8 between 1 and 2 threads), so the torch threads of a task are part of what a run
computes: runs with the same `threads` give the same bytes whatever the executor. Serial leaves
torch's default (every core) unless told; Ray gives each task `threads` CPUs (default 1).

`marmot benchmark` runs on Ray by default, on a cluster of this machine started for the run: a
closed-loop drive keeps only about 1.25 cores busy, so one single-threaded worker per core finishes
the drive stages a third sooner than one process, and trains about as fast.
"""

from __future__ import annotations

import logging
import os
from abc import ABC, abstractmethod
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass
from itertools import chain
from typing import Callable, Iterable, Iterator

from marmot_hub.errors import MarmotError, one_line

EXECUTORS = ("serial", "ray")


@dataclass(frozen=True)
class Task:
    """One independent piece of a stage: `fn(*args)`, named by `key` in errors."""

    key: str
    fn: Callable
    args: tuple = ()


@dataclass
class ExecutorConfig:
    kind: str = "serial"  # serial | ray
    address: str | None = None  # ray: auto, HOST:PORT; None starts a Ray cluster of this machine's own
    workers: int | None = None  # ray: tasks running at once (default: the cluster's CPUs / threads)
    threads: int | None = None  # torch threads per task (serial: torch's default; ray: 1)
    retries: int = 3  # ray: times a task lost with its worker or node is run again


@contextmanager
def torch_threads(threads: int | None):
    """Run with `threads` torch threads (None: as they are), restoring them after."""
    import torch

    before = torch.get_num_threads()
    if threads:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _torch_threads_text(threads: int) -> str:
    return f"{threads} torch thread{'s' if threads > 1 else ''}"


def _failed(task: Task, exc: BaseException) -> BaseException:
    """A task's error names the task: one line for a user error, the traceback kept otherwise."""
    if isinstance(exc, MarmotError):
        return MarmotError(f"task {task.key}: {exc}")
    exc.add_note(f"in task {task.key}")
    return exc


class Executor(ABC):
    def __init__(self, config: ExecutorConfig):
        self.config = config
        self.threads = config.threads  # torch threads per task (None: as they are)

    @abstractmethod
    def map(self, tasks: Iterable[Task]) -> Iterator:
        """The tasks' results in task order, each as soon as it and those before it are done."""

    @abstractmethod
    def describe(self) -> str:
        """How the tasks ran, for a run's summary."""


class SerialExecutor(Executor):
    def describe(self) -> str:
        import torch

        return f"serial, {_torch_threads_text(self.threads or torch.get_num_threads())}"

    def map(self, tasks: Iterable[Task]) -> Iterator:
        for task in tasks:
            with torch_threads(self.threads):
                try:
                    result = task.fn(*task.args)
                except Exception as exc:
                    raise _failed(task, exc) from None
            yield result


def huge_page_tunables() -> str:
    """GLIBC_TUNABLES for the workers, with glibc's malloc asking for transparent huge pages
    (glibc >= 2.35; most distributions give them only to who asks, THP `madvise`). A training
    step's activations, hundreds of MB for SelfOracle's CAE, then fault in as 2 MB pages, not
    4 KB ones: the CAE and VAE train a quarter to a third faster, the driving models little, to
    the same bits and peak memory. It must be set before a process starts, hence only for the workers Ray
    launches; a hugetlb setting the user made stands. Other C libraries ignore it."""
    tunables = os.environ.get("GLIBC_TUNABLES", "")
    return tunables if "glibc.malloc.hugetlb" in tunables else ":".join(filter(None, (tunables, "glibc.malloc.hugetlb=1")))


def _run_task(fn: Callable, args: tuple, threads: int):
    """What a Ray worker runs: the task with its torch threads pinned."""
    with torch_threads(threads):
        return fn(*args)


class RayExecutor(Executor):
    """Tasks as `ray.remote` calls with `threads` CPUs each and `retries` for lost workers; up to two
    per worker are in flight ahead of the consumer. The cluster is joined (or a local one started)
    at the first task, so a command whose stages are all done starts none."""

    def __init__(self, config: ExecutorConfig):
        super().__init__(config)
        try:
            import ray  # noqa: F401
        except ImportError:
            raise MarmotError("--executor ray: ray is not installed (pip install ray)") from None
        self.threads = config.threads or 1
        self._workers = None

    @property
    def workers(self) -> int:
        """Tasks running at once: --workers, else the cluster's CPUs / threads (joins the cluster)."""
        if self._workers is None:
            self._connect()
        return self._workers

    def describe(self) -> str:
        if self._workers is None:
            return "ray, not started (nothing to run)"
        return f"ray, {self._workers} workers of {_torch_threads_text(self.threads)}"

    def _connect(self) -> None:
        import ray

        config = self.config
        os.environ.setdefault("RAY_IGNORE_UNHANDLED_ERRORS", "1")  # the errors of tasks abandoned after a failure
        if not ray.is_initialized():
            # no address: a cluster of this machine's own, never one a `ray start` left running here
            local = config.address is None
            try:
                ray.init(address="local" if local else config.address,
                         num_cpus=config.workers * self.threads if local and config.workers else None,
                         runtime_env={"env_vars": {"GLIBC_TUNABLES": huge_page_tunables()}},
                         include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                where = "cannot start a local Ray cluster" if local else f"--address {config.address}: cannot join the Ray cluster"
                raise MarmotError(f"{where} ({one_line(exc, 300)})") from None
        cpus = int(ray.cluster_resources().get("CPU", 1))
        if cpus < self.threads:
            raise MarmotError(f"--threads {self.threads}: the Ray cluster has only {cpus} CPUs")
        self._workers = config.workers or max(1, cpus // self.threads)
        self._remote = ray.remote(_run_task).options(num_cpus=self.threads, max_retries=config.retries,
                                                     retry_exceptions=False)

    def map(self, tasks: Iterable[Task]) -> Iterator:
        import ray
        from ray.exceptions import RayTaskError

        queue, pending = iter(tasks), deque()
        first = next(queue, None)
        if first is None:  # nothing to run: no cluster to start
            return
        queue = chain([first], queue)
        try:
            while True:
                while len(pending) < 2 * self.workers and (task := next(queue, None)) is not None:
                    pending.append((task, self._remote.remote(task.fn, task.args, self.threads)))
                if not pending:
                    return
                task, ref = pending.popleft()
                try:
                    result = ray.get(ref)
                except RayTaskError as exc:
                    raise _failed(task, exc.cause if exc.cause is not None else exc) from None
                except ray.exceptions.RayError as exc:  # lost more often than `retries`
                    raise MarmotError(f"task {task.key}: {type(exc).__name__}: {one_line(exc, 300)}") from None
                yield result
        finally:
            for _, ref in pending:
                ray.cancel(ref)


def make_executor(config: ExecutorConfig | None = None) -> Executor:
    config = config or ExecutorConfig()
    if config.kind not in EXECUTORS:
        raise MarmotError(f"--executor {config.kind}: expected one of {', '.join(EXECUTORS)}")
    if config.threads is not None and config.threads < 1 or config.workers is not None and config.workers < 1:
        raise MarmotError("--threads and --workers: expected positive numbers")
    return (RayExecutor if config.kind == "ray" else SerialExecutor)(config)


SERIAL = SerialExecutor(ExecutorConfig())
