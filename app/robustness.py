"""``exorehab study robustness``: each law's margin on every axis of uncertainty (issue 12).

Every run is the 7-DoF plant of ``seed-7dof`` (ETS-MARSE carrying a simulated human
arm, H = 1.75 m, M = 75 kg, unknown to the controllers; ode3 at dt = 1 ms; encoders
2^18/rev, 200 Hz filtered velocity, friction) with *one* quantity moved off its
nominal value, driven by one of the 7-DoF laws with its documented default gains
(``control.gains.default_gains``; the same for every axis, no tuning) —
``rbf-ftsmc-pp`` with its RBF pre-trained offline on the robot-only model, as in
``seed-7dof``. A run is a picklable :class:`RunSpec` executed by :func:`run_one`,
mapped with :func:`app.parallel.pmap` (any executor, any number of workers: a seeded
run is a pure function of its spec).

Axes (:data:`AXES`; nominal value first, then the swept range):

- ``lag_ms`` — first-order actuator lag, 0 → 10 ms (``SimConfig.lag_s``);
- ``delay_ms`` — command delay in whole periods, 0 → 5 ms (``SimConfig.delay_steps``);
- ``noise_mrad`` — Gaussian encoder noise σ, 0 → 1 mrad (``SimConfig.noise_std_rad``);
- ``velocity_filter_hz`` — the velocity low-pass cutoff, 200 → 10 Hz (swept *down*);
- ``mass_mismatch`` — the plant's link masses and inertias × (1 + m), m ∈ [−0.3, 0.3]
  (``Robot.scaled``; every controller keeps the nominal model);
- ``friction_scale`` — the plant's viscous and Coulomb friction × f, f ∈ [0, 3];
- ``patient_mass_kg`` 40–150 (nominal 75), ``patient_height_m`` 1.50–2.00 (1.75),
  ``mas`` (Modified Ashworth Scale) 0–4, ``tremor_nm`` 0–3 N·m.

**Pass** (a run): the state and the torque stay finite; zero band violations against
the recorded envelope ``phi`` (see below); the handle error ``max ‖x − x_d‖`` stays
under :data:`HANDLE_ERROR_MAX_M` (1.5 cm); and ``max |τ_cmd|`` stays within the device's
effort limits on every joint. ``τ_cmd`` is what the law commanded (the recorder's
``tau``); the plant saturates at the same limits. Command saturation belongs to the
law and is declared per law (:func:`command_saturation`): the paper's law and the
default five baselines do not saturate their command (eq 25's saturation acts on
``s`` inside the reaching law, not on τ), so a command beyond a limit fails them;
``rbf-ftsmc-pp-hardened`` (``tau_max``) and ``computed-torque-dob`` saturate inside
the law, so they meet the torque criterion by construction.

**The band, declared.** The recorder's ``phi`` is the reporting envelope every gain
config carries (eq 4, ``phi0 = 0.1``, ``phif = 0.01`` rad, ``α = 2``): the PP laws use
it in their transform, the others do not enforce a band and are only measured against
it (``control.gains``: "so time outside the band compares like with like"). The study
applies it to every law, as the issue's "inside its band" reads for laws with a band.
Laws without one may fail on it at the nominal point, so the results also carry
``margins_without_band`` (the same runs, the band criterion dropped) and the report
shows both tables.

**Margin** (per controller and axis): walk outward from the nominal value along the
swept grid, on each side the axis has; the margin on a side is the last value such
that it and every swept value between the nominal and it pass on *every* exercise and
seed (contiguous from nominal: an isolated lucky point beyond a failure does not
count). One-sided axes give a number (``velocity_filter_hz``: the lowest cutoff that
passes); two-sided axes (``mass_mismatch``, ``friction_scale``, ``patient_mass_kg``,
``patient_height_m``) give ``[lo, hi]``. ``None`` (JSON ``null``): the law fails at the
nominal point already. The *widest* margin: the largest distance covered from the
nominal value (one-sided), or ``hi − lo`` (two-sided); equal extents are ties.

Choices the issue leaves open, stated here and in ``report.md``: each exercise runs
for its first :data:`FULL_DURATION_S` s (``--quick``: :data:`QUICK_DURATION_S` s of the
Cartesian square on the small :attr:`Axis.quick` grids); one seed (0) for the
encoder noise and the tremor phase; the heat maps (lag × noise, noise × velocity-filter
cutoff: :data:`HEATMAPS`) run on the first exercise only; a run that raises is a
failed run with the exception as its reason.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from plant import PatientProfile, SimConfig, load_robot

from .parallel import RunBar, add_executor_arguments, executor_options, pmap
from .studies import SEVEN_DOF_LAWS, Scenario, _json_value, run_controller, seven_dof_scenario

__all__ = [
    "AXES",
    "CONTROLLERS",
    "HANDLE_ERROR_MAX_M",
    "Axis",
    "RunSpec",
    "axis_margin",
    "build_specs",
    "register",
    "render_report",
    "run_one",
    "study",
    "widest",
]

CONTROLLERS = SEVEN_DOF_LAWS
"""The default 7-DoF set, each with its documented default gains (``--controllers``
takes any law of ``control.controllers.CONTROLLER_NAMES``, e.g. the hardened law)."""

EXERCISES_FULL = ("cartesian-square", "elbow-flexion", "shoulder-flexion")
EXERCISES_QUICK = ("cartesian-square",)
FULL_DURATION_S = 6.0  # [s] of each exercise (the square: 1.5 sides; flexions: the flexion)
QUICK_DURATION_S = 2.0  # [s]
DT = 1e-3  # [s]
HANDLE_ERROR_MAX_M = 0.015  # [m] the 1.5 cm
SEEDS = (0,)
HEATMAPS = {
    "heatmap_lag_noise.png": ("lag_ms", "noise_mrad"),
    "heatmap_noise_filter.png": ("noise_mrad", "velocity_filter_hz"),
}
"""Figure file → the two axes swept together (on the first exercise)."""
HEAT_FULL = {
    "lag_ms": (0.0, 2.0, 5.0, 10.0),
    "noise_mrad": (0.0, 0.25, 0.5, 1.0),
    "velocity_filter_hz": (25.0, 50.0, 100.0, 200.0),
}
"""The heat maps' values on the full study (each a subset of the axis's full grid)."""
NOMINAL_PATIENT = PatientProfile(height_m=1.75, mass_kg=75.0)


@dataclass(frozen=True)
class Axis:
    """One swept quantity: its nominal value and the full and quick grids (sorted)."""

    name: str
    label: str
    unit: str
    nominal: float
    full: tuple[float, ...]
    quick: tuple[float, ...]

    def __post_init__(self) -> None:
        for g in (self.full, self.quick):
            if self.nominal not in g or list(g) != sorted(g):
                raise ValueError(f"axis {self.name}: a grid must be sorted and hold the nominal")

    @property
    def sides(self) -> tuple[bool, bool]:
        """``(down, up)``: whether the full grid has values below / above nominal."""
        return min(self.full) < self.nominal, max(self.full) > self.nominal

    @property
    def two_sided(self) -> bool:
        return all(self.sides)


AXES: dict[str, Axis] = {
    a.name: a
    for a in (
        Axis(
            "lag_ms",
            "actuator lag",
            "ms",
            0.0,
            (0.0, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0),
            (0.0, 5.0, 10.0),
        ),
        Axis(
            "delay_ms", "command delay", "ms", 0.0, (0.0, 1.0, 2.0, 3.0, 4.0, 5.0), (0.0, 2.0, 5.0)
        ),
        Axis(
            "noise_mrad",
            "encoder noise σ",
            "mrad",
            0.0,
            (0.0, 0.1, 0.25, 0.5, 0.75, 1.0),
            (0.0, 0.5, 1.0),
        ),
        Axis(
            "velocity_filter_hz",
            "velocity-filter cutoff",
            "Hz",
            200.0,
            (10.0, 25.0, 50.0, 100.0, 200.0),
            (10.0, 50.0, 200.0),
        ),
        Axis(
            "mass_mismatch",
            "link mass/inertia mismatch",
            "×(1+m)",
            0.0,
            (-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3),
            (-0.3, 0.0, 0.3),
        ),
        Axis(
            "friction_scale",
            "friction scale",
            "×",
            1.0,
            (0.0, 0.5, 1.0, 1.5, 2.0, 3.0),
            (0.0, 1.0, 3.0),
        ),
        Axis(
            "patient_mass_kg",
            "patient mass",
            "kg",
            75.0,
            (40.0, 50.0, 60.0, 75.0, 90.0, 110.0, 130.0, 150.0),
            (40.0, 75.0, 150.0),
        ),
        Axis(
            "patient_height_m",
            "patient height",
            "m",
            1.75,
            (1.5, 1.6, 1.7, 1.75, 1.8, 1.9, 2.0),
            (1.5, 1.75, 2.0),
        ),
        Axis("mas", "spasticity (MAS)", "level", 0.0, (0.0, 1.0, 2.0, 3.0, 4.0), (0.0, 2.0, 4.0)),
        Axis(
            "tremor_nm",
            "tremor amplitude",
            "N·m",
            0.0,
            (0.0, 0.5, 1.0, 1.5, 2.0, 3.0),
            (0.0, 1.5, 3.0),
        ),
    )
}


# The hardened law's ablation (issue 12: each declared deviation has its own switch and
# an ablation): the hardened law with one switch turned back to the paper's value.
ABLATIONS: dict[str, tuple[str, dict[str, Any]]] = {
    "hardened-without-slow-eq44": ("rbf-ftsmc-pp-hardened", {"beta4": 0.3}),
    "hardened-without-ed-filter": ("rbf-ftsmc-pp-hardened", {"ed_filter_hz": math.inf}),
    "hardened-without-saturation": ("rbf-ftsmc-pp-hardened", {"tau_max": math.inf}),
    "hardened-without-wide-edge": ("rbf-ftsmc-pp-hardened", {"delta": 0.05}),
}


def law_and_gains(label: str) -> tuple[str, Any]:
    """``(law, gains)`` of a study row: a registered law with its defaults, or one of
    :data:`ABLATIONS` (its law's defaults with one switch reverted)."""
    from control.gains import default_gains, with_overrides

    law, over = ABLATIONS.get(label, (label, {}))
    g = default_gains(law, 7)
    return law, (with_overrides(g, **over) if over else g)


@dataclass(frozen=True)
class RunSpec:
    """One run: a controller on an exercise with ``axis = value`` (and optionally a
    second ``axis2 = value2``, for the heat map); ``axis = "nominal"`` moves nothing."""

    controller: str
    exercise: str
    axis: str
    value: float
    seed: int
    duration: float  # [s]
    axis2: str | None = None
    value2: float | None = None

    def settings(self) -> dict[str, float]:
        out = {} if self.axis == "nominal" else {self.axis: self.value}
        if self.axis2 is not None and self.value2 is not None:
            out[self.axis2] = self.value2
        return out


def scenario_for(spec: RunSpec) -> Scenario:
    """The ``seed-7dof`` plant with ``spec``'s settings applied (bad values raise)."""
    s = {name: ax.nominal for name, ax in AXES.items()}
    for k, v in spec.settings().items():
        if k not in AXES:
            raise ValueError(f"unknown axis {k!r}; choose from {', '.join(AXES)}")
        s[k] = float(v)
    steps = round(s["delay_ms"] * 1e-3 / DT)
    if not math.isclose(steps * DT * 1e3, s["delay_ms"], abs_tol=1e-9):
        raise ValueError(f"delay_ms = {s['delay_ms']!r} is not a whole number of {DT * 1e3:g} ms")
    if s["mas"] != int(s["mas"]):
        raise ValueError(f"mas = {s['mas']!r} is not an integer level 0..4")
    sim = SimConfig(
        dt=DT,
        integrator="ode3",
        seed=spec.seed,
        lag_s=s["lag_ms"] * 1e-3,
        delay_steps=steps,
        noise_std_rad=s["noise_mrad"] * 1e-3,
        velocity_filter_hz=s["velocity_filter_hz"],
    )
    patient = PatientProfile(
        height_m=s["patient_height_m"],
        mass_kg=s["patient_mass_kg"],
        mas_level=int(s["mas"]),
        tremor_amplitude_nm=s["tremor_nm"],
    )
    return seven_dof_scenario(
        "robustness",
        spec.controller,
        spec.exercise,
        spec.duration,
        f"{spec.controller} on {spec.exercise}, {spec.settings() or 'nominal'}",
        sim=sim,
        patient=patient,
        mass_mismatch=s["mass_mismatch"],
        friction_scale=s["friction_scale"],
    )


def judge(m: Mapping[str, Any], effort: Sequence[float]) -> list[str]:
    """The reasons a run fails (empty: it passes). ``m``: ``run_controller``'s metrics."""
    reasons: list[str] = []
    if not m["finite"]:
        reasons.append("non-finite state or torque")
    if m["band_violations"] > 0:
        reasons.append(f"band: {m['band_violations']} entries")
    err = float(m["cartesian_error_max_m"])
    if not err < HANDLE_ERROR_MAX_M:
        reasons.append(f"handle error {err * 100:.3g} cm ≥ {HANDLE_ERROR_MAX_M * 100:g} cm")
    peak, lim = np.asarray(m["max_abs_torque"], float), np.asarray(effort, float)
    over = [j for j in range(len(lim)) if not peak[j] <= lim[j]]
    if over:
        ratio = np.where(np.isfinite(peak), peak, np.inf) / lim
        w = int(np.argmax(ratio))
        joints = ", ".join(f"J{j + 1}" for j in over)
        reasons.append(
            f"torque beyond the limit on {joints} (worst J{w + 1}: {peak[w]:.3g} > {lim[w]:g} N·m)"
        )
    return reasons


def run_one(spec: RunSpec) -> dict[str, Any]:
    """Run ``spec`` and judge it: the per-run record of ``results.json``."""
    effort = load_robot("ets-marse").effort.tolist()
    rec: dict[str, Any] = {k: v for k, v in asdict(spec).items() if v is not None}
    try:
        law, gains = law_and_gains(spec.controller)
        m = run_controller(scenario_for(spec), law, gains).metrics
    except Exception as exc:  # a run that raises is a failed run, with its reason
        reason = f"error: {type(exc).__name__}: {exc}"
        return rec | {
            "finite": False,
            "pass": False,
            "pass_without_band": False,
            "reasons": [reason],
        }
    reasons = judge(m, effort)
    chat = np.asarray(m["chattering"], float)
    rec |= {
        "finite": m["finite"],
        "iae_mean": float(np.mean(m["iae"])),
        "handle_error_max_m": m["cartesian_error_max_m"],
        "peak_torque_nm": float(np.max(np.asarray(m["max_abs_torque"], float))),
        "max_abs_torque_nm": m["max_abs_torque"],
        "chattering_mean": float(np.mean(chat)),
        "band_violations": m["band_violations"],
        "pass": not reasons,
        "pass_without_band": all(r.startswith("band") for r in reasons),
        "reasons": reasons,
    }
    return {k: _json_value(v) for k, v in rec.items()}


# --------------------------------------------------------------------------- margins
def axis_margin(
    values: Sequence[float], passed: Mapping[float, bool], nominal: float
) -> tuple[float | None, float | None, float | None, float | None]:
    """``(lo, hi, first_fail_lo, first_fail_hi)`` of one axis for one law.

    ``passed[v]``: whether every run at ``v`` passed. ``lo``/``hi``: the margin below
    and above ``nominal`` (contiguous from it; ``lo = hi = nominal`` on a side the grid
    does not have), both ``None`` if the nominal fails. ``first_fail_*``: the first
    failing value walking outward on that side (``None``: the side passes to its end).
    """
    if nominal not in passed:
        raise ValueError(f"no result at the nominal value {nominal!r}")
    missing = [v for v in values if v not in passed]
    if missing:
        raise ValueError(f"no result at {missing}")
    if not passed[nominal]:
        return None, None, nominal, nominal
    out: list[float | None] = []
    for side in (
        sorted((v for v in values if v < nominal), reverse=True),
        sorted(v for v in values if v > nominal),
    ):
        reach, fail = nominal, None
        for v in side:
            if not passed[v]:
                fail = v
                break
            reach = v
        out += [reach, fail]
    return out[0], out[2], out[1], out[3]


def margin_value(axis: Axis, lo: float | None, hi: float | None) -> float | list[float] | None:
    """What ``results.json`` shows: a number for a one-sided axis, ``[lo, hi]`` else."""
    if lo is None or hi is None:
        return None
    if axis.two_sided:
        return [lo, hi]
    return lo if axis.sides[0] else hi


def extent(axis: Axis, margin: float | list[float] | None) -> float:
    """How far a margin reaches (−1: fails at nominal): ``|m − nominal|`` or ``hi − lo``."""
    if margin is None:
        return -1.0
    if isinstance(margin, list):
        return float(margin[1] - margin[0])
    return abs(float(margin) - axis.nominal)


def widest(results: Mapping[str, Any], axis: str, key: str = "margins") -> list[str]:
    """The laws with the widest margin on ``axis`` (several: a tie; none: all fail)."""
    ax = _axis(results, axis)
    ext = {c: extent(ax, r[key][axis]) for c, r in results["controllers"].items()}
    best = max(ext.values(), default=-1.0)
    return [] if best < 0 else [c for c, e in ext.items() if e == best]


def _axis(results: Mapping[str, Any], name: str) -> Axis:
    g = results["grid"][name]
    vals = tuple(g["values"])
    return Axis(name, g["label"], g["unit"], g["nominal"], vals, vals)


def _passed(runs: Sequence[Mapping[str, Any]], axis: Axis, key: str) -> dict[float, bool]:
    """``value → every run at it passed`` (the nominal runs count for the nominal)."""
    out: dict[float, bool] = {}
    for r in runs:
        if "axis2" in r:
            continue
        if r["axis"] == "nominal":
            v = axis.nominal
        elif r["axis"] == axis.name:
            v = r["value"]
        else:
            continue
        out[v] = out.get(v, True) and bool(r[key])
    return out


def margins_of(runs: Sequence[Mapping[str, Any]], axes: Sequence[Axis], key: str) -> dict[str, Any]:
    """``{"margins": {axis: m}, "first_failure": {axis: {"lo"|"hi": v}}}`` for one law."""
    margins: dict[str, Any] = {}
    first: dict[str, Any] = {}
    for ax in axes:
        passed = _passed(runs, ax, key)
        lo, hi, f_lo, f_hi = axis_margin(ax.full, passed, ax.nominal)
        margins[ax.name] = margin_value(ax, lo, hi)
        first[ax.name] = {k: v for k, v in (("lo", f_lo), ("hi", f_hi)) if v is not None}
    return {"margins": margins, "first_failure": first}


# --------------------------------------------------------------------------- the study
def build_specs(
    controllers: Sequence[str],
    axes: Sequence[Axis],
    exercises: Sequence[str],
    duration: float,
    quick: bool,
    seeds: Sequence[int] = SEEDS,
) -> list[RunSpec]:
    """Every run of the study: per law, exercise and seed the nominal run, each axis's
    off-nominal grid values, and (if both its axes are studied) the heat map's
    off-axis cells on the first exercise."""
    names = [a.name for a in axes]
    specs: list[RunSpec] = []
    for c in controllers:
        for ex in exercises:
            for seed in seeds:
                specs.append(RunSpec(c, ex, "nominal", 0.0, seed, duration))
                for ax in axes:
                    for v in ax.quick if quick else ax.full:
                        if v != ax.nominal:
                            specs.append(RunSpec(c, ex, ax.name, v, seed, duration))
        for hx, hy in _heatmaps(names).values():
            xs, ys = _heat_values(hx, quick), _heat_values(hy, quick)
            for seed in seeds:
                for x in xs:
                    for y in ys:
                        if x != AXES[hx].nominal and y != AXES[hy].nominal:
                            specs.append(RunSpec(c, exercises[0], hx, x, seed, duration, hy, y))
    return specs


def _heatmaps(names: Sequence[str]) -> dict[str, tuple[str, str]]:
    """The heat maps whose two axes are both studied."""
    return {f: xy for f, xy in HEATMAPS.items() if all(a in names for a in xy)}


def _heat_values(axis: str, quick: bool) -> tuple[float, ...]:
    """A heat map's values on ``axis`` (sorted; the cells on the map's edges at the
    nominal value reuse the axis's own runs)."""
    return AXES[axis].quick if quick else HEAT_FULL[axis]


def study(
    out: Path,
    *,
    quick: bool = False,
    controllers: Sequence[str] | None = None,
    axes: Sequence[str] | None = None,
    duration: float | None = None,
    progress: bool = True,
    pmap_options: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the study; write ``results.json``, ``margins.png``, the heat maps of
    :data:`HEATMAPS` whose axes are studied (``heatmap_lag_noise.png``, …)
    (when both its axes are studied) and ``report.md`` into ``out``."""
    from control.controllers import CONTROLLER_NAMES

    ctrls = list(controllers or CONTROLLERS)
    bad = [c for c in ctrls if c not in CONTROLLER_NAMES and c not in ABLATIONS]
    if bad or not ctrls:
        raise ValueError(
            f"unknown controller(s) {bad}; choose from {', '.join(CONTROLLER_NAMES)} "
            f"or the ablations {', '.join(ABLATIONS)}"
        )
    names = list(axes or AXES)
    bad = [a for a in names if a not in AXES]
    if bad or not names:
        raise ValueError(f"unknown axis/axes {bad}; choose from {', '.join(AXES)}")
    dur = (QUICK_DURATION_S if quick else FULL_DURATION_S) if duration is None else duration
    if not 0.0 < dur <= 16.0:
        raise ValueError(f"duration must be in (0, 16] s, not {dur!r}")
    exercises = EXERCISES_QUICK if quick else EXERCISES_FULL
    chosen = [AXES[a] for a in names]
    specs = build_specs(ctrls, chosen, exercises, dur, quick)
    bar = RunBar(len(specs), progress)
    t0 = time.perf_counter()
    try:
        records = pmap(run_one, specs, progress=bar, **dict(pmap_options or {}))
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    grid_axes = [
        Axis(a.name, a.label, a.unit, a.nominal, a.quick if quick else a.full, a.quick)
        for a in chosen
    ]
    results: dict[str, Any] = {
        "study": "robustness",
        "robot": "ets-marse",
        "dt": DT,
        "integrator": "ode3",
        "quick": quick,
        "exercises": list(exercises),
        "duration_s": dur,
        "seeds": list(SEEDS),
        "criteria": {
            "finite": True,
            "band_violations": 0,
            "band": _band_text(ctrls),
            "command_saturation": {c: command_saturation(c) for c in ctrls},
            "handle_error_max_m": HANDLE_ERROR_MAX_M,
            "torque_limits_nm": load_robot("ets-marse").effort.tolist(),
        },
        "grid": {
            a.name: {
                "values": list(a.full),
                "nominal": a.nominal,
                "label": a.label,
                "unit": a.unit,
                "two_sided": a.two_sided,
            }
            for a in grid_axes
        },
        "runs_total": len(specs),
        "wall_s": round(wall, 1),
        "controllers": {},
    }
    results["heatmaps"] = [
        {
            "file": f,
            "x": hx,
            "y": hy,
            "x_values": list(_heat_values(hx, quick)),
            "y_values": list(_heat_values(hy, quick)),
            "exercise": exercises[0],
        }
        for f, (hx, hy) in _heatmaps(names).items()
    ]
    for c in ctrls:
        runs = [r for r in records if r["controller"] == c]
        strict = margins_of(runs, grid_axes, "pass")
        loose = margins_of(runs, grid_axes, "pass_without_band")
        results["controllers"][c] = {
            "margins": strict["margins"],
            "first_failure": strict["first_failure"],
            "margins_without_band": loose["margins"],
            "runs": runs,
        }
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    figures = [margins_figure(results, out / "margins.png")]
    for h in results["heatmaps"]:
        figures.append(heatmap_figure(results, h, out / h["file"]))
    chat = chattering_figure(results, out / "chattering_noise.png")
    if chat is not None:
        figures.append(chat)
    results["targets"] = hardened_targets(results)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    (out / "report.md").write_text(render_report(results, [f.name for f in figures]))
    return results


def command_saturation(name: str) -> str | None:
    """How law ``name`` (its study gains) saturates its own command; ``None``: it does
    not. Read from the gains (``GainConfig.command_limit``), never from the law's name."""
    g = law_and_gains(name)[1]
    lim = g.command_limit(load_robot("ets-marse").effort)
    return None if lim is None else f"inside the law at {np.asarray(lim).tolist()} N·m"


def _band_text(controllers: Sequence[str]) -> str:
    """The envelope each law's default gains carry (eq 4), as the report states it."""
    per: dict[str, list[str]] = {}
    for c in controllers:
        g: Any = law_and_gains(c)[1]
        key = ", ".join(
            f"{k} {'/'.join(f'{x:g}' for x in sorted(set(np.atleast_1d(getattr(g, k)))))}"
            for k in ("phi0", "phif", "alpha")
        )
        per.setdefault(key, []).append(c)
    env = (
        "; ".join(f"{k} ({', '.join(v)})" for k, v in per.items())
        if len(per) > 1
        else next(iter(per))
    )
    return f"the recorded envelope phi(t) of eq 4 [rad, 1/s]: {env}, applied to every law"


# --------------------------------------------------------------------------- figures
def _norm(ax: Axis, v: float) -> float:
    lo, hi = min(ax.full), max(ax.full)
    return (v - lo) / (hi - lo)


def margins_figure(results: Mapping[str, Any], path: Path) -> Path:
    """Per axis, one bar per law spanning its margin, normalised to the swept range
    (0 = the lowest swept value, 1 = the highest; the dashed line is the nominal)."""
    import matplotlib.pyplot as plt

    from .plots import _COLOURS, _save

    names = list(results["grid"])
    ctrls = list(results["controllers"])
    cols = min(5, len(names))
    rows = math.ceil(len(names) / cols)
    fig, axs = plt.subplots(rows, cols, figsize=(2.6 * cols + 0.4, 3.0 * rows + 0.6), squeeze=False)
    for k, ax_plot in enumerate(axs.ravel()):
        if k >= len(names):
            ax_plot.set_visible(False)
            continue
        ax = _axis(results, names[k])
        nom = _norm(ax, ax.nominal)
        for i, c in enumerate(ctrls):
            m = results["controllers"][c]["margins"][ax.name]
            colour = _COLOURS.get(c) or plt.get_cmap("Greys")(0.35 + 0.6 * i / len(ctrls))
            if m is None:
                ax_plot.plot(i, nom, "x", color=colour, markersize=9, mew=2)
                continue
            lo, hi = m if isinstance(m, list) else sorted((ax.nominal, m))
            a, b = _norm(ax, lo), _norm(ax, hi)
            if b > a:
                ax_plot.bar(i, b - a, bottom=a, color=colour)
            else:  # passes at the nominal value only
                ax_plot.plot(i, a, "o", color=colour, markersize=8)
        ax_plot.axhline(nom, color="k", ls="--", lw=0.8)
        ax_plot.set_ylim(-0.05, 1.05)
        ax_plot.set_xticks(
            range(len(ctrls)), ctrls, rotation=60, fontsize=7, ha="right", rotation_mode="anchor"
        )
        lo_v, hi_v = min(ax.full), max(ax.full)
        ax_plot.set_title(f"{ax.name}\n[{lo_v:g}, {hi_v:g}] {ax.unit}", fontsize=8)
    fig.supylabel("margin / swept range", fontsize=9)
    title = "Robustness margins (bar: the margin; ● nominal only; × fails at nominal)"
    return _save(fig, path, title)


def heatmap_figure(results: Mapping[str, Any], h: Mapping[str, Any], path: Path) -> Path:
    """Per law, the max handle error [cm] over heat map ``h``'s two axes; failed cells ×."""
    import matplotlib.pyplot as plt

    xs, ys = h["x_values"], h["y_values"]
    ctrls = list(results["controllers"])
    fig, axs = plt.subplots(
        1, len(ctrls), figsize=(3.0 * len(ctrls) + 1.2, 3.6), squeeze=False, layout="constrained"
    )
    for ax_plot, c in zip(axs[0], ctrls, strict=True):
        err = np.full((len(ys), len(xs)), np.nan)
        ok = np.zeros((len(ys), len(xs)), bool)
        for r in results["controllers"][c]["runs"]:
            if r["exercise"] != h["exercise"]:
                continue
            cell = _heat_cell(r, h)
            if cell is None or cell[0] not in xs or cell[1] not in ys:
                continue
            i, j = ys.index(cell[1]), xs.index(cell[0])
            e = r.get("handle_error_max_m", math.nan)
            e = float(e) if isinstance(e, int | float) else math.nan
            err[i, j] = e * 100 if math.isfinite(e) else math.nan
            ok[i, j] = bool(r["pass"])
        shown = np.log10(np.clip(err, 1e-2, 1e3))
        im = ax_plot.imshow(shown, origin="lower", cmap="viridis", vmin=-1, vmax=2, aspect="auto")
        for i in range(len(ys)):
            for j in range(len(xs)):
                if not ok[i, j]:
                    ax_plot.text(j, i, "×", ha="center", va="center", color="w", fontsize=12)
        ax_plot.set_xticks(range(len(xs)), [f"{x:g}" for x in xs])
        ax_plot.set_yticks(range(len(ys)), [f"{y:g}" for y in ys])
        ax_plot.set_xlabel(f"{h['x']}")
        if ax_plot is axs[0][0]:
            ax_plot.set_ylabel(f"{h['y']}")
        ax_plot.set_title(c, fontsize=9)
    fig.colorbar(im, ax=list(axs[0]), label="log10 max handle error [cm]")
    fig.suptitle(f"{h['x']} × {h['y']} on {h['exercise']} (× = fails)", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _heat_cell(r: Mapping[str, Any], h: Mapping[str, Any]) -> tuple[float, float] | None:
    """The heat-map cell ``(x, y)`` a run belongs to (``None``: it is not on the map)."""
    x_nom = AXES[h["x"]].nominal
    y_nom = AXES[h["y"]].nominal
    if r["axis"] == "nominal":
        return x_nom, y_nom
    if r.get("axis2") == h["y"] and r["axis"] == h["x"]:
        return r["value"], r["value2"]
    if "axis2" in r:
        return None
    if r["axis"] == h["x"]:
        return r["value"], y_nom
    if r["axis"] == h["y"]:
        return x_nom, r["value"]
    return None


# --------------------------------------------------------------------------- targets
HARDENED = "rbf-ftsmc-pp-hardened"
BAND_TARGETS = (("lag_ms", 5.0), ("noise_mrad", 0.5))
"""Issue 12: the hardened law stays inside its band with 5 ms of lag and 0.5 mrad noise."""
CHATTER_NOISE_MRAD = 0.1
CHATTER_RATIO_MAX = 2.0
"""Issue 12: its chattering at 0.1 mrad is at most twice its noise-free value."""


def _runs_at(runs: Sequence[Mapping[str, Any]], axis: str, value: float) -> list[Mapping[str, Any]]:
    """The single-axis runs at ``axis = value`` (the nominal runs for the nominal value)."""
    nominal = AXES[axis].nominal if axis in AXES else None
    return [
        r
        for r in runs
        if "axis2" not in r
        and (
            (r["axis"] == axis and r["value"] == value)
            or (r["axis"] == "nominal" and value == nominal)
        )
    ]


def _mean_chattering(runs: Sequence[Mapping[str, Any]]) -> float | None:
    vals = [
        float(r["chattering_mean"]) for r in runs if isinstance(r.get("chattering_mean"), float)
    ]
    return float(np.mean(vals)) if vals and len(vals) == len(runs) else None


def chattering_frontier(results: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """Per law, the mean chattering [N·m/s] (over exercises, joint mean) at each swept
    encoder noise σ, and the ratio at :data:`CHATTER_NOISE_MRAD` to the noise-free value.

    ``implied_gain``: ``(c(σ) − c(0)) / (2/√π · σ / dt)`` [N·m/rad] — white noise of
    std σ through a static gain K gives ``E|Δτ| = 2Kσ/√π`` per period, whatever the
    law's noise-free smoothness; a law's noise-driven chattering is this gain times a
    floor set by σ and dt, and its *ratio* to the noise-free value is largest for the
    smoothest law."""
    grid = results["grid"].get("noise_mrad")
    if grid is None:
        return {}
    dt = float(results["dt"])
    out: dict[str, dict[str, Any]] = {}
    for c, entry in results["controllers"].items():
        by = {
            float(v): _mean_chattering(_runs_at(entry["runs"], "noise_mrad", v))
            for v in grid["values"]
        }
        c0, c1 = by.get(0.0), by.get(CHATTER_NOISE_MRAD)
        ratio = c1 / c0 if c0 and c1 is not None else None
        floor = 2.0 / math.sqrt(math.pi) * CHATTER_NOISE_MRAD * 1e-3 / dt
        gain = (c1 - c0) / floor if c0 is not None and c1 is not None else None
        out[c] = {"by_noise": by, "ratio": ratio, "implied_gain": gain}
    return out


def hardened_targets(results: Mapping[str, Any], law: str = HARDENED) -> dict[str, Any] | None:
    """Issue 12's targets for the hardened law, each judged from ``results`` alone
    (``None``: the law is not in the study). A target whose point was not swept is
    ``"met": None``. Baselines: every other law of the study but the ablation rows."""
    ctrls = results["controllers"]
    if law not in ctrls:
        return None
    runs = ctrls[law]["runs"]
    nonfinite = [r for r in runs if not r["finite"]]
    band: list[dict[str, Any]] = []
    for axis, value in BAND_TARGETS:
        at = _runs_at(runs, axis, value) if axis in results["grid"] else []
        entries = sum(int(r.get("band_violations", 0) or 0) for r in at) if at else None
        met = None if not at else all(r["finite"] and r.get("band_violations") == 0 for r in at)
        band.append(
            {"axis": axis, "value": value, "runs": len(at), "band_entries": entries, "met": met}
        )
    frontier = chattering_frontier(results)
    ratio = frontier.get(law, {}).get("ratio")
    meets = sorted(
        c for c, f in frontier.items() if f["ratio"] is not None and f["ratio"] <= CHATTER_RATIO_MAX
    )
    baselines = [c for c in ctrls if c != law and c not in ABLATIONS]
    below: dict[str, dict[str, list[str]]] = {}
    for key in ("margins", "margins_without_band"):
        below[key] = {}
        for a in results["grid"]:
            ax = _axis(results, a)
            mine = extent(ax, ctrls[law][key][a])
            wider = [b for b in baselines if extent(ax, ctrls[b][key][a]) > mine]
            if wider:
                below[key][a] = wider
    return {
        "law": law,
        "finite": {"runs": len(runs), "nonfinite": len(nonfinite), "met": not nonfinite},
        "band": band,
        "chattering": {
            "noise_mrad": CHATTER_NOISE_MRAD,
            "ratio_max": CHATTER_RATIO_MAX,
            "ratio": ratio,
            "met": None if ratio is None else ratio <= CHATTER_RATIO_MAX,
            "laws_meeting": meets,
        },
        "margins_below_a_baseline": below,
        "baselines": baselines,
    }


def chattering_figure(results: Mapping[str, Any], path: Path) -> Path | None:
    """The noise frontier: each law's mean chattering against the encoder noise σ (log
    scale), with the hardened law's target (twice its noise-free value) dashed."""
    import matplotlib.pyplot as plt

    from .plots import _COLOURS, _save

    frontier = chattering_frontier(results)
    if not frontier:
        return None
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for c, f in frontier.items():
        pts = sorted((v, y) for v, y in f["by_noise"].items() if y is not None)
        if pts:
            ax.plot(*zip(*pts, strict=True), "o-", label=c, color=_COLOURS.get(c), lw=1.2)
    c0 = frontier.get(HARDENED, {}).get("by_noise", {}).get(0.0)
    if c0:
        ax.axhline(CHATTER_RATIO_MAX * c0, color="k", ls="--", lw=0.9,
                   label=f"target: {CHATTER_RATIO_MAX:g}× {HARDENED} noise-free")  # fmt: skip
    ax.set_yscale("log")
    ax.set_xlabel("encoder noise σ [mrad]")
    ax.set_ylabel("chattering [N·m/s, joint mean]")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    return _save(fig, path, "Chattering against encoder noise (mean over exercises)")


def _targets_lines(results: Mapping[str, Any]) -> list[str]:
    """The report's section on the hardened law's targets (empty: the law is absent)."""
    t = hardened_targets(results)
    if t is None:
        return []
    yes = {True: "**met**", False: "**not met**", None: "not judged (the point was not swept)"}
    law = t["law"]
    fin = t["finite"]
    lines = [
        f"## {law} against its targets (issue 12)",
        "",
        f"- Finite at every sweep point: {yes[fin['met']]} "
        f"({fin['nonfinite']} of {fin['runs']} runs non-finite).",
    ]
    for b in t["band"]:
        unit = results["grid"].get(b["axis"], {}).get("unit", "")
        got = (
            ""
            if b["band_entries"] is None
            else f": {b['band_entries']} band entries over {b['runs']} runs"
        )
        lines.append(
            f"- Inside its band at {b['axis']} = {b['value']:g} {unit}: {yes[b['met']]}{got}."
        )
    ch = t["chattering"]
    fr = chattering_frontier(results)
    if ch["ratio"] is None:
        lines.append(f"- Chattering at {ch['noise_mrad']:g} mrad: {yes[None]}.")
    else:
        c0 = fr[law]["by_noise"][0.0]
        c1 = fr[law]["by_noise"][ch["noise_mrad"]]
        who = ", ".join(ch["laws_meeting"]) or "no law of this study"
        lines.append(
            f"- Chattering at {ch['noise_mrad']:g} mrad no more than {ch['ratio_max']:g}× the "
            f"noise-free value: {yes[ch['met']]} ({c1:.3g} against {c0:.3g} N·m/s, "
            f"{ch['ratio']:.3g}×); meeting it: {who}. The frontier, per law:"
        )
        lines += [
            "",
            "| law | noise-free [N·m/s] | at "
            f"{ch['noise_mrad']:g} mrad | ratio | implied noise gain [N·m/rad] |",
            "|---|---|---|---|---|",
        ]
        for c, f in fr.items():
            lines.append(
                f"| {c} | {_num(f['by_noise'].get(0.0))} | "
                f"{_num(f['by_noise'].get(ch['noise_mrad']))} | {_num(f['ratio'])} | "
                f"{_num(f['implied_gain'])} |"
            )
        lines += [
            "",
            "  Why: white encoder noise of σ through a gain K adds 2Kσ/(√π·dt) of torque "
            "variation per second whatever the law's noise-free smoothness, so the ratio is "
            "largest for the smoothest law; the absolute value at a given σ is the fair "
            "comparison (chattering_noise.png).",
        ]
    for key, what in (("margins", "all criteria"), ("margins_without_band", "without the band")):
        below = t["margins_below_a_baseline"][key]
        if not below:
            lines.append(f"- Margins not below any other law's ({what}): **met** on every axis.")
        else:
            where = "; ".join(f"{a} (wider: {', '.join(w)})" for a, w in below.items())
            lines.append(f"- Margins not below any other law's ({what}): **not met** on {where}.")
    return [*lines, ""]


# --------------------------------------------------------------------------- report
def _num(x: Any, scale: float = 1.0) -> str:
    """A recorded number (maybe ``"nan"``/``"inf"`` as JSON strings, or missing)."""
    try:
        return f"{float(x) * scale:.3g}"
    except (TypeError, ValueError):
        return "—"


def _fmt(m: float | list[float] | None) -> str:
    if m is None:
        return "fails at nominal"
    if isinstance(m, list):
        return f"[{m[0]:g}, {m[1]:g}]"
    return f"{m:g}"


def _nobody(results: Mapping[str, Any], axis: str, key: str) -> str | None:
    """Why no law can be named widest on ``axis`` (``None``: some law can)."""
    best = widest(results, axis, key)
    if not best:
        return "no law passes at the nominal point"
    if extent(_axis(results, axis), results["controllers"][best[0]][key][axis]) == 0.0:
        return "no law passes beyond the nominal value"
    return None


def _words(results: Mapping[str, Any], axis: str, key: str) -> str:
    why = _nobody(results, axis, key)
    if why is not None:
        return why
    best = widest(results, axis, key)
    n = len(results["controllers"])
    ax = _axis(results, axis)
    m = results["controllers"][best[0]][key][axis]
    reach = _fmt(m)
    edge = [min(ax.full), max(ax.full)] if ax.two_sided else None
    full = (
        (m == edge)
        if edge
        else (m is not None and m in (min(ax.full), max(ax.full)) and m != ax.nominal)
    )
    tail = " (the whole swept range)" if full else ""
    if len(best) == 1:
        return f"**{best[0]}** has the widest margin ({reach}{tail})"
    if len(best) == n:
        return f"a tie between all {n} laws ({reach}{tail})"
    return f"a tie between {', '.join(f'**{b}**' for b in best)} ({reach}{tail})"


def _reasons_at(runs: Sequence[Mapping[str, Any]], axis: Axis, value: float) -> list[str]:
    out = []
    for r in runs:
        if "axis2" in r:
            continue
        at = (
            axis.nominal
            if r["axis"] == "nominal"
            else (r["value"] if r["axis"] == axis.name else None)
        )
        if at == value and not r["pass"]:
            out.append(f"{r['exercise']}: {'; '.join(r['reasons'])}")
    return out


def render_report(results: Mapping[str, Any], figures: Sequence[str] = ()) -> str:
    """``report.md`` from ``results`` alone: every number and every word follows them."""
    axes = list(results["grid"])
    ctrls = list(results["controllers"])
    lines = [
        "# Robustness study: margins per law and axis",
        "",
        f"Robot {results['robot']}, dt = {results['dt'] * 1e3:g} ms, {results['integrator']}; "
        f"exercises {', '.join(results['exercises'])}, the first {results['duration_s']:g} s "
        f"of each; seeds {results['seeds']}; {results['runs_total']} runs"
        f"{' (quick grid)' if results['quick'] else ''}.",
        "",
        "## Margins",
        "",
        "The largest swept value such that it and every swept value between the nominal "
        "and it pass on every exercise; two-sided axes give [lo, hi]. Pass: finite, zero "
        "band violations, handle error < "
        f"{results['criteria']['handle_error_max_m'] * 100:g} cm, max |commanded τ| within "
        f"the device limits {results['criteria']['torque_limits_nm']} N·m.",
        "",
    ]
    for key, title in (("margins", "all criteria"), ("margins_without_band", "without the band")):
        lines += [f"### {title}", "", "| axis (nominal) | " + " | ".join(ctrls) + " | widest |"]
        lines.append("|---" * (len(ctrls) + 2) + "|")
        for a in axes:
            g = results["grid"][a]
            cells = [_fmt(results["controllers"][c][key][a]) for c in ctrls]
            why = _nobody(results, a, key)
            best = f"— ({why})" if why else ", ".join(widest(results, a, key))
            lines.append(
                f"| {a} ({g['nominal']:g} {g['unit']}) | " + " | ".join(cells) + f" | {best} |"
            )
        lines.append("")
    lines += [
        "## Nominal runs",
        "",
        "| law | exercise | pass | handle error max [cm] | peak τ [N·m] | chattering "
        "[N·m/s, joint mean] | band entries |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in ctrls:
        for r in results["controllers"][c]["runs"]:
            if r["axis"] == "nominal":
                lines.append(
                    f"| {c} | {r['exercise']} | {'yes' if r['pass'] else 'no'} | "
                    f"{_num(r.get('handle_error_max_m'), 100)} | {_num(r.get('peak_torque_nm'))} | "
                    f"{_num(r.get('chattering_mean'))} | {r.get('band_violations', '—')} |"
                )
    lines += ["", "## Per axis, which law has the widest margin", ""]
    for a in axes:
        lines.append(
            f"- **{a}** ({results['grid'][a]['label']}): {_words(results, a, 'margins')}"
            f"; without the band criterion, {_words(results, a, 'margins_without_band')}."
        )
    lines += ["", *_targets_lines(results)]
    lines += ["## Failure reasons at the first failing point", ""]
    for c in ctrls:
        entry = results["controllers"][c]
        lines.append(f"### {c}")
        lines.append("")
        if axes and None in (entry["margins"][a] for a in axes):
            ax = _axis(results, axes[0])
            lines.append(
                "- fails at nominal: " + " / ".join(_reasons_at(entry["runs"], ax, ax.nominal))
            )
        for a in axes:
            ax = _axis(results, a)
            if entry["margins"][a] is None:
                continue
            for side, v in entry["first_failure"][a].items():
                where = f"{'below' if side == 'lo' else 'above'} nominal, {a} = {v:g} {ax.unit}"
                lines.append(f"- {a}, {where}: " + " / ".join(_reasons_at(entry["runs"], ax, v)))
        lines.append("")
    lines += [
        "## Choices declared",
        "",
        f"- Band: {results['criteria']['band']}; laws that do not enforce a band may fail "
        "on it at the nominal point, so the second table drops that criterion.",
        "- Commanded torque: the law's command; the plant saturates at the same limits. "
        "Command saturation belongs to the law: "
        + "; ".join(
            f"{c} {v or 'does not saturate its command'}"
            for c, v in results["criteria"].get("command_saturation", {}).items()
        )
        + ".",
        "- Gains: each law's documented defaults (`control.gains`), no tuning; "
        "rbf-ftsmc-pp's RBF pre-trained offline on the robot-only model.",
        "- Contiguity: a point beyond the first failure does not count, even if it passes.",
        "- Widest: largest |margin − nominal| (one-sided) or hi − lo (two-sided); equal "
        "extents are ties. A run that raised counts as failed, its exception as the reason.",
    ]
    for h in results.get("heatmaps", []):
        lines.append(f"- Heat map {h['x']} × {h['y']} on {h['exercise']} only ({h['file']}).")
    if figures:
        lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- CLI
def _split(s: str | None) -> list[str] | None:
    return [x for x in s.split(",") if x] if s else None


def _cmd(args: argparse.Namespace) -> int:
    try:
        results = study(
            Path(args.out),
            quick=args.quick,
            controllers=(_split(args.controllers) or list(CONTROLLERS))
            + (list(ABLATIONS) if args.ablation else []),
            axes=_split(args.axes),
            duration=args.duration,
            progress=not args.quiet,
            pmap_options=executor_options(args),
        )
    except ValueError as exc:
        raise SystemExit(f"exorehab: {exc}") from None
    if args.json:
        summary = {c: r["margins"] for c, r in results["controllers"].items()}
        print(json.dumps({"controllers": summary}))
    else:
        print(
            f"wrote {args.out}/results.json, report.md and figures ({results['runs_total']} runs)"
        )
    return 0


def register(study_sub: Any) -> None:
    """Add ``robustness`` to ``exorehab study``'s sub-subcommands (``study_sub`` is the
    ``add_subparsers()`` object of the ``study`` parser)."""
    p = study_sub.add_parser("robustness", help="each law's margin on every uncertainty axis")
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--quick", action="store_true", help="small grids, 2 s of the Cartesian square")
    p.add_argument(
        "--controllers",
        help=f"comma-separated laws (default {','.join(CONTROLLERS)}; any 7-DoF law)",
    )
    p.add_argument(
        "--ablation",
        action="store_true",
        help=f"add the hardened law's ablation rows ({', '.join(ABLATIONS)})",
    )
    p.add_argument("--axes", help=f"comma-separated subset of {','.join(AXES)}")
    p.add_argument("--duration", type=float, default=None, help="[s] of each exercise")
    add_executor_arguments(p)
    p.add_argument("--json", action="store_true", help="print the margins as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd)
