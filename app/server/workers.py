"""Heavy checks off the web process: a small pool of worker *processes*.

Checking an exercise against the device or a patient evaluates the reference on a
5 ms grid and runs Pinocchio's inverse dynamics once per sample, from Python: about
1–1.5 ms of held GIL per second of exercise (a 600 s custom exercise: 0.7–1.5 s on the
development machine). In a thread of the web process that time is taken from the
event loop too (every request, every stream, the runtime's heartbeat while it still
lives there). :func:`run` sends such a function to a worker process instead; the
calling thread (a sync endpoint's, from the threadpool) waits without the GIL.

- One pool per process (:func:`start`, from the app's lifespan): a
  ``ProcessPoolExecutor`` with the **spawn** context (no forked copy of the server's
  threads, locks and sockets), ``EXOREHAB_WORKER_PROCESSES`` workers (default 1; the
  machine has few cores and the control loops need them). Starting a worker and
  importing the checks takes about 1.3 s, so the lifespan warms one up in the
  background, and the pool outlives an app that stops (it is reused by the next one
  in the same process, e.g. in tests, and ends with the process).
- No pool (``worker_processes=0``, or it could not start, or it broke): the function
  runs in the calling thread, as before, and the log says so once.
- What crosses to a worker must pickle: module-level functions, plain data, numpy
  arrays, frozen dataclasses; exceptions come back as raised.

Measured (``.venv/bin/python tests/server/bench_heavy_checks.py 0`` vs ``… 1``: one
2000-waypoint, 600 s exercise POSTed to a uvicorn in the same process, 2-core VM
shared with other work, load average 8–15): the web process's own CPU per POST, i.e.
GIL time taken from its event loop, was 784–964 ms inline and 64–224 ms with a worker
(the rest of that is the in-process client encoding the 0.2 MB body). ``/healthz``
during the POST: inline p99 26–207 ms, max 28–547 ms; with a worker p99 10–204 ms, max
17–402 ms — on a machine this loaded the latencies are the host's, not a figure of the
change; the CPU figure is.

Imports nothing from the project.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

__all__ = ["active", "run", "shutdown", "start", "stop"]

log = logging.getLogger("exorehab.server")

T = TypeVar("T")

_lock = threading.Lock()
_pool: Executor | None = None
_size = 0
_said_inline = False


def _watch_parent(parent: int) -> None:
    """In each worker: end when the web process is gone (a SIGKILL leaves no one to
    shut the pool down; an orphaned worker would hold its pipes and the log open)."""
    import os
    import time

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def _warm() -> None:
    """Run in a new worker: import what the checks need, so the first one is fast."""
    import importlib

    importlib.import_module("app.server.exercises")


def start(processes: int) -> None:
    """Make sure a pool of ``processes`` workers exists (0: none; run inline)."""
    global _pool, _size
    with _lock:
        if processes == _size and (_pool is not None or processes == 0):
            return
        old, _pool, _size = _pool, None, processes
        if processes > 0:
            try:
                pool = ProcessPoolExecutor(
                    max_workers=processes,
                    mp_context=multiprocessing.get_context("spawn"),
                    initializer=_watch_parent,
                    initargs=(os.getpid(),),
                )
                pool.submit(_warm)  # in the background: spawning takes ~1.3 s
                _pool = pool
            except (OSError, ValueError, RuntimeError) as exc:
                log.warning(
                    "worker processes could not start (%s): heavy checks run in the web "
                    "process, where they hold up every request",
                    type(exc).__name__,
                )
    if old is not None:
        old.shutdown(wait=False, cancel_futures=True)


def stop() -> None:
    """An app stopped: nothing to do. The pool is kept for the next app of this process
    (it ends with the process: ``concurrent.futures`` joins its workers at exit)."""


def shutdown() -> None:
    """The process ends (``exorehab serve`` after uvicorn): end the workers now, without
    waiting for a warm-up or a check under way (measured: a SIGTERM during the
    warm-up otherwise kept the server alive > 30 s on the loaded 2-core VM, joining a
    worker still importing Pinocchio). ``ProcessPoolExecutor`` has no public way to
    terminate its workers before Python 3.14 (``terminate_workers``): its ``_processes``."""
    global _pool, _size
    with _lock:
        pool, _pool, _size = _pool, None, 0
    if pool is None:
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        proc.terminate()
    for proc in procs:
        proc.join(5)


def active() -> bool:
    """Whether :func:`run` sends work to a worker process now."""
    return _pool is not None


def run(fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` in a worker process (inline when there is none); blocks the
    calling thread, so call it from a thread (a sync endpoint), not from the event loop."""
    global _pool, _size, _said_inline
    pool = _pool
    if pool is None:
        if _size > 0 and not _said_inline:
            _said_inline = True
            log.warning("no worker process: a heavy check runs in the web process")
        return fn(*args)
    try:
        future = pool.submit(fn, *args)
    except RuntimeError:  # shut down meanwhile (interpreter exit)
        return fn(*args)
    try:
        return future.result()
    except BrokenProcessPool:
        log.error("the worker pool broke (a worker died): restarting it, this check runs inline")
        with _lock:
            if _pool is pool:
                _pool = None
                size, _size = _size, 0
            else:
                size = 0
        if size:
            start(size)
        return fn(*args)
