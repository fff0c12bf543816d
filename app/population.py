"""``exorehab study population``: the same exercises, many virtual patients.

N virtual patients are sampled (seeded ``numpy.random.default_rng``) and each runs
the same exercises (:data:`EXERCISES`: the 16 s Cartesian square and the 10 s elbow
flexion; the first :data:`QUICK_S` seconds of each with ``--quick``) with each
controller (:data:`CONTROLLERS`, default gains), through :func:`app.studies.run_controller`
on the ETS-MARSE with the seed-7dof plant (ode3, realistic sensors, friction; the
patient unknown to every controller; ``rbf-ftsmc-pp``'s RBF pre-trained offline on
the robot-only model, as in seed-7dof). The runs are mapped with
:func:`app.parallel.pmap`, so they spread over all cores or a Dask cluster, and the
results do not depend on which.

**The population** (every choice here is ours where no source is named):

- sex: female or male, probability 1/2 each.
- height: normal, by sex, truncated to its 5th–95th percentile (drawn by inverting the
  CDF at ``u ~ U(0.05, 0.95)``). Means: women 161.3 cm, men 175.3 cm, adults aged 20
  and over (Fryar CD, Carroll MD, Gu Q, Afful J, Ogden CL. *Anthropometric reference
  data for children and adults: United States, 2015–2018*. NCHS, Vital Health Stat
  3(46), 2021; Tables 9 and 11). Men's SD 7.36 cm, from the same table's 95th
  percentile, 187.4 cm: (187.4 − 175.3) / 1.645. Women's SD: the men's coefficient
  of variation (4.2 %), 6.77 cm (cross-check: the 2003–2006 report, McDowell et al.
  2008, Table 10, women 20+ 50th/95th 63.8/68.2 in, gives 6.79 cm).
- mass: by sex, piecewise-linear between the published percentiles 5, 10, 15, 25,
  50, 75, 85, 90, 95 of adults aged 60–69 (the age of most stroke survivors in
  rehabilitation), drawn by inverting that CDF at ``u ~ U(0.05, 0.95)`` (so truncated
  to the 5th–95th percentile), independently of height (the report gives marginals
  only; a very short, very heavy patient is possible). Fryar et al. 2021, Table 3
  (women, pregnant excluded) and Table 5 (men), all race and Hispanic-origin groups:
  :data:`MASS_KG`.
- MAS (Modified Ashworth Scale, 1+ counted as 2, as ``PatientProfile`` does):
  P(0, 1, 2, 3, 4) = :data:`MAS_P` = (0.30, 0.25, 0.25, 0.15, 0.05) — our assumption
  for a post-stroke rehabilitation caseload (about a third without spasticity,
  severe spasticity rare).
- tremor: amplitude ``U(0, 3)`` N·m (:data:`TREMOR_MAX_NM`; ``plant.human`` shares it
  over the elbow, forearm and wrist), frequency ``U(4, 8)`` Hz (plant.md's 4–8 Hz).

All sampled values lie inside ``PatientProfile``'s accepted ranges (height
1.0–2.3 m, mass 25–250 kg): the only truncation is the 5th–95th percentile one above.

**Per run** (one patient, exercise, controller): mean IAE over the 7 joints
[rad·s], the handle's maximum Cartesian error [m], the peak |τ| over joints [N·m],
the largest per-joint chattering [N·m/s], band violations, finite, and ``faulted``:
the run raised (the error is kept) or its state or torque went non-finite.

Outputs in ``--out``: ``results.json`` (patients, runs, per-controller quartiles,
fault counts, the worst patients; nothing of wall-clock time, so a seeded study's
file is byte-identical on any executor), ``timing.json`` (wall time, executor),
``population_iae.png``, ``population_handle_error.png``,
``population_peak_torque.png`` (violins per controller, one panel per exercise),
``population_faults.png`` and ``report.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from plant import PatientProfile

from .parallel import RunBar, add_executor_arguments, executor_options, pmap
from .studies import SEVEN_DOF_LAWS

__all__ = [
    "CONTROLLERS",
    "EXERCISES",
    "HEIGHT_CM",
    "MASS_KG",
    "MAS_P",
    "PopulationRun",
    "VirtualPatient",
    "population",
    "register",
    "run_one",
    "sample_patients",
]

SEXES = ("female", "male")
HEIGHT_CM: dict[str, tuple[float, float]] = {"female": (161.3, 6.77), "male": (175.3, 7.36)}
"""Sex → (mean, SD) of adult height [cm] (see the module docstring)."""
MASS_PERCENTILES = (5.0, 10.0, 15.0, 25.0, 50.0, 75.0, 85.0, 90.0, 95.0)
MASS_KG: dict[str, tuple[float, ...]] = {
    "female": (50.8, 56.5, 59.3, 64.3, 75.1, 89.3, 98.1, 103.7, 112.7),
    "male": (62.3, 67.6, 70.8, 76.5, 89.5, 102.9, 109.7, 116.7, 128.1),
}
"""Sex → body mass [kg] at :data:`MASS_PERCENTILES`, adults 60–69 (Fryar et al. 2021,
Tables 3 and 5)."""
PERCENTILE_RANGE = (0.05, 0.95)
MAS_P = (0.30, 0.25, 0.25, 0.15, 0.05)
TREMOR_MAX_NM = 3.0
TREMOR_HZ = (4.0, 8.0)

CONTROLLERS = SEVEN_DOF_LAWS
EXERCISES = ("cartesian-square", "elbow-flexion")
QUICK_S = 2.0
"""[s] simulated per exercise with ``--quick`` (the start of each exercise)."""
METRICS = {
    "iae_mean": ("mean IAE over joints", "rad·s"),
    "handle_error_max_m": ("handle error, max", "m"),
    "peak_torque_nm": ("peak torque, max over joints", "N·m"),
    "chattering_max": ("chattering, worst joint", "N·m/s"),
}
PLOTTED = {"iae_mean": "iae", "handle_error_max_m": "handle_error", "peak_torque_nm": "peak_torque"}


@dataclass(frozen=True)
class VirtualPatient:
    """One sampled patient: an id, a sex and the plant's :class:`PatientProfile`."""

    id: str
    sex: str
    profile: PatientProfile

    def attributes(self) -> dict[str, Any]:
        p = self.profile
        return {
            "id": self.id,
            "sex": self.sex,
            "height_m": p.height_m,
            "mass_kg": p.mass_kg,
            "mas_level": p.mas_level,
            "tremor_amplitude_nm": p.tremor_amplitude_nm,
            "tremor_hz": p.tremor_hz,
        }


