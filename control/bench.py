"""Per-update cost of the controllers (``exorehab bench --only control`` reports it).

Times ``Controller.update`` alone (``time.perf_counter_ns`` around each call) on
pre-built samples near mid-range, after a warm-up that compiles the kernels: median
and 99th percentile in µs, per controller, and for ``rbf-ftsmc-pp`` against the number
of RBF centres. The numbers include the robot-model calls each law makes (``D(q)``;
``C q̇ + G`` for the model-based laws).

May import: ``numpy``, ``plant``, ``control``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from plant import JointState, load_robot

from .base import RefSample
from .controllers import CONTROLLER_NAMES, make_controller

__all__ = ["bench_update"]


def _samples(robot: Any, steps: int, seed: int) -> tuple[list[JointState], list[RefSample]]:
    n = robot.n
    rng = np.random.default_rng(seed)
    mid = 0.5 * (robot.lower + robot.upper)
    q = mid + 0.01 * rng.standard_normal((steps, n))
    qd = 0.1 * rng.standard_normal((steps, n))
    t = np.arange(steps) * 1e-3
    states = [
        JointState(float(t[i]), q[i], qd[i], np.zeros(n), np.zeros(3), i) for i in range(steps)
    ]
    refs = [
        RefSample(mid + 0.01 * np.sin(t[i]), np.full(n, 0.01 * np.cos(t[i])), np.zeros(n))
        for i in range(steps)
    ]
    return states, refs


def bench_update(
    robot_name: str = "ets-marse",
    names: Sequence[str] = CONTROLLER_NAMES,
    steps: int = 20000,
    seed: int = 0,
    **gain_overrides: Any,
) -> dict[str, dict[str, float]]:
    """``{name: {"median_us", "p99_us", "k"}}`` of ``update`` for each controller."""
    robot = load_robot(robot_name)
    states, refs = _samples(robot, steps, seed)
    out: dict[str, dict[str, float]] = {}
    for name in names:
        kw = gain_overrides if name == "rbf-ftsmc-pp" else {}
        c = make_controller(name, robot, **kw)
        c.reset(states[0])
        for i in range(min(500, steps)):  # compile + warm caches
            c.update(states[i].t, 1e-3, states[i], refs[i])
        c.reset(states[0])
        ts = np.empty(steps)
        clock = time.perf_counter_ns
        for i in range(steps):
            t0 = clock()
            c.update(states[i].t, 1e-3, states[i], refs[i])
            ts[i] = clock() - t0
        rbf = getattr(c, "rbf", None)
        out[name] = {
            "median_us": float(np.median(ts)) / 1e3,
            "p99_us": float(np.percentile(ts, 99)) / 1e3,
            "k": float(rbf.k) if rbf is not None else 0.0,
        }
    return out
