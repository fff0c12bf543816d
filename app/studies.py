"""The seed paper's studies, re-run: ``exorehab simulate`` and ``exorehab compare``.

A study is a :class:`Scenario` (robot, exercise, plant, patient, disturbance, the
controllers) run through the same :class:`app.runner.ControlLoop` the sessions use,
free-running. Each run's full-rate telemetry gives the §9 metrics
(``control.metrics``), the paper-style figures (``app.plots``) and ``report.md``;
nothing in a report is written by hand.

Scenarios (``control.md`` §8, §7 and plant.md):

- ``seed-2dof`` — all seven controllers on ``two-link-seed-printed`` (eq 48 as
  printed, closed form, which every model-based law also uses as its model), 5 s at
  1 ms with ode3, following eqs 51–52. Silent in the paper, stated here: the arm
  starts at rest at ``θd(0) + (0.05, −0.05)`` rad (inside φ0 = 0.1), and runs twice:
  without disturbance, and with ``τp = (2 sin 2πt, 1 cos 2πt)`` N·m.
- ``seed-7dof`` — Table 3's three laws plus ``pd-gravity`` on the ETS-MARSE carrying
  a simulated human arm (H = 1.75 m, M = 75 kg, unknown to every controller), the 16 s
  Cartesian square, realistic sensors (encoders, filtered velocity), the paper's
  gains for ``rbf-ftsmc-pp`` with the RBF pre-trained offline on the robot-only model
  (the paper's "training on the host PC"), then adapting online.

**Fairness.** Every controller of a scenario gets the same plant, disturbance,
sample time and torque limits. ``--tune`` applies one procedure to all of them
(:mod:`app.tuning`): the same seeded Optuna TPE search with the same number of trials
over two gain groups around the documented defaults, keeping the run with the least
total IAE among those that stay finite, under the same torque ceiling (the level the
paper calls harmful, 200 N·m, on the 2-DoF arm; the device limits on the ETS-MARSE)
and the same chattering ceiling (1000 N·m/s total variation per second, per joint).
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from control.bounds import reaching_time_bound, sliding_time_bound
from control.controllers import (
    CONTROLLER_NAMES,
    STRUCTURES,
    make_controller,
    pretrained_rbf,
    uses_rbf,
)
from control.gains import FtsmcGains, GainConfig, default_gains, with_overrides
from control.metrics import compute_metrics
from control.modes import PassiveMode
from control.settling import check_fixed_time
from control.trajectories import make_exercise
from plant import PatientProfile, SimConfig, SimulatedPlant, Sinusoid, load_robot
from plant.disturbances import TorqueEvent

from . import plots
from .runner import ControlLoop, Recorder

__all__ = [
    "SCENARIOS",
    "SEVEN_DOF_LAWS",
    "Run",
    "Scenario",
    "compare",
    "run_controller",
    "simulate",
]

Arr = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Scenario:
    name: str
    robot: str
    controllers: tuple[str, ...]
    exercise: str
    duration: float  # [s]
    description: str
    dt: float = 1e-3  # [s]
    sim: SimConfig = field(default_factory=SimConfig)
    patient: PatientProfile | None = None
    q_offset: tuple[float, ...] | None = None  # [rad] initial offset from θd(0)
    disturbance: tuple[TorqueEvent, ...] = ()
    pretrain_rbf: bool = False
    speed: float = 1.0
    repetitions: int = 1
    tune_torque_max: tuple[float, ...] | None = None  # [N·m] None: the device limits
    tune_chatter_max: float = 1000.0  # [N·m/s] per joint
    # robot-model mismatch: the plant's robot has link masses and inertias × (1 + m)
    # and friction × f (``Robot.scaled``); every controller keeps the nominal model
    mass_mismatch: float = 0.0
    friction_scale: float = 1.0


SEVEN_DOF_LAWS = (
    "rbf-ftsmc-pp",
    "rbf-ftsmc-pp-hardened",
    "ftsmc-pp",
    "ftsmc",
    "pd-gravity",
    "computed-torque",
    "computed-torque-dob",
)
"""The laws the 7-DoF studies compare (robustness, population): the paper's Table 3
pair and our hardened law, the references, and the baseline with integral action."""

SEED_2DOF_DISTURBANCE = Sinusoid((2.0, 1.0), 1.0, (0.0, math.pi / 2))

SCENARIOS: dict[str, Scenario] = {
    "seed-2dof": Scenario(
        name="seed-2dof",
        robot="two-link-seed-printed",
        controllers=CONTROLLER_NAMES,
        exercise="seed-2dof-steps",
        duration=5.0,
        description=(
            "eq 48 as printed (closed form, also every model-based law's model), 5 s at "
            "dt = 1 ms, ode3, exact sensors; eqs 51-52; start at rest at θd(0) + "
            "(0.05, -0.05) rad; τp = (2 sin 2πt, 1 cos 2πt) N·m"
        ),
        sim=SimConfig.ideal(integrator="ode3", joint_stops=False),
        q_offset=(0.05, -0.05),
        disturbance=(SEED_2DOF_DISTURBANCE,),
        tune_torque_max=(200.0, 200.0),
    ),
    "seed-7dof": Scenario(
        name="seed-7dof",
        robot="ets-marse",
        controllers=("rbf-ftsmc-pp", "ftsmc-pp", "ftsmc", "pd-gravity"),
        exercise="cartesian-square",
        duration=16.0,
        description=(
            "ETS-MARSE + simulated human arm (H = 1.75 m, M = 75 kg; unknown to the "
            "controllers), 16 s Cartesian square (0.15 m, frontal plane), dt = 1 ms, "
            "ode3, encoders 2^18/rev and 200 Hz filtered velocity, friction; paper "
            "gains for rbf-ftsmc-pp, RBF pre-trained offline on the robot-only model"
        ),
        sim=SimConfig(integrator="ode3"),
        patient=PatientProfile(height_m=1.75, mass_kg=75.0),
        pretrain_rbf=True,
    ),
}


def seven_dof_scenario(
    name: str, controller: str, exercise: str, duration: float, description: str, **changes: Any
) -> Scenario:
    """``seed-7dof``'s plant, patient and pre-trained RBF for one ``controller`` on
    ``exercise`` for ``duration`` [s], with ``changes`` (any other :class:`Scenario`
    field: ``sim``, ``patient``, ``mass_mismatch``, ...) applied: the one place the
    7-DoF studies (robustness, population) build their runs from."""
    return dataclasses.replace(
        SCENARIOS["seed-7dof"],
        name=name,
        controllers=(controller,),
        exercise=exercise,
        duration=duration,
        description=description,
        **changes,
    )


@dataclass
class Run:
    """One controller's run of a scenario."""

    name: str
    arrays: dict[str, Arr]
    metrics: dict[str, Any]
    gains: GainConfig
    wall_s: float
    handle: Arr | None = None  # (N, 3) [m]
    handle_ref: Arr | None = None


