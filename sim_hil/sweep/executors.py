"""Where a sweep's runs execute: local worker processes, or the workers of a Dask cluster.

Both take RunTasks and yield RunOutcomes as runs finish (in any order), keeping only a few
tasks per worker in flight: a sweep of 100,000 runs does not queue 100,000 tasks, and an
interrupted one loses at most the runs in flight.

- LocalExecutor: ``workers`` processes (default: every core), started with the 'spawn'
  context, never 'fork' (numba's and the interpreter's threads do not survive a fork), nor
  'forkserver' (its server, the workers' parent, outlives a killed sweep, and so do they).
  Each worker loads the compiled code once, in its initializer, and asks the kernel to end it
  when the sweep's process dies, so a killed sweep leaves no worker behind (Linux).
- DaskExecutor: a ``distributed`` Client connected to ``tcp://HOST:PORT``; the workers must
  have this project installed (they import sim_hil.sweep.run); each loads the compiled code
  once, when the sweep starts (Client.run) or at its first run, whichever comes first.
"""

from __future__ import annotations

import multiprocessing
import os
import re
import sys
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from types import TracebackType
from typing import Any, Protocol

from sim_hil.sweep.run import RunOutcome, RunTask, execute, prepare_worker

IN_FLIGHT_PER_WORKER = 2  # one running, one queued: no worker waits on the sweep's process
SCHEDULER_ADDRESS = re.compile(r"(tcp|tls|inproc|ws|wss)://[^\s:/]+(:\d{1,5})?")


class ExecutorError(Exception):
    """The executor could not start or lost its workers; the message says which and why."""


class Executor(Protocol):
    """Runs tasks; yields their outcomes as they finish. A context manager."""

    workers: int

    def __enter__(self) -> Executor: ...

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None: ...

    def outcomes(self, tasks: Iterable[RunTask]) -> Iterator[RunOutcome]: ...


def _die_with_parent() -> None:
    """PR_SET_PDEATHSIG (prctl(2)): SIGTERM to this worker when its parent dies."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM), 0, 0, 0)


def _initialize_local_worker() -> None:
    _die_with_parent()
    prepare_worker()


def usable_cores() -> int:
    """The cores this process may run on (its affinity mask, e.g. a container's or taskset's
    limit), not merely how many the machine has."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


class LocalExecutor:
    """``workers`` processes on this machine."""

    def __init__(self, workers: int | None = None) -> None:
        if workers is not None and workers < 1:
            raise ValueError(f"workers: {workers}: at least 1")
        self.workers = workers or usable_cores()
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> LocalExecutor:
        # 'spawn': each worker is the sweep's own child, so the kernel's parent-death signal
        # reaches it when the sweep is killed (a fork server would outlive the sweep).
        context = multiprocessing.get_context("spawn")
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers, mp_context=context, initializer=_initialize_local_worker
        )
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        if self._pool is not None:
            # Interrupted: drop the queued runs, do not wait for them (they run again).
            self._pool.shutdown(wait=error is None, cancel_futures=True)
            self._pool = None

    def outcomes(self, tasks: Iterable[RunTask]) -> Iterator[RunOutcome]:
        assert self._pool is not None, "use LocalExecutor as a context manager"
        pool = self._pool
        from concurrent.futures.process import BrokenProcessPool

        queue = iter(tasks)
        running: set[Future[RunOutcome]] = set()
        limit = IN_FLIGHT_PER_WORKER * self.workers
        try:
            while True:
                for task in queue:
                    running.add(pool.submit(execute, task))
                    if len(running) >= limit:
                        break
                if not running:
                    return
                finished, running = wait(running, return_when=FIRST_COMPLETED)
                for future in finished:
                    yield future.result()
        except BrokenProcessPool as exc:
            raise ExecutorError(
                f"a worker process died ({exc}); the finished runs are "
                "kept: run the sweep again to resume"
            ) from exc


class DaskExecutor:
    """The workers of a Dask distributed cluster, through its scheduler at ``address``."""

    def __init__(self, address: str, connect_timeout_s: float = 30.0) -> None:
        if not SCHEDULER_ADDRESS.fullmatch(address):
            raise ValueError(f"--scheduler {address!r}: expected tcp://HOST:PORT")
        self.address = address
        self.connect_timeout_s = connect_timeout_s
        self.workers = 0
        self._client: Any = None

    def __enter__(self) -> DaskExecutor:
        try:
            from distributed import Client
        except ImportError as exc:
            raise ExecutorError(
                "--scheduler needs Dask distributed: pip install '.[dask]' in the checkout"
            ) from exc
        try:
            self._client = Client(self.address, timeout=self.connect_timeout_s)
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(
                f"cannot reach the Dask scheduler at {self.address}: {exc}"
            ) from exc
        threads = self._client.nthreads()
        self.workers = max(1, sum(threads.values()))
        try:
            # Load the compiled code on every worker now, in parallel, not in the first runs.
            self._client.run(prepare_worker)
        except Exception as exc:
            self.__exit__(type(exc), exc, None)
            raise ExecutorError(
                f"the Dask workers at {self.address} cannot import the "
                f"simulator (is this project installed there?): {exc}"
            ) from exc
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def outcomes(self, tasks: Iterable[RunTask]) -> Iterator[RunOutcome]:
        assert self._client is not None, "use DaskExecutor as a context manager"
        from distributed import as_completed

        client = self._client
        queue = iter(tasks)
        # Workers that join later are counted as their tasks finish: at least one per worker.
        limit = IN_FLIGHT_PER_WORKER * self.workers
        # pure=False: two runs with equal inputs are still two runs (no result sharing).
        first = [client.submit(execute, task, pure=False) for task in _take(queue, limit)]
        if not first:
            return
        flowing = as_completed(first)
        try:
            for future in flowing:
                outcome = future.result()
                future.release()
                yield outcome
                for task in _take(queue, 1):
                    flowing.add(client.submit(execute, task, pure=False))
        except (OSError, TimeoutError) as exc:
            raise ExecutorError(
                f"lost the Dask scheduler at {self.address}: {exc}; the "
                "finished runs are kept: run the sweep again to resume"
            ) from exc


def _take(queue: Iterator[RunTask], count: int) -> list[RunTask]:
    taken = []
    for task in queue:
        taken.append(task)
        if len(taken) >= count:
            break
    return taken


def make_executor(workers: int | None, scheduler: str | None) -> Executor:
    """The executor the command line asks for: Dask with a scheduler, else local."""
    if scheduler is not None:
        return DaskExecutor(scheduler)
    return LocalExecutor(workers)
