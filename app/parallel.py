"""Run a study's independent runs on all local cores, or on a Dask cluster.

One entry point, :func:`pmap`: ``fn`` applied to each item, results in the items'
order, whichever executor ran them. ``fn`` must be a module-level function and the
items picklable (they cross a process boundary). A seeded run is a pure function of
its item, so the results are identical on any executor and any number of workers
(``tests/app/test_parallel.py`` compares a small study's ``results.json`` byte for
byte: in this process, on 2 local processes and on a 2-process Dask cluster).

Executors (:data:`EXECUTORS`):

- ``local`` (default) — ``workers`` spawned processes on this machine
  (``concurrent.futures.ProcessPoolExecutor``; ``workers=1`` runs in this process).
- ``dask`` — Dask distributed, the optional extra ``cluster``
  (``pip install 'exorehab[cluster]'``). ``address=None`` starts a throw-away
  ``LocalCluster`` of ``workers`` single-threaded worker processes, every socket on
  127.0.0.1 (its HTTP status page on a free port); ``address="tcp://host:8786"``
  submits to a running cluster's scheduler (its workers must have this project
  installed, at the same version).

**Why Dask distributed and not Ray** (the issue asks to choose and write it down):
it is pure Python (dask and distributed plus small pure-Python dependencies, about
35 MB installed here; no native runtime, object store or raylet/GCS daemons as Ray
brings), a ``LocalCluster`` starts in a couple of seconds in a
test and binds only where it is told, ``Client(address)`` is the whole cluster
story (``dask scheduler`` / ``dask worker ADDR`` by hand, or dask-jobqueue,
dask-kubernetes, Coiled for SLURM/PBS/Kubernetes/cloud), and its futures API maps
one-to-one onto ``concurrent.futures``, so the two executors share this module's
shape. A study is a bag of independent CPU-bound runs of a few seconds each; Ray's
strengths (actors, a shared-memory object store, GPU scheduling) buy nothing here.
No scheduler is written here: the ProcessPool and Dask's scheduler do the work.

**Identical floating point.** Each task runs with the BLAS/OpenMP thread pools limited
to one thread (``threadpoolctl``): a multi-threaded BLAS splits a sum differently for
different thread counts, and Dask's workers start with ``OPENBLAS_NUM_THREADS=1``
while this process uses every core: without the limit two runs of a seeded population
study (2 patients × rbf-ftsmc-pp, pd-gravity) gave peak torques and chattering
differing in the 12th digit between Dask and local processes. One thread per task is
also the right use of the cores: the tasks themselves are the parallelism.

Errors: a failing run raises :class:`TaskFailed` naming the task, its item and the
original exception (chained); the other runs are cancelled. ``timeout`` bounds the
whole map (``TimeoutError``); connecting to a cluster is bounded by
:data:`CONNECT_TIMEOUT_S`.

Every study shares the command-line options (:func:`add_executor_arguments`,
:func:`executor_options`) and the progress bar over its runs (:class:`RunBar`, the
``progress`` of :func:`pmap`) — use those, not a copy (``app.robustness._Bar`` is one).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import get_context
from typing import Any, Generic, TypeVar

__all__ = [
    "CONNECT_TIMEOUT_S",
    "EXECUTORS",
    "ExecutorUnavailable",
    "RunBar",
    "TaskFailed",
    "add_executor_arguments",
    "default_workers",
    "executor_options",
    "pmap",
]

T = TypeVar("T")
R = TypeVar("R")

EXECUTORS = ("local", "dask")
CONNECT_TIMEOUT_S = 30.0
"""[s] to reach a cluster's scheduler, or for a LocalCluster's workers to come up."""


class TaskFailed(RuntimeError):
    """One of :func:`pmap`'s tasks raised; ``__cause__`` is the original exception."""

    def __init__(self, index: int, total: int, item: object, exc: BaseException) -> None:
        self.index, self.item = index, item
        text = repr(item)
        text = text if len(text) <= 160 else text[:157] + "..."
        super().__init__(
            f"task {index + 1} of {total} failed on {text}: {type(exc).__name__}: {exc}"
        )


