"""``exorehab bench``: performance figures, measured on the machine it runs on.

Each section returns a dict of medians; ``--json`` prints them for scripts. Timing:
``repeats`` batches of ``number`` calls each; the figure is the median batch mean in
microseconds (robust to the scheduler's occasional long pause on a shared VM).
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["SECTIONS", "median_us", "run"]


def median_us(fn: Callable[[], object], number: int = 200, repeats: int = 50) -> float:
    """Median over ``repeats`` batches of the mean µs per call of ``fn``."""
    for _ in range(number):  # warm-up (JIT, caches)
        fn()
    batches = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        for _ in range(number):
            fn()
        batches.append((time.perf_counter_ns() - t0) / number / 1e3)
    return round(statistics.median(batches), 3)


def bench_plant() -> dict[str, float]:
    """The 7-DoF simulated plant (robot + default patient) and the robot API."""
    from plant import JointCommand, PatientProfile, SimConfig, SimulatedPlant, load_robot

    robot = load_robot("ets-marse")
    q = np.radians([10.0, 60.0, -10.0, 80.0, 20.0, -5.0, 10.0])
    qd = np.full(7, 0.3)
    out: dict[str, float] = {}
    for integrator in ("ode3", "rk4"):
        sim = SimulatedPlant(robot, SimConfig(integrator=integrator), PatientProfile(), q0=q)
        sim.configure()
        sim.activate()
        hold = JointCommand(sim.true_robot.gravity(q))
        sim.write(hold)

        def step(sim: SimulatedPlant = sim) -> None:
            sim.reset(q, qd)
            sim._step()

        def write(sim: SimulatedPlant = sim, hold: JointCommand = hold) -> None:
            sim.write(hold)

        # the integration step alone: 1 ms of physics (reset only rewrites 14 numbers)
        reset_us = median_us(lambda sim=sim: sim.reset(q, qd))  # type: ignore[misc]
        out[f"{integrator}_step_us"] = round(median_us(step) - reset_us, 3)
        out[f"{integrator}_write_us"] = median_us(write)  # + actuators, sensors, τp
    import pinocchio as pin

    m = robot.model
    d = m.createData()
    tau = np.zeros(7)
    out["aba_us"] = median_us(lambda: pin.aba(m, d, q, qd, tau))
    out["mass_matrix_us"] = median_us(lambda: robot.mass_matrix(q))
    out["nonlinear_us"] = median_us(lambda: robot.nonlinear(q, qd))
    out["fk_us"] = median_us(lambda: robot.fk(q, "handle"))
    out["jacobian_us"] = median_us(lambda: robot.jacobian(q, "handle"))
    return out


def bench_control() -> dict[str, object]:
    """7-DoF ``update`` medians per controller, RBF scaling, and the closed loop's speed.

    ``closed_loop_rtf``: simulated seconds per wall second of the full 1 kHz loop
    (plant with patient + ``rbf-ftsmc-pp`` + the tabulated 16 s Cartesian square +
    the runner, no recording), over the whole exercise.
    """
    from control.bench import bench_update
    from control.modes import PassiveMode
    from control.trajectories import make_exercise
    from plant import PatientProfile, SimConfig, SimulatedPlant, load_robot

    from .runner import ControlLoop

    upd = bench_update("ets-marse", steps=20000)
    scaling = {
        str(kq): bench_update("ets-marse", ("rbf-ftsmc-pp",), 5000, rbf_centres=kq)["rbf-ftsmc-pp"]
        for kq in (32, 128, 512, 1024)
    }
    from control.controllers import make_controller

    robot = load_robot("ets-marse")
    traj = make_exercise("cartesian-square", robot)
    rtfs = []
    for _ in range(3):
        plant = SimulatedPlant(robot, SimConfig(), PatientProfile(), q0=traj.start)
        loop = ControlLoop(plant, make_controller("rbf-ftsmc-pp", robot), PassiveMode(traj, 1e-3))
        loop.start()
        t0 = time.perf_counter()
        loop.run(traj.duration)
        rtfs.append(traj.duration / (time.perf_counter() - t0))
    rtf = statistics.median(rtfs)
    return {
        "transparent_update_us": _bench_transparent(robot),
        "update_us": {k: round(v["median_us"], 2) for k, v in upd.items()},
        "update_p99_us": {k: round(v["p99_us"], 2) for k, v in upd.items()},
        "rbf_scaling_us": {
            f"{kq} centres (k={int(v['k'])})": round(v["median_us"], 2) for kq, v in scaling.items()
        },
        "closed_loop_rtf": round(rtf, 2),
        "closed_loop_step_us": round(1e3 / rtf, 2),
    }


def _bench_transparent(robot: Any) -> dict[str, float]:
    """``TransparentMode.update`` (the reference of active ROM and of teach and replay:
    τ̂p by inverse dynamics, then the admittance) per 1 kHz tick, the patient pushing
    every joint: one joint free (an assessment) and every joint (teach)."""
    import numpy as np

    from control.assessment import Phase, TransparentMode
    from control.references import Limits
    from plant import JointState

    limits = Limits.for_patient(robot)
    q = 0.5 * (limits.lower + limits.upper)
    out = {}
    for name, all_free in (("one joint", False), ("all joints (teach)", True)):
        mode = TransparentMode(robot, limits, (Phase(3, 1, 1e9),), all_free=all_free)
        mode.reset(JointState(0.0, q.copy(), np.zeros(robot.n), np.zeros(robot.n)))
        state = JointState(0.0, q.copy(), np.zeros(robot.n), np.full(robot.n, -2.0))
        clock = iter(range(1, 10**9))

        def tick(
            mode: TransparentMode = mode, state: JointState = state, clock: Any = clock
        ) -> None:
            mode.update(next(clock) * 1e-3, 1e-3, state)

        out[name] = round(median_us(tick), 2)
    return out


def _bench_runtime() -> dict[str, object]:
    """See :mod:`app.bench_runtime` (a real server, 2 × 60 s of the realtime loop)."""
    from .bench_runtime import bench_runtime

    return bench_runtime()


def _bench_viewer() -> dict[str, object]:
    """See :func:`app.bench_runtime.bench_viewer` (2 × 30 s: the session loop without /
    with a 3D viewer) and :func:`app.bench_viewer.bench_healthz_with_views` (the web
    server's ``/healthz`` p50/p99 without / with 16 watched views)."""
    from .bench_runtime import bench_viewer
    from .bench_viewer import bench_healthz_with_views

    return {**bench_viewer(), **bench_healthz_with_views()}


def _bench_link() -> dict[str, object]:
    """See :mod:`plant.link.bench` (RTT, packet rate, IAE over the link vs in-process)."""
    from plant.link.bench import bench_link

    return bench_link()


def _bench_browser() -> dict[str, object]:
    """See :mod:`app.bench_browser` (STOP click → server receipt in headless Chromium)."""
    from .bench_browser import bench_browser

    return bench_browser()


def _bench_soak() -> dict[str, object]:
    """See :mod:`app.bench_soak` (K realtime sessions under abuse, one e-stop each;
    ``EXOREHAB_SOAK_SESSIONS``/``EXOREHAB_SOAK_SECONDS``, default 5 × 60 s)."""
    from .bench_soak import bench_soak

    return bench_soak()


def _bench_studies() -> dict[str, object]:
    """See :mod:`app.bench_studies` (a fixed batch of study runs on 1 and on all cores:
    runs per minute and the scaling ratio)."""
    from .bench_studies import bench_studies

    return bench_studies()


SECTIONS: dict[str, Callable[[], dict[str, object]]] = {
    "plant": bench_plant,  # type: ignore[dict-item]
    "control": bench_control,
    "runtime": _bench_runtime,
    "link": _bench_link,
    "viewer": _bench_viewer,
    "browser": _bench_browser,
    "soak": _bench_soak,
    "studies": _bench_studies,
}


def run(only: list[str] | None = None, progress: bool = True) -> dict[str, dict[str, object]]:
    names = only or list(SECTIONS)
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        raise SystemExit(
            f"exorehab bench: unknown section(s) {', '.join(unknown)}; "
            f"choose from {', '.join(SECTIONS)}"
        )
    results: dict[str, dict[str, object]] = {}
    for i, name in enumerate(names, 1):
        if progress:
            print(f"[{i}/{len(names)}] bench {name} …", file=sys.stderr, flush=True)
        results[name] = SECTIONS[name]()
    return results
