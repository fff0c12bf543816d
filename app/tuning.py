"""Fair tuning of every law with one real optimiser: ``exorehab compare --tune``.

One procedure, applied identically to every controller of a scenario:

- **Optimiser:** Optuna's TPE sampler (seeded, multivariate), with its constrained
  variant (``Trial.set_constraint``, Optuna ≥ 5), because the admissibility rules below are
  constraints, not penalties folded into the objective. TPE suits a small budget of
  expensive, noise-free runs over a few continuous log-scaled parameters; a grid of
  the same budget (40 points) covers a 2-D space at ~6 values per axis, and its best
  point fell on the grid's edge for ``pd-gravity`` (issue 12). The grid is not kept:
  nothing it answers is not answered better by the same number of TPE trials, and the
  trials table in ``results.json`` is there for anyone who wants the landscape.
- **Budget:** the same number of trials for every law (``--trials``, default 40). The
  first trial is each law's documented defaults (enqueued), so a tuned law is never
  worse than its defaults when those are admissible.
- **Search space** (:data:`SEARCH_SPACE`): two gain groups per law (``TUNE_GROUPS``),
  each multiplied by one factor drawn log-uniformly from ``[1/4, 4]``: the defaults
  sit at the geometric centre of every axis, two octaves from either edge.
- **Objective:** total IAE over joints [rad·s] (the Table 3 metric), minimised.
- **Constraints** (the same for all): the scaled gains inside every gain's declared
  valid range (``control.gains``; e.g. the 7-DoF ``K`` of J7, 600 1/s, leaves its
  ≤ 2/dt range above a factor 3.3: such a trial is inadmissible, not run, and recorded
  with the reason); finite; ``max |τ| ≤ torque ceiling`` on every joint (the
  scenario's ``tune_torque_max``, the device limits when unset); chattering index ≤
  ``tune_chatter_max`` on every joint [N·m/s].
- **Chosen:** the admissible trial with the least objective (the defaults, flagged,
  when no trial is admissible).

Each law's tuning is independent of the others', so the laws are tuned in parallel
(:func:`app.parallel.pmap`); the trials of one law are sequential (TPE learns from them).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from control.base import InvalidGain
from control.gains import GainConfig, default_gains, with_overrides
from plant import load_robot

from .parallel import pmap

__all__ = ["DEFAULT_TRIALS", "SCALE_RANGE", "SEARCH_SPACE", "TUNE_GROUPS", "tune", "tune_all"]

# two gain groups per law, each scaled by one factor
TUNE_GROUPS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "rbf-ftsmc-pp": (("k", "lam"), ("beta1", "beta2", "beta3")),
    "rbf-ftsmc-pp-hardened": (("k", "lam"), ("beta1", "beta2", "beta3")),
    "ftsmc-pp": (("k", "lam"), ("beta1", "beta2", "beta3")),
    "ftsmc": (("k", "lam"), ("beta1", "beta2", "beta3")),
    "nftsmc": (("lam1", "lam2"), ("k1", "k2", "k3")),
    "fxtsmc": (("lam1", "lam2", "lam3"), ("k1", "k2", "k3")),
    "pd-gravity": (("kp",), ("kd",)),
    "computed-torque": (("kp",), ("kd",)),
    # the PD pair scaled together, the observer's bandwidth apart
    "computed-torque-dob": (("kp", "kd"), ("dob_c",)),
}
SCALE_RANGE = (0.25, 4.0)
"""The factor on each gain group's defaults, log-uniform (the defaults at its centre)."""
SEARCH_SPACE = {
    name: {"scale_a": list(a), "scale_b": list(b), "range": list(SCALE_RANGE), "log": True}
    for name, (a, b) in TUNE_GROUPS.items()
}
DEFAULT_TRIALS = 40
CONSTRAINTS = ("gains_in_range", "finite", "torque", "chattering")
"""The constraint keys every trial sets (≤ 0: satisfied, Optuna's convention)."""
SAMPLER = "optuna.samplers.TPESampler(multivariate=True), constrained (Trial.set_constraint)"


@dataclass(frozen=True)
class _Job:
    scenario: Any  # app.studies.Scenario (picklable: a frozen dataclass)
    name: str
    trials: int
    seed: int
    bar_position: int | None  # a progress bar on stderr at this line; None: no bar


def _scaled(base: GainConfig, name: str, fa: float, fb: float) -> GainConfig:
    group_a, group_b = TUNE_GROUPS[name]
    over = {k: np.asarray(getattr(base, k)) * fa for k in group_a}
    over |= {k: np.asarray(getattr(base, k)) * fb for k in group_b}
    return with_overrides(base, **over)