def sample_patients(n: int, seed: int = 0) -> list[VirtualPatient]:
    """``n`` patients from the distributions of the module docstring (seeded)."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"the number of patients must be an integer >= 1, not {n!r}")
    rng = np.random.default_rng(seed)
    lo, hi = PERCENTILE_RANGE
    out = []
    for i in range(n):
        sex = SEXES[int(rng.integers(2))]
        mean, sd = HEIGHT_CM[sex]
        height_cm = statistics.NormalDist(mean, sd).inv_cdf(float(rng.uniform(lo, hi)))
        mass = float(np.interp(100.0 * rng.uniform(lo, hi), MASS_PERCENTILES, MASS_KG[sex]))
        mas = int(rng.choice(len(MAS_P), p=MAS_P))
        tremor = float(rng.uniform(0.0, TREMOR_MAX_NM))
        hz = float(rng.uniform(*TREMOR_HZ))
        profile = PatientProfile(
            height_m=round(height_cm / 100.0, 4),
            mass_kg=round(mass, 2),
            mas_level=mas,
            tremor_amplitude_nm=round(tremor, 3),
            tremor_hz=round(hz, 2),
        )
        out.append(VirtualPatient(f"P{i + 1:03d}", sex, profile))
    return out


@dataclass(frozen=True)
class PopulationRun:
    """One task of the study: a patient, an exercise, a controller, a duration [s]."""

    patient: VirtualPatient
    controller: str
    exercise: str
    duration: float  # [s]


def _num(x: Any) -> float | None:
    v = float(x)
    return v if math.isfinite(v) else None


def run_one(task: PopulationRun) -> dict[str, Any]:
    """Run ``task`` (in whichever process :func:`pmap` chose) and measure it."""
    from .studies import run_controller, seven_dof_scenario

    scn = seven_dof_scenario(
        "population",
        task.controller,
        task.exercise,
        task.duration,
        f"virtual patient {task.patient.id}",
        patient=task.patient.profile,
    )
    head = {"patient": task.patient.id, "controller": task.controller, "exercise": task.exercise}
    try:
        m = run_controller(scn, task.controller).metrics
    except Exception as exc:  # a patient the run could not get through: a fault, kept
        return head | {
            "iae_mean": None,
            "handle_error_max_m": None,
            "peak_torque_nm": None,
            "chattering_max": None,
            "band_violations": None,
            "saturated_fraction": None,
            "finite": False,
            "faulted": True,
            "error": f"{type(exc).__name__}: {exc}",
        }
    finite = bool(m["finite"])
    return head | {
        "iae_mean": _num(np.mean(m["iae"])),
        "handle_error_max_m": _num(m["cartesian_error_max_m"]),
        "peak_torque_nm": _num(np.max(np.asarray(m["max_abs_torque"], float))),
        "chattering_max": _num(np.max(np.asarray(m["chattering"], float))),
        "band_violations": int(m["band_violations"]),
        "saturated_fraction": _num(m["saturated_fraction"]),
        "finite": finite,
        "faulted": not finite,
        "error": None if finite else "non-finite state or torque",
    }


def _quartiles(values: Sequence[float]) -> dict[str, float | int | None]:
    if not values:
        return {"n": 0, "min": None, "q1": None, "median": None, "q3": None, "max": None}
    q1, med, q3 = np.percentile(values, [25, 50, 75])
    return {
        "n": len(values),
        "min": float(min(values)),
        "q1": float(q1),
        "median": float(med),
        "q3": float(q3),
        "max": float(max(values)),
    }


def summarise(
    runs: Sequence[dict[str, Any]], controllers: Sequence[str], exercises: Sequence[str]
) -> dict[str, Any]:
    """Per controller and exercise: quartiles of :data:`METRICS` over the patients
    whose run did not fault; faults per controller; the 3 worst patients per
    controller by their largest handle error over the exercises (faulted first)."""
    summary: dict[str, Any] = {}
    worst: dict[str, Any] = {}
    for c in controllers:
        mine = [r for r in runs if r["controller"] == c]
        summary[c] = {
            "faults": sum(r["faulted"] for r in mine),
            "runs": len(mine),
            "band_violations": sum(r["band_violations"] or 0 for r in mine),
            "exercises": {
                e: {
                    k: _quartiles(
                        [
                            r[k]
                            for r in mine
                            if r["exercise"] == e and not r["faulted"] and r[k] is not None
                        ]
                    )
                    for k in METRICS
                }
                for e in exercises
            },
        }
        per_patient: dict[str, dict[str, Any]] = {}
        for r in mine:
            w = per_patient.setdefault(
                r["patient"], {"patient": r["patient"], "handle_error_max_m": 0.0, "faulted": False}
            )
            w["faulted"] = w["faulted"] or r["faulted"]
            if r["handle_error_max_m"] is not None:
                w["handle_error_max_m"] = max(w["handle_error_max_m"], r["handle_error_max_m"])
        ranked = sorted(
            per_patient.values(),
            key=lambda w: (not w["faulted"], -w["handle_error_max_m"], w["patient"]),
        )
        worst[c] = ranked[:3]
    return {"summary": summary, "worst": worst}


def population(
    n: int,
    out: Path,
    *,
    quick: bool = False,
    seed: int = 0,
    controllers: Sequence[str] = CONTROLLERS,
    exercises: Sequence[str] = EXERCISES,
    duration: float | None = None,
    workers: int | None = None,
    executor: str = "local",
    address: str | None = None,
    progress: bool = True,
    figures: bool = True,
) -> dict[str, Any]:
    """Sample ``n`` patients, run every (patient, exercise, controller), write the
    outputs of the module docstring to ``out``; returns ``results.json``'s content.

    ``duration`` [s] overrides every exercise's length (default: the exercise's own,
    or :data:`QUICK_S` with ``quick``).
    """
    from control.controllers import CONTROLLER_NAMES
    from control.trajectories import EXERCISES as LIBRARY

    bad = [c for c in controllers if c not in CONTROLLER_NAMES]
    if bad or not controllers:
        raise ValueError(f"unknown controller(s) {bad}; choose from {', '.join(CONTROLLER_NAMES)}")
    bad = [e for e in exercises if e not in LIBRARY or LIBRARY[e].dof != 7]
    if bad or not exercises:
        raise ValueError(f"unknown or non-7-DoF exercise(s) {bad}")
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be > 0 s, not {duration!r}")
    patients = sample_patients(n, seed)
    durations = {
        e: duration if duration is not None else (QUICK_S if quick else LIBRARY[e].default_duration)
        for e in exercises
    }
    tasks = [
        PopulationRun(p, c, e, durations[e])
        for p in patients
        for e in exercises
        for c in controllers
    ]
    bar = RunBar(len(tasks), progress)
    t0 = time.perf_counter()
    try:
        runs = pmap(
            run_one, tasks, workers=workers, executor=executor, address=address, progress=bar
        )
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    results: dict[str, Any] = {
        "study": "population",
        "seed": seed,
        "patients_n": n,
        "quick": quick,
        "robot": "ets-marse",
        "controllers": list(controllers),
        "exercises": list(exercises),
        "duration_s": durations,
        "sampling": {
            "sex": "female or male, 1/2 each",
            "height_cm_mean_sd": HEIGHT_CM,
            "mass_percentiles": list(MASS_PERCENTILES),
            "mass_kg_at_percentiles": MASS_KG,
            "percentile_range": list(PERCENTILE_RANGE),
            "mas_p": list(MAS_P),
            "tremor_amplitude_nm": [0.0, TREMOR_MAX_NM],
            "tremor_hz": list(TREMOR_HZ),
            "source": "Fryar et al. 2021, NCHS Vital Health Stat 3(46), Tables 3, 5, 9, 11",
        },
        "patients": [p.attributes() for p in patients],
        "runs": runs,
        **summarise(runs, controllers, exercises),
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))
    timing = {
        "wall_s": round(wall, 3),
        "runs": len(tasks),
        "runs_per_min": round(60.0 * len(tasks) / wall, 2),
        "executor": executor,
        "workers": workers,
        "address": address,
    }
    (out / "timing.json").write_text(json.dumps(timing, indent=1))
    figs = write_figures(results, out) if figures else []
    write_report(results, timing, figs, out)
    return results


def write_figures(results: dict[str, Any], out: Path) -> list[Path]:
    """Violins per controller of IAE, handle error and peak torque (one panel per
    exercise), and the fault count per controller."""
    import matplotlib.pyplot as plt

    from .plots import _COLOURS, _save

    controllers, exercises = results["controllers"], results["exercises"]
    runs = [r for r in results["runs"] if not r["faulted"]]
    paths = []
    for key, stem in PLOTTED.items():
        label, unit = METRICS[key]
        fig, axes = plt.subplots(1, len(exercises), figsize=(5.2 * len(exercises), 4.0))
        for ax, e in zip(np.atleast_1d(axes), exercises, strict=True):
            data = [
                [r[key] for r in runs if r["controller"] == c and r["exercise"] == e]
                for c in controllers
            ]
            pos = [i for i, d in enumerate(data) if d]
            if pos:
                parts = ax.violinplot(
                    [data[i] for i in pos], positions=pos, showmedians=True, widths=0.8
                )
                for body, i in zip(parts["bodies"], pos, strict=True):
                    body.set_facecolor(_COLOURS.get(controllers[i], "#444444"))
                    body.set_alpha(0.55)
            ax.set_xticks(range(len(controllers)), controllers, rotation=25, ha="right")
            ax.set_title(f"{e} ({results['duration_s'][e]:g} s)", fontsize=9)
            ax.set_ylabel(f"{label} [{unit}]")
            ax.grid(alpha=0.3)
        paths.append(
            _save(
                fig,
                out / f"population_{stem}.png",
                f"{label}: {results['patients_n']} virtual patients",
            )
        )
    fig, ax = plt.subplots(figsize=(6.0, 3.2))
    counts = [results["summary"][c]["faults"] for c in controllers]
    ax.bar(controllers, counts, color=[_COLOURS.get(c, "#444444") for c in controllers])
    ax.set_ylabel("faulted runs")
    ax.tick_params(axis="x", rotation=25)
    paths.append(_save(fig, out / "population_faults.png", "Faulted runs per controller"))
    return paths


def _fmt(x: float | None, digits: int = 4) -> str:
    return "—" if x is None else f"{x:.{digits}g}"


def write_report(
    results: dict[str, Any], timing: dict[str, Any], figures: Sequence[Path], out: Path
) -> Path:
    """``report.md``, generated from ``results.json`` (every number computed)."""
    patients = {p["id"]: p for p in results["patients"]}
    sexes = [p["sex"] for p in results["patients"]]
    heights = [p["height_m"] for p in results["patients"]]
    masses = [p["mass_kg"] for p in results["patients"]]
    mas = [p["mas_level"] for p in results["patients"]]
    tremor = [p["tremor_amplitude_nm"] for p in results["patients"]]
    hz = [p["tremor_hz"] for p in results["patients"]]
    lines = [
        f"# Patient-population study: {results['patients_n']} virtual patients",
        "",
        f"Seed {results['seed']}; exercises "
        + ", ".join(f"{e} ({d:g} s)" for e, d in results["duration_s"].items())
        + f"; controllers {', '.join(results['controllers'])} (default gains) on the "
        "ETS-MARSE (seed-7dof plant: ode3, realistic sensors, friction; the patient is "
        "unknown to every controller). "
        f"{len(results['runs'])} runs in {timing['wall_s']:g} s "
        f"({timing['runs_per_min']:g} runs/min, executor {timing['executor']}, "
        f"workers {timing['workers'] or 'all'}).",
        "",
        "## The population",
        "",
        f"- {sexes.count('female')} women, {sexes.count('male')} men; height median "
        f"{statistics.median(heights):.3f} m (range {min(heights):.3f}–{max(heights):.3f}); "
        f"mass median {statistics.median(masses):.1f} kg "
        f"(range {min(masses):.1f}–{max(masses):.1f}); MAS 0/1/2/3/4: "
        + "/".join(str(mas.count(k)) for k in range(5))
        + f"; tremor median {statistics.median(tremor):.2f} N·m (range "
        f"{min(tremor):.2f}–{max(tremor):.2f}) at {min(hz):.1f}–{max(hz):.1f} Hz.",
        "- Height: normal by sex (women 161.3 ± 6.77 cm, men 175.3 ± 7.36 cm), mass: the "
        "published percentiles of adults aged 60–69 by sex, both truncated to their "
        "5th–95th percentile (Fryar et al. 2021, NCHS Vital Health Stat 3(46)); "
        f"MAS P(0..4) = {tuple(results['sampling']['mas_p'])} (our assumption); tremor "
        "amplitude U(0, 3) N·m at U(4, 8) Hz; height and mass drawn independently.",
        "",
        "## Distributions (median [q1, q3] over the patients; faulted runs excluded)",
        "",
    ]
    for e in results["exercises"]:
        lines += [
            f"### {e}",
            "",
            "| controller | " + " | ".join(f"{v[0]} [{v[1]}]" for v in METRICS.values()) + " |",
            "|---|" + "---|" * len(METRICS),
        ]
        for c in results["controllers"]:
            cells = []
            for k in METRICS:
                q = results["summary"][c]["exercises"][e][k]
                cells.append(f"{_fmt(q['median'])} [{_fmt(q['q1'])}, {_fmt(q['q3'])}]")
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
        lines.append("")
    lines += [
        "## Faults",
        "",
        "A run faults when it raised or its state or torque went non-finite.",
        "",
        "| controller | faulted runs | runs | band violations (entries, all joints) |",
        "|---|---|---|---|",
    ]
    for c in results["controllers"]:
        s = results["summary"][c]
        lines.append(f"| {c} | {s['faults']} | {s['runs']} | {s['band_violations']} |")
    errors = [r for r in results["runs"] if r["faulted"]]
    for r in errors[:10]:
        lines.append(f"\n- {r['patient']} {r['exercise']} {r['controller']}: {r['error']}")
    lines += [
        "",
        "## The worst patients per controller (largest handle error over the exercises)",
        "",
        "| controller | patient | handle error max [m] | sex | height [m] | mass [kg] | MAS "
        "| tremor [N·m] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in results["controllers"]:
        for w in results["worst"][c]:
            p = patients[w["patient"]]
            err = "faulted" if w["faulted"] else f"{w['handle_error_max_m']:.4g}"
            lines.append(
                f"| {c} | {p['id']} | {err} | {p['sex']} | {p['height_m']:.3f} | "
                f"{p['mass_kg']:.1f} | {p['mas_level']} | {p['tremor_amplitude_nm']:.2f} |"
            )
    lines += ["", "## Figures", ""]
    lines += [f"![{f.stem}]({f.name})" for f in figures]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _cmd_population(args: argparse.Namespace) -> int:
    opts = executor_options(args)
    if args.patients < 1:
        raise SystemExit(f"exorehab: --patients must be >= 1, not {args.patients}")
    results = population(
        args.patients,
        Path(args.out),
        quick=args.quick,
        seed=args.seed,
        progress=not args.quiet,
        **opts,
    )
    if args.json:
        print(json.dumps({k: results[k] for k in ("summary", "worst")}))
    else:
        print(f"wrote {args.out}/results.json, report.md and population_*.png")
        for c, s in results["summary"].items():
            print(f"  {c:16s} faults {s['faults']}/{s['runs']}")
    return 0


def register(study: Any) -> None:
    """Add ``population`` to ``exorehab study``'s sub-subcommands (``study`` is the
    ``add_subparsers()`` object of the ``study`` parser)."""
    p = study.add_parser(
        "population", help="N virtual patients × the same exercises × each controller"
    )
    p.add_argument("--patients", type=int, default=50, help="virtual patients (default 50)")
    p.add_argument("--quick", action="store_true", help=f"the first {QUICK_S:g} s of each exercise")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output directory")
    add_executor_arguments(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_cmd_population)
