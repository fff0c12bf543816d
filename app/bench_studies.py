"""``exorehab bench --only studies``: a study's throughput on 1 core and on all of them.

A fixed batch of real study runs (:func:`batch`: the first 8 virtual patients of
seed 0 × ``ftsmc-pp`` and ``pd-gravity`` × 3 s of the Cartesian square, 16 runs, each
the same :func:`app.population.run_one` a population study maps) is mapped with
:func:`app.parallel.pmap` once with ``workers=1`` (in this process) and once with
every CPU (spawned processes). Figures: runs per minute of each, their ratio (the
scaling; the ideal is the number of CPUs) and whether the two gave identical results.

The all-cores figure includes starting the processes (imports, compiled-code cache
loads): that is what a study pays, once per study. On a small batch it dominates (a
run is ~0.3 s, a process start several seconds), so the start is also measured on its
own — the same map over one 10 ms run per worker — and the steady figures subtract
it: ``steady_runs_per_min_all`` and ``scaling_ratio_steady`` are what a long study
(the robustness sweep: 1800 runs) sees. One warm-up run first, in this process, so the
1-core figure does not pay the first compile either. Wall-clock medians of
:data:`REPEATS` batches; the load average before and after is printed beside them,
since other work on the machine takes cores from the all-cores map first.
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import time

from .parallel import default_workers, pmap
from .population import PopulationRun, run_one, sample_patients

__all__ = ["BATCH_CONTROLLERS", "batch", "bench_studies"]

BATCH_PATIENTS = 8
BATCH_SEED = 0
BATCH_CONTROLLERS = ("ftsmc-pp", "pd-gravity")
BATCH_EXERCISE = "cartesian-square"
BATCH_S = 3.0  # [s] simulated per run
REPEATS = 2


def batch() -> list[PopulationRun]:
    """The fixed batch: 8 patients × 2 controllers × 3 s of the Cartesian square."""
    patients = sample_patients(BATCH_PATIENTS, seed=BATCH_SEED)
    return [
        PopulationRun(p, c, BATCH_EXERCISE, BATCH_S) for p in patients for c in BATCH_CONTROLLERS
    ]


def bench_studies() -> dict[str, object]:
    tasks = batch()
    n = default_workers()
    starts = [dataclasses.replace(t, duration=0.01) for t in tasks[:n]]
    load_before = os.getloadavg()[0]
    pmap(run_one, tasks[:1], workers=1)  # warm-up: imports and compiled-code caches
    times: dict[int, list[float]] = {1: [], n: []}
    start_s: list[float] = []
    results: dict[int, list[dict[str, object]]] = {}
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        pmap(run_one, starts, workers=n)
        start_s.append(time.perf_counter() - t0)
        for w in (1, n):
            t0 = time.perf_counter()
            results[w] = pmap(run_one, tasks, workers=w)
            times[w].append(time.perf_counter() - t0)
    med = {w: statistics.median(ts) for w, ts in times.items()}
    start = statistics.median(start_s)
    per_min = {w: 60.0 * len(tasks) / t for w, t in med.items()}
    steady = 60.0 * len(tasks) / max(med[n] - start, 1e-9)
    return {
        "batch_runs": len(tasks),
        "batch": f"{BATCH_PATIENTS} patients × {', '.join(BATCH_CONTROLLERS)} × "
        f"{BATCH_S:g} s {BATCH_EXERCISE}",
        "cpus": n,
        "runs_per_min_1_worker": round(per_min[1], 2),
        f"runs_per_min_{n}_workers": round(per_min[n], 2),
        "scaling_ratio": round(per_min[n] / per_min[1], 2),
        "process_start_s": round(start, 2),
        "steady_runs_per_min_all": round(steady, 2),
        "scaling_ratio_steady": round(steady / per_min[1], 2),
        "identical_results": results[1] == results[n],
        "load_average_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
    }