def tune(
    scn: Any,
    name: str,
    trials: int = DEFAULT_TRIALS,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[GainConfig, dict[str, Any]]:
    """Tune controller ``name`` on scenario ``scn`` (an ``app.studies.Scenario``).

    Returns the chosen gains and the record kept in ``results.json["tuning"][name]``:
    ``{"sampler", "n_trials", "seed", "search_space", "objective", "constraints",
    "best": {"scale_a", "scale_b", "iae_total", "trial"} | None, "admissible",
    "trials": [{"trial", "scale_a", "scale_b", "iae_total", "admissible",
    "max_abs_torque", "chattering", "finite"}, ...]}``.
    """
    import optuna

    from .studies import _json_value, run_controller

    if name not in TUNE_GROUPS:
        raise ValueError(f"no tuning groups for controller {name!r}")
    if trials < 1:
        raise ValueError(f"trials must be >= 1, not {trials}")
    robot = load_robot(scn.robot)
    base = default_gains(name, robot.n)
    tau_max = np.asarray(scn.tune_torque_max if scn.tune_torque_max else robot.effort, float)
    records: list[dict[str, Any]] = []

    def objective(trial: optuna.Trial) -> float:
        fa = trial.suggest_float("scale_a", *SCALE_RANGE, log=True)
        fb = trial.suggest_float("scale_b", *SCALE_RANGE, log=True)
        try:
            gains = _scaled(base, name, fa, fb)
        except InvalidGain as exc:  # outside a gain's valid range: inadmissible, not run
            for key in CONSTRAINTS:
                trial.set_constraint(key, 1.0)
            records.append(
                {"trial": trial.number, "scale_a": fa, "scale_b": fb, "iae_total": math.inf,
                 "admissible": False, "finite": False, "max_abs_torque": None,
                 "chattering": None, "invalid": str(exc)}
            )  # fmt: skip
            if progress:
                progress(len(records), trials)
            return 1e12
        m = run_controller(scn, name, gains).metrics
        peak = np.asarray(m["max_abs_torque"], float)
        chat = np.asarray(m["chattering"], float)
        finite = bool(m["finite"]) and bool(np.isfinite(peak).all() and np.isfinite(chat).all())
        # constraint values: <= 0 means satisfied (Optuna's convention)
        cons = [
            0.0,  # the gains are in range (checked above)
            0.0 if finite else 1.0,
            float(np.max(peak / tau_max) - 1.0) if finite else 1.0,
            float(np.max(chat) / scn.tune_chatter_max - 1.0) if finite else 1.0,
        ]
        for key, value in zip(CONSTRAINTS, cons, strict=True):
            trial.set_constraint(key, value)
        total = float(np.sum(m["iae"])) if finite else math.inf
        records.append(
            {
                "trial": trial.number,
                "scale_a": fa,
                "scale_b": fb,
                "iae_total": total,
                "admissible": all(c <= 0.0 for c in cons),
                "finite": finite,
                "max_abs_torque": _json_value(m["max_abs_torque"]),
                "chattering": _json_value(m["chattering"]),
            }
        )
        if progress:
            progress(len(records), trials)
        # TPE needs a finite value; a diverged run is also infeasible by its constraint
        return total if finite else 1e12

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True)
    study = optuna.create_study(direction="minimize", sampler=sampler)
    study.enqueue_trial({"scale_a": 1.0, "scale_b": 1.0})  # the defaults, first
    study.optimize(objective, n_trials=trials)
    ok = [t for t in records if t["admissible"]]
    best = min(ok, key=lambda t: (t["iae_total"], t["trial"])) if ok else None
    chosen = _scaled(base, name, best["scale_a"], best["scale_b"]) if best else base
    info = {
        "sampler": SAMPLER,
        "n_trials": trials,
        "seed": seed,
        "search_space": SEARCH_SPACE[name],
        "objective": "total IAE over joints [rad·s], minimised",
        "constraints": {
            "gains_in_range": True,
            "finite": True,
            "torque_ceiling_nm": tau_max.tolist(),
            "chattering_ceiling": scn.tune_chatter_max,
        },
        "admissible": len(ok),
        "best": (
            {k: best[k] for k in ("trial", "scale_a", "scale_b", "iae_total")} if best else None
        ),
        "trials": [{k: _json_value(v) for k, v in t.items()} for t in records],
    }
    return chosen, info


def _tune_job(job: _Job) -> tuple[GainConfig, dict[str, Any]]:
    if job.bar_position is None:
        return tune(job.scenario, job.name, job.trials, job.seed)
    import sys

    from tqdm import tqdm

    # one bar per law, drawn by the process tuning it (they share the terminal's stderr)
    with tqdm(
        total=job.trials,
        desc=f"tune {job.name}",
        unit="trial",
        file=sys.stderr,
        position=job.bar_position,
        leave=True,
        mininterval=0.5,
    ) as bar:
        return tune(
            job.scenario,
            job.name,
            job.trials,
            job.seed,
            progress=lambda done, _total: bar.update(done - bar.n),
        )


def tune_all(
    scn: Any,
    names: Sequence[str],
    trials: int = DEFAULT_TRIALS,
    seed: int = 0,
    workers: int | None = None,
    progress: bool = False,
) -> dict[str, tuple[GainConfig, dict[str, Any]]]:
    """:func:`tune` for each law of ``names`` (in parallel; the same seed and budget);
    ``progress``: a bar per law on stderr, over its trials."""
    jobs = [_Job(scn, n, trials, seed, i if progress else None) for i, n in enumerate(names)]
    out = pmap(_tune_job, jobs, workers=workers)
    return dict(zip(names, out, strict=True))