class ExecutorUnavailable(RuntimeError):
    """The executor asked for is not installed (the optional extra ``cluster``)."""


class _OneThread(Generic[T, R]):
    """``fn`` with the BLAS/OpenMP pools of its process limited to one thread."""

    def __init__(self, fn: Callable[[T], R]) -> None:
        self.fn = fn

    def __call__(self, x: T) -> R:
        import numpy  # noqa: F401  (loads the BLAS, so that there is a pool to limit)
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            return self.fn(x)


def default_workers() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _check(workers: int | None, executor: str, address: str | None) -> int:
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, not {executor!r}")
    if address is not None and executor == "local":
        raise ValueError("--address needs a cluster executor (--executor dask), not 'local'")
    if address is not None and not address.strip():
        raise ValueError("--address must not be empty (e.g. tcp://10.0.0.5:8786)")
    n = default_workers() if workers is None else workers
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"workers must be an integer >= 1, not {n!r}")
    return n


def pmap(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    workers: int | None = None,
    executor: str = "local",
    address: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    timeout: float | None = None,
) -> list[R]:
    """``[fn(x) for x in items]``, in parallel; ``progress(done, total)`` after each.

    ``workers``: processes (default: every CPU this process may use; 1 runs in this
    process with ``local``). With ``executor="dask"`` and an ``address``, the
    cluster's own workers run the tasks and ``workers`` only has to be valid.
    ``timeout`` [s]: bound on the whole map (``None``: none; in this process it is
    checked between tasks). Results keep the items' order; ``progress`` counts
    completions (in whatever order they finish).
    """
    n = _check(workers, executor, address)
    if timeout is not None and not timeout > 0:
        raise ValueError(f"timeout must be > 0 seconds, not {timeout!r}")
    items = list(items)
    task = _OneThread(fn)
    if executor == "dask":
        return _dask_map(task, items, n, address, progress, timeout)
    total = len(items)
    if n == 1 or total <= 1:  # in this process: the timeout is checked between tasks
        import time

        deadline = None if timeout is None else time.monotonic() + timeout
        out = []
        for i, x in enumerate(items):
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"{total - i} of {total} tasks unfinished after {timeout} s")
            try:
                out.append(task(x))
            except Exception as exc:
                raise TaskFailed(i, total, x, exc) from exc
            if progress:
                progress(i + 1, total)
        return out
    return _local_map(task, items, min(n, total), progress, timeout)


def _local_map(
    fn: Callable[[T], R],
    items: list[T],
    n: int,
    progress: Callable[[int, int], None] | None,
    timeout: float | None,
) -> list[R]:
    import time

    total = len(items)
    deadline = None if timeout is None else time.monotonic() + timeout
    # spawn, not fork: the parent may hold threads (tqdm's monitor, a server's pools)
    ex = ProcessPoolExecutor(max_workers=n, mp_context=get_context("spawn"))
    restore = _terminate_on_sigterm()
    futures: list[Future[R]] = [ex.submit(fn, x) for x in items]
    index = {id(f): i for i, f in enumerate(futures)}
    results: list[Any] = [None] * total
    pending: set[Future[R]] = set(futures)
    ok = False
    try:
        done_count = 0
        while pending:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise TimeoutError(f"{len(pending)} of {total} tasks unfinished after {timeout} s")
            done, pending = wait(pending, timeout=left, return_when=FIRST_COMPLETED)
            for f in sorted(done, key=lambda f: index[id(f)]):
                i = index[id(f)]
                exc = f.exception()
                if exc is not None:
                    raise TaskFailed(i, total, items[i], exc) from exc
                results[i] = f.result()
                done_count += 1
                if progress:
                    progress(done_count, total)
        ok = True
        return results
    finally:
        procs = list((getattr(ex, "_processes", None) or {}).values())  # CPython's pool
        ex.shutdown(wait=ok, cancel_futures=True)
        if not ok:  # a failure, the timeout or SIGTERM: do not wait for the runs going
            for p in procs:
                p.terminate()
                p.join(5.0)
        restore()