def _json_value(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, tuple | list):
        return [_json_value(x) for x in v]
    if isinstance(v, np.ndarray):
        return _json_value(v.tolist())
    return v


def gains_dict(g: GainConfig) -> dict[str, Any]:
    return {f.name: _json_value(getattr(g, f.name)) for f in dataclasses.fields(g)}  # type: ignore[arg-type]


def fixed_time_bounds(g: GainConfig) -> tuple[list[float], list[float]] | None:
    """``(T1, T2)`` per joint [s] for the composed law (eqs 39, 14); ``None`` otherwise."""
    if not isinstance(g, FtsmcGains):
        return None
    t1 = reaching_time_bound(g.beta1, g.beta2, g.nu1, g.nu2)
    t2 = sliding_time_bound(g.k, g.lam, g.gamma1, g.gamma2)
    return t1.tolist(), t2.tolist()


def run_controller(
    scn: Scenario,
    name: str,
    gains: GainConfig | None = None,
    disturbance: Sequence[TorqueEvent] | None = None,
    progress: Callable[[float], None] | None = None,
) -> Run:
    """Run one controller through ``scn`` and measure it."""
    robot = load_robot(scn.robot)
    traj = make_exercise(scn.exercise, robot, speed=scn.speed, repetitions=scn.repetitions)
    q0 = traj.start + (np.asarray(scn.q_offset) if scn.q_offset is not None else 0.0)
    dist = tuple(scn.disturbance if disturbance is None else disturbance)
    true = robot
    if scn.mass_mismatch != 0.0 or scn.friction_scale != 1.0:
        true = robot.scaled(1.0 + scn.mass_mismatch, scn.friction_scale)
    plant = SimulatedPlant(true, dataclasses.replace(scn.sim, dt=scn.dt), scn.patient, dist, q0)
    g = gains if gains is not None else default_gains(name, robot.n)
    rbf = None
    if uses_rbf(name) and scn.pretrain_rbf:
        assert isinstance(g, FtsmcGains)
        rbf, _ = pretrained_rbf(robot, g)
    ctrl = make_controller(name, robot, gains=g, rbf=rbf)
    steps = round(scn.duration / scn.dt)
    rec = Recorder(robot.n, steps)
    loop = ControlLoop(plant, ctrl, PassiveMode(traj, scn.dt), recorder=rec)
    t0 = time.perf_counter()
    loop.run(scn.duration, progress=progress)
    wall = time.perf_counter() - t0
    a = rec.arrays()
    handle = handle_ref = None
    if robot.n == 7:
        handle = np.array([robot.fk(q) for q in a["q"]])
        handle_ref = np.array([robot.fk(q) for q in a["q_ref"]])
    m = compute_metrics(a["t"], a["q"] - a["q_ref"], a["tau"], a["phi"], handle, handle_ref)
    bounds = fixed_time_bounds(g)
    finite = bool(np.isfinite(a["q"]).all() and np.isfinite(a["tau"]).all())
    metrics: dict[str, Any] = {
        "iae": m.iae.tolist(),
        "itae": m.itae.tolist(),
        "ise": m.ise.tolist(),
        "max_abs_error": m.max_abs_error.tolist(),
        "band_violations": int(m.band_violations.sum()) if m.band_violations is not None else 0,
        "band_violations_per_joint": _json_value(m.band_violations),
        "time_outside_band_s": _json_value(m.time_outside_band),
        "chattering": _json_value(m.chattering),
        "max_abs_torque": _json_value(m.tau_max),
        "rms_torque": _json_value(m.tau_rms),
        "saturated_fraction": float(np.mean(np.abs(a["tau"]) > robot.effort)),
        "finite": finite,
        "gains": gains_dict(g),
        "cartesian_error_max_m": m.handle_error_max,
        "cartesian_error_rms_m": m.handle_error_rms,
        "fixed_time_bound_s": [x + y for x, y in zip(*bounds, strict=True)] if bounds else None,
        "reaching_bound_t1_s": bounds[0] if bounds else None,
        "sliding_bound_t2_s": bounds[1] if bounds else None,
        # Theorem 1 in closed loop: |s|, |ε| settling beside T1 + T2 (control.settling)
        "fixed_time_check": (
            check_fixed_time(
                a["t"],
                a["q"] - a["q_ref"],
                a["qd"] - a["qd_ref"],
                a["s"],
                g,
                STRUCTURES[name].transform,
                scn.duration,
            ).as_dict()
            if isinstance(g, FtsmcGains)
            else None
        ),
        "wall_s": round(wall, 3),
        "realtime_factor": round(scn.duration / wall, 2),
    }
    return Run(name, a, metrics, g, wall, handle, handle_ref)


