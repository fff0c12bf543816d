"""The loop's own cost per period, and what a status costs, measured (not a test).

    .venv/bin/python -m tests.runtime.bench_loop_cost [seconds] [controller]

A session's control loop (``Worker``: simulated arm, ``rbf-ftsmc-pp`` by default, the
real-time clock) runs in this process for ``seconds`` (10) exactly as ``Worker.run``
drives it (commands, tick, status every 50 ms), under ``realtime_priority`` as the
control process does (SCHED_FIFO if allowed, no cyclic GC); a thread drains its
pipe. Prints the loop's own figures (``LoopStats.health``: lateness against each
cycle's own deadline, the loop's work per period) and the median cost of one
``Worker.status()`` and of one ``LoopStats.health()``, beside the former 50,001-bin
histogram's health (its sum and two cumsums, reproduced here for comparison).
"""

from __future__ import annotations

import json
import sys
import threading
import time
from multiprocessing import Pipe

import numpy as np

from app.runtime.spec import PlanItem, SessionSpec
from app.runtime.telemetry import FrameRing
from app.runtime.worker import Worker
from plant.link import realtime_priority


def _median_us(fn, n: int = 2000) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(n):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return round(float(np.median(times)) * 1e6, 2)


def _old_health(hist: np.ndarray) -> None:
    total = int(hist.sum())
    for p in (50, 99):
        np.searchsorted(np.cumsum(hist), p / 100.0 * total)


def main(seconds: float = 10.0, controller: str = "rbf-ftsmc-pp") -> dict[str, object]:
    spec = SessionSpec(
        session_id=1,
        mode="passive",
        plan=(PlanItem("elbow-flexion", repetitions=10),),
        controller=controller,
        clock="realtime",
    )
    ring = FrameRing(7)
    a, b = Pipe()
    stop = threading.Event()

    def drain() -> None:
        while not stop.is_set():
            if b.poll(0.05):
                b.recv()

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    w = Worker(a, spec, ring)
    try:
        with realtime_priority() as granted:
            w.handle({"cmd": "start"})
            end = time.monotonic() + seconds
            while time.monotonic() < end and w.state == "running":
                while a.poll():
                    w.handle(a.recv())
                w.tick()
                w._send_status()
        loop = w.loop.stats.health(w.dt, w.clock.now())
        out: dict[str, object] = {
            "seconds": seconds,
            "controller": controller,
            "sched": "fifo" if granted else "other",
            "state": w.state,
            "fault": w.fault,
            "loop": loop,
            "status_us": _median_us(w.status, 500),
            "health_us": _median_us(lambda: w.loop.stats.health(w.dt)),
            "old_health_50001_bins_us": _median_us(
                lambda: _old_health(np.zeros(50001, np.int64)), 300
            ),
        }
        return out
    finally:
        stop.set()
        reader.join(1.0)
        ring.close()
        a.close()
        b.close()


if __name__ == "__main__":
    args = sys.argv[1:]
    print(json.dumps(main(float(args[0]) if args else 10.0, *args[1:2]), indent=1))