def _terminate_on_sigterm() -> Callable[[], None]:
    """While a local map runs, SIGTERM raises ``SystemExit(143)`` in this process (the
    main thread's), so the map's ``finally`` terminates its workers: by default SIGTERM
    ends the parent at once and its spawned workers run on, orphaned, to the end of
    their current task (measured: a ``compare --tune`` killed so left two tuning
    workers computing for 20 min). Returns the function that puts the previous handler
    back; outside the main thread (no signal handlers there) it does nothing."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def _exit(signum: int, _frame: Any) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, _exit)

    def restore() -> None:
        signal.signal(signal.SIGTERM, previous)

    return restore


def _dask_map(
    fn: Callable[[T], R],
    items: list[T],
    n: int,
    address: str | None,
    progress: Callable[[int, int], None] | None,
    timeout: float | None,
) -> list[R]:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise ExecutorUnavailable(
            "executor 'dask' needs Dask distributed, the optional extra 'cluster': "
            "pip install 'exorehab[cluster]' (or: pip install dask distributed)"
        ) from exc
    total = len(items)
    if total == 0:
        return []
    cluster = None
    client = None
    try:
        if address is None:
            cluster = LocalCluster(
                n_workers=min(n, total),
                threads_per_worker=1,  # a run is CPU-bound Python: one per process
                processes=True,
                host="127.0.0.1",
                protocol="tcp",
                dashboard_address="127.0.0.1:0",  # the scheduler always serves HTTP
                worker_dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster, timeout=CONNECT_TIMEOUT_S)
        else:
            client = Client(address, timeout=CONNECT_TIMEOUT_S)
        futures = client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * total
        try:
            completed = as_completed(futures, timeout=timeout, raise_errors=False)
            for done_count, f in enumerate(completed, 1):
                i = index[f.key]
                if f.status == "error":
                    cause = f.exception()
                    raise TaskFailed(i, total, items[i], cause) from cause
                results[i] = f.result()
                if progress:
                    progress(done_count, total)
        except BaseException:
            client.cancel(futures)
            raise
        return results
    finally:
        if client is not None:
            client.close(timeout=CONNECT_TIMEOUT_S)
        if cluster is not None:
            cluster.close(timeout=CONNECT_TIMEOUT_S)


class RunBar:
    """A tqdm bar over a study's runs on stderr: pass it as :func:`pmap`'s ``progress``."""

    def __init__(self, total: int, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="run", file=sys.stderr, mininterval=0.5)

    def __call__(self, done: int, total: int) -> None:
        if self.bar is not None:
            self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """``--workers N``, ``--executor {local,dask}``, ``--address ADDR`` for a study."""
    parser.add_argument(
        "--workers",
        type=int,
        default=None,
        help=f"processes (default: every CPU, here {default_workers()}; 1: in this process)",
    )
    parser.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="local",
        help="local processes, or Dask distributed (the optional extra 'cluster')",
    )
    parser.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default with "
        "--executor dask: a LocalCluster of --workers processes on 127.0.0.1)",
    )


def executor_options(args: argparse.Namespace) -> dict[str, Any]:
    """The :func:`pmap` keywords from :func:`add_executor_arguments`' options; bad
    combinations exit with the reason (``SystemExit``), before any run starts."""
    try:
        _check(args.workers, args.executor, args.address)
    except ValueError as exc:
        raise SystemExit(f"exorehab: {exc}") from None
    return {"workers": args.workers, "executor": args.executor, "address": args.address}