class _Progress:
    """A tqdm bar over simulated seconds of all the runs of a study (stderr)."""

    def __init__(self, total_s: float, enabled: bool) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(
                total=round(total_s, 1),
                unit="sim-s",
                file=sys.stderr,
                bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim-s [{elapsed}<{remaining}]",
                mininterval=0.5,
            )
        self._done = 0.0

    def run(self, label: str) -> Callable[[float], None]:
        base = self._done
        if self.bar is not None:
            self.bar.set_description(label, refresh=False)

        def cb(t: float) -> None:
            if self.bar is not None:  # update() redraws at most every mininterval
                self.bar.update(round(base + t - self.bar.n, 3))

        return cb

    def finish_run(self, duration: float) -> None:
        self._done += duration

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def compare(
    scenario: str,
    out: Path,
    tune_gains: bool = False,
    progress: bool = True,
    trials: int | None = None,
    seed: int = 0,
    workers: int | None = None,
    controllers: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Run a scenario's controllers; write ``results.json``, figures and ``report.md``.

    ``tune_gains``: tune every law first by the one procedure of :mod:`app.tuning`
    (``trials`` each, seeded by ``seed``, the laws in parallel on ``workers``).
    ``controllers``: these laws instead of the scenario's own (e.g. Table 3's with the
    hardened law and ``computed-torque-dob`` beside them)."""
    from control.controllers import CONTROLLER_NAMES

    if scenario not in SCENARIOS:
        raise SystemExit(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
    scn = SCENARIOS[scenario]
    if controllers is not None:
        bad = [c for c in controllers if c not in CONTROLLER_NAMES]
        if bad or not controllers or len(set(controllers)) != len(controllers):
            raise SystemExit(
                f"controllers must be distinct names of {', '.join(CONTROLLER_NAMES)}; "
                f"got {', '.join(controllers) or 'none'}"
            )
        scn = dataclasses.replace(scn, controllers=tuple(controllers))
    out.mkdir(parents=True, exist_ok=True)
    tuned: dict[str, GainConfig] = {}
    tuning: dict[str, Any] = {}
    if tune_gains:
        from .tuning import DEFAULT_TRIALS, tune_all

        n_trials = DEFAULT_TRIALS if trials is None else trials
        for name, (g, info) in tune_all(
            scn, scn.controllers, n_trials, seed, workers, progress=progress
        ).items():
            tuned[name], tuning[name] = g, info
    n_runs = len(scn.controllers) * (2 if scn.disturbance else 1)
    bar = _Progress(n_runs * scn.duration, progress)
    runs: dict[str, Run] = {}
    undisturbed: dict[str, Run] = {}
    try:
        for name in scn.controllers:
            gains = tuned.get(name)
            runs[name] = run_controller(scn, name, gains, progress=bar.run(name))
            bar.finish_run(scn.duration)
            if scn.disturbance:
                undisturbed[name] = run_controller(
                    scn, name, gains, disturbance=(), progress=bar.run(f"{name} (no τp)")
                )
                bar.finish_run(scn.duration)
    finally:
        bar.close()
    results: dict[str, Any] = {
        "scenario": scn.name,
        "robot": scn.robot,
        "dt": scn.dt,
        "duration": scn.duration,
        "integrator": scn.sim.integrator,
        "description": scn.description,
        "tuned": tune_gains,
        "controllers": {k: r.metrics for k, r in runs.items()},
    }
    if undisturbed:
        results["without_disturbance"] = {k: r.metrics for k, r in undisturbed.items()}
    from .fixed_time import fixed_time_runs

    # Theorem 1 from an offset, with the runs' own gains (None: the runs start at one)
    from_offset = fixed_time_runs(scn, {k: r.gains for k, r in runs.items()}, progress)
    if from_offset is not None:
        results["fixed_time_from_offset"] = from_offset
    if tuning:
        results["tuning"] = tuning
    (out / "results.json").write_text(json.dumps(results, indent=1))
    figures = write_figures(scn, runs, out)
    from .report import write_report

    write_report(scn, results, figures, out)
    return results


def write_figures(scn: Scenario, runs: dict[str, Run], out: Path) -> list[Path]:
    arrays = {k: r.arrays for k, r in runs.items()}
    if scn.robot.startswith("two-link"):
        figs = [
            plots.tracking_figure(arrays, out / "fig4_tracking.png", "Joint tracking (cf. Fig 4)"),
            plots.error_figure(
                arrays, out / "fig5_error.png", "Tracking error (cf. Fig 5)", bands=False
            ),
            plots.surface_figure(
                arrays, out / "fig6_surface.png", "Sliding variable, first 1 s (cf. Fig 6)"
            ),
            plots.torque_figure(arrays, out / "fig7_torque.png", "Torque (cf. Fig 7)"),
        ]
    else:
        figs = [
            plots.tracking_figure(arrays, out / "fig9_tracking.png", "Joint tracking (cf. Fig 9)"),
            plots.error_figure(
                arrays, out / "fig10_error.png", "Joint errors with ±φ(t) (cf. Fig 10)"
            ),
            plots.torque_figure(arrays, out / "fig11_torque.png", "Joint torques (cf. Fig 11)"),
        ]
        first = next(iter(runs.values()))
        if first.handle_ref is not None:
            paths = {k: r.handle for k, r in runs.items() if r.handle is not None}
            figs.append(
                plots.handle_path_figure(
                    first.handle_ref, paths, out / "fig12_handle.png", "Handle path (cf. Fig 12)"
                )
            )
    return figs


def simulate(
    robot: str,
    controller: str,
    exercise: str,
    duration: float | None,
    out: Path,
    patient: PatientProfile | None = None,
    progress: bool = True,
    **gain_overrides: Any,
) -> dict[str, Any]:
    """One closed-loop run; writes ``results.json`` and tracking/error/torque PNGs."""
    rb = load_robot(robot)
    traj = make_exercise(exercise, rb)
    dur = traj.duration if duration is None else duration
    scn = Scenario(
        name="simulate",
        robot=robot,
        controllers=(controller,),
        exercise=exercise,
        duration=dur,
        description=f"{controller} on {robot}, {exercise}",
        patient=patient if rb.n == 7 else None,
        pretrain_rbf=uses_rbf(controller),
    )
    gains = (
        with_overrides(default_gains(controller, rb.n), **gain_overrides)
        if gain_overrides
        else None
    )
    bar = _Progress(dur, progress)
    try:
        run = run_controller(scn, controller, gains, progress=bar.run(controller))
    finally:
        bar.close()
    out.mkdir(parents=True, exist_ok=True)
    result = {
        "robot": robot,
        "controller": controller,
        "exercise": exercise,
        "duration": dur,
        "dt": scn.dt,
        **run.metrics,
    }
    (out / "results.json").write_text(json.dumps(result, indent=1))
    arrays = {controller: run.arrays}
    plots.tracking_figure(arrays, out / "tracking.png", f"{controller}: {exercise}")
    plots.error_figure(arrays, out / "error.png", f"{controller}: error with ±φ(t)")
    plots.torque_figure(arrays, out / "torque.png", f"{controller}: torque")
    if run.handle is not None and run.handle_ref is not None:
        plots.handle_path_figure(
            run.handle_ref,
            {controller: run.handle},
            out / "handle.png",
            f"{controller}: handle path",
        )
    return result
