"""``report.md`` of a comparison study, generated from ``results.json`` (never by hand).

It holds a Table-3-style table (IAE, ITAE, ISE per joint), the torque and
chattering figures, the fixed-time bounds T1/T2 beside the measured settling of |s|
and |ε| (Theorem 1 in closed loop, ``control.settling``), the paper's own numbers for
the 7-DoF study, what each controller knows of the plant (:func:`model_information`,
from what the scenario did), and a paragraph on whether the paper's claims reproduce
(:func:`claims`), with the deviations that apply to this scenario (:data:`DEVIATIONS`,
each a :class:`Deviation` saying where it applies). Every sentence with a number is
computed from the results; the verdict words are pinned both ways by
``tests/app/test_report.py``.

May import: ``numpy``, ``control``, ``plant``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from control.controllers import STRUCTURES, uses_rbf
from control.gains import default_gains
from control.settling import EPS_LEVEL, SETTLE_TOL_S
from plant import load_robot

__all__ = [
    "DEVIATIONS",
    "PAPER_TABLE3",
    "Deviation",
    "claims",
    "deviations",
    "fixed_time_verdict",
    "model_information",
    "write_report",
]

PAPER_TABLE3 = {
    "iae": {
        "proposed": [0.248, 0.192, 0.212, 0.0706, 0.0628, 0.421, 0.290],
        "ftsmc-pp": [0.803, 0.599, 0.682, 0.734, 0.323, 1.003, 2.331],
        "ftsmc": [1.148, 0.818, 1.176, 1.010, 0.472, 1.623, 2.388],
    },
    "itae": {
        "proposed": [2.104, 1.533, 1.851, 0.408, 0.474, 4.044, 2.277],
        "ftsmc-pp": [6.657, 5.434, 6.314, 6.661, 2.961, 8.826, 20.107],
        "ftsmc": [9.665, 7.404, 11.455, 9.392, 4.761, 15.023, 18.533],
    },
    "ise": {
        "proposed": [0.00519, 0.00378, 0.00413, 0.000555, 0.0003555, 0.01784, 0.00783],
        "ftsmc-pp": [0.0641, 0.0342, 0.0450, 0.0513, 0.00985, 0.0905, 0.486],
        "ftsmc": [0.127, 0.0739, 0.128, 0.108, 0.0230, 0.261, 0.632],
    },
}
"""Table 3 of the seed paper (hardware, 16 s square), for side-by-side reading."""

PROPOSED = "rbf-ftsmc-pp"
COMPOSED = ("rbf-ftsmc-pp", "ftsmc-pp", "ftsmc")
"""The laws with a T1 and a T2 (the composed law and its two variants)."""


@dataclass(frozen=True)
class Deviation:
    """One departure from the paper, and where it applies.

    ``text``: the sentence, or a function of ``(results, scn)`` that computes it from
    what the scenario did; it applies when some controller of ``controllers`` ran
    (``None``: any), the robot is one of ``robots`` (``None``: any) and ``when(results)``
    holds (``None``: always).
    """

    text: str | Callable[[dict[str, Any], Any], str]
    controllers: tuple[str, ...] | None = None
    robots: tuple[str, ...] | None = None
    when: Callable[[dict[str, Any]], bool] | None = None

    def applies(self, results: dict[str, Any]) -> bool:
        ran = set(results["controllers"])
        return (
            (self.controllers is None or bool(ran & set(self.controllers)))
            and (self.robots is None or results["robot"] in self.robots)
            and (self.when is None or self.when(results))
        )

    def render(self, results: dict[str, Any], scn: Any) -> str:
        return self.text if isinstance(self.text, str) else self.text(results, scn)


def _rbf_laws(results: dict[str, Any]) -> list[str]:
    return [k for k in results["controllers"] if uses_rbf(k)]


def _names(names: Sequence[str]) -> str:
    return ", ".join(f"`{k}`" for k in names)


def _off(x: Any) -> bool:
    """A gain switch left off (``inf``, stored as the string "inf" in results.json)."""
    return isinstance(x, str) or math.isinf(float(x))


def _rbf_k(g: dict[str, Any], n: int) -> int:
    """Number of Gaussians of the network ``g`` asks for (``control.rbf``)."""
    if g["rbf_layout"] == "structured":
        return int(g["rbf_centres"]) + n * int(g["rbf_vel_centres"])
    return int(g["rbf_centres"])


def _n(results: dict[str, Any]) -> int:
    return len(next(iter(results["controllers"].values()))["iae"])


def _beta4_text(results: dict[str, Any], _scn: Any) -> str:
    laws = _rbf_laws(results)
    gs = {k: results["controllers"][k]["gains"] for k in laws}
    g = gs[laws[0]]
    b4 = ", ".join(f"{_fmt(float(np.mean(gs[k]['beta4'])))} (`{k}`)" for k in laws)
    how = (
        "normalised, Γ_i = β4_i / ⟨‖φ_(i)‖²⟩ (the mean feature energy over the box), so "
        "that dN̂_i/dt ≈ β4_i s_i whatever the layout (`rate_normalise`)"
        if g["rate_normalise"]
        else "literally, Γ = β4"
    )
    return (
        f"β4 = {b4} (undefined in the paper) is read as the per-joint RBF adaptation rate "
        f"Γ of eq 44 ({g['adaptation']!r} variant), {how}; β4 = 0 would stop it."
    )


def _layout_text(results: dict[str, Any], _scn: Any) -> str:
    laws = _rbf_laws(results)
    g, n = results["controllers"][laws[0]]["gains"], _n(results)
    k = _rbf_k(g, n)
    if g["rbf_layout"] == "structured":
        return (
            f"The RBF is not eq 33's Gaussians over the whole X = [θ, θ̇]: {g['rbf_centres']} "
            f"Gaussians over q shared by every output plus {g['rbf_vel_centres']} "
            f"one-dimensional Gaussians on each joint's velocity feeding only that joint "
            f"(the structured layout of `control/rbf.py`, k = {k}; {_names(laws)}); centres "
            "and widths are silent in the paper."
        )
    return (
        f"The RBF is eq 33 literally, k = {k} Gaussians over the whole {2 * n}-D X = [θ, θ̇] "
        f"(the full layout of `control/rbf.py`, width {_fmt(float(g['rbf_width']))} × the "
        f"mean nearest-centre distance; {_names(laws)}); centres and widths are silent in the "
        "paper."
    )


def _pp_laws(results: dict[str, Any]) -> list[str]:
    return [k for k in results["controllers"] if k in STRUCTURES and STRUCTURES[k].transform]


def _hardened_text(results: dict[str, Any], _scn: Any) -> str:
    k = "rbf-ftsmc-pp-hardened"
    g = results["controllers"][k]["gains"]
    parts = [f"a slower eq 44, β4 = {_fmt(float(np.mean(g['beta4'])))}"]
    if not _off(g["ed_filter_hz"]):
        parts.append(f"ė low-passed at {_fmt(float(g['ed_filter_hz']))} Hz inside the law")
    if not all(_off(x) for x in g["tau_max"]):
        parts.append(
            "τ saturated inside the law at ("
            + ", ".join("–" if _off(x) else _fmt(float(x)) for x in g["tau_max"])
            + ") N·m, eq 44 held still while saturated"
        )
    paper_delta = default_gains("rbf-ftsmc-pp", len(g["beta4"])).delta  # type: ignore[attr-defined]
    if float(g["delta"]) != paper_delta:
        parts.append(
            f"the band-edge gain bounded: the transform continued linearly past |e/φ| = "
            f"1 − δ with δ = {_fmt(float(g['delta']))} (the paper's law: {_fmt(paper_delta)})"
        )
    return (
        f"`{k}` is not the paper's law: the proposed law with declared deviations ("
        + "; ".join(parts)
        + "), `control/gains.py` HARDENED."
    )


def _delta_text(results: dict[str, Any], _scn: Any) -> str:
    by: dict[float, list[str]] = {}
    for k in _pp_laws(results):
        by.setdefault(float(results["controllers"][k]["gains"]["delta"]), []).append(k)
    which = "; ".join(
        f"δ = {_fmt(d)} for " + ", ".join(f"`{k}`" for k in names) for d, names in by.items()
    )
    return (
        "Beyond |e/φ| = 1 − δ the transform of eq 8 (undefined outside the band) is "
        "continued linearly, C¹, instead of clipped (`control/performance.py`): "
        f"{which}; a sample with |e| ≥ φ still counts as a band violation."
    )


DEVIATIONS: tuple[Deviation, ...] = (
    Deviation(
        "The 7-DoF study is a simulation of our ETS-MARSE stand-in (link lengths, inertias, "
        "friction and limits are tagged estimates, `plant/params.py`), with a simulated "
        "human arm; the paper's Table 3 is a hardware experiment. Absolute numbers are not "
        "expected to match, only orderings.",
        robots=("ets-marse",),
    ),
    Deviation(
        "eq 48 is used exactly as printed (D is indefinite near θ2 = 0; the trajectory stays "
        "in θ2 ∈ [1.25, 2.0] where it is definite); the consistent arm is "
        "`two-link-seed-consistent`.",
        robots=("two-link-seed-printed",),
    ),
    Deviation(
        "`ftsmc-pp` and `ftsmc` follow reading (b) of control.md §7: in place of the RBF they "
        "keep the nominal model's C q̇ + G, applied the same way to both.",
        controllers=("ftsmc-pp", "ftsmc"),
    ),
    Deviation(_beta4_text, when=lambda r: bool(_rbf_laws(r))),
    Deviation(_layout_text, when=lambda r: bool(_rbf_laws(r))),
    Deviation(_hardened_text, controllers=("rbf-ftsmc-pp-hardened",)),
    Deviation(_delta_text, when=lambda r: bool(_pp_laws(r))),
    Deviation(
        "eq 50 is used with D θ̈d (the paper prints D θ̇d) and a floor on |e| in |e|^(δ1−1) "
        "(`e_floor`, in its gains).",
        controllers=("fxtsmc",),
    ),
    Deviation(
        "eq 49's reaching terms carry a floor on |ė| in |ė|^(1−α2) (`ed_floor`, in its gains).",
        controllers=("nftsmc",),
    ),
    Deviation(
        "`computed-torque-dob` is not in the paper: computed torque with a nonlinear "
        "disturbance observer (Chen et al. 2000), the baseline with integral action.",
        controllers=("computed-torque-dob",),
    ),
    Deviation(
        "The robust term needs β3 ≥ |RΦD⁻¹(τp + Ñ)| (control.md §4); the paper's eqs 31, 38, "
        "40 drop the RΦD⁻¹ factor.",
        controllers=tuple(STRUCTURES),
    ),
)
"""Every deviation, each with where it applies; :func:`deviations` picks a scenario's."""


def deviations(results: dict[str, Any], scn: Any = None) -> list[str]:
    """The deviations that apply to this study's results (robot, controllers, gains)."""
    return [d.render(results, scn) for d in DEVIATIONS if d.applies(results)]


def model_information(results: dict[str, Any], scn: Any) -> list[str]:
    """What each controller of the study knows of the plant, from what the study did.

    ``scn``: the :class:`app.studies.Scenario` (``pretrain_rbf``, ``patient``).
    """
    robot = load_robot(results["robot"])
    has_f = bool(np.any(robot.viscous) or np.any(robot.coulomb))
    f_note = "" if has_f else " (this arm's model has no friction: F = 0)"
    model = f"`{results['robot']}`"
    patient = getattr(scn, "patient", None)
    out = [
        f"Every model-based law uses the model of {model}"
        + (
            ", without the simulated human arm, which is unknown to every controller"
            if patient is not None
            else ", which is also the simulated plant (exact, apart from τp)"
        )
        + "."
    ]
    for k, c in results["controllers"].items():
        g = c["gains"]
        if uses_rbf(k):
            n = _n(results)
            net = f"an RBF (k = {_rbf_k(g, n)}, {g['rbf_layout']} layout)"
            if getattr(scn, "pretrain_rbf", False):
                how = (
                    f"ridge-fitted offline to N = −Cq̇ − G − F of {model}"
                    + (
                        " (so it carries friction, which the FTSMC variants do not get)"
                        if has_f
                        else f_note
                    )
                    + ", then adapting online (eq 44)"
                )
            else:
                how = "cold-started (Ŵ = 0) and learning N online only (eq 44)"
            if not any(float(x) for x in g["beta4"]):
                how += "; β4 = 0, so it does not adapt"
            out.append(f"`{k}`: D(q) in eqs 23 and 26, and in place of N {net}, {how}.")
        elif k in ("ftsmc-pp", "ftsmc"):
            out.append(f"`{k}`: D(q), and τ_nn = C q̇ + G of the model (no F){f_note}.")
        elif k in ("nftsmc", "fxtsmc"):
            out.append(f"`{k}`: D, C, G (no F){f_note}.")
        elif k in ("computed-torque", "computed-torque-dob"):
            out.append(
                f"`{k}`: D, C, G"
                + (" and F" if g.get("friction") else " (no F)")
                + f"{f_note}"
                + (", and a disturbance observer's estimate d̂ of the rest" if "dob" in k else "")
                + "."
            )
        elif k == "pd-gravity":
            out.append(f"`{k}`: G only.")
        else:
            out.append(f"`{k}`: (what it knows of the model is not described here).")
    return out


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None:
        return "–"
    if x != 0 and (abs(x) < 10**-(digits) or abs(x) >= 1e4):
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}" if abs(x) < 1 else f"{x:.{digits + 1}g}"


def _table(results: dict[str, Any], key: str, names: Sequence[str], n: int) -> list[str]:
    head = "| controller | " + " | ".join(f"J{j + 1}" for j in range(n)) + " | mean |"
    rows = [head, "|---" * (n + 2) + "|"]
    for name in names:
        v = results["controllers"][name][key]
        if v is None:
            continue
        rows.append(
            f"| `{name}` | " + " | ".join(_fmt(x) for x in v) + f" | {_fmt(float(np.mean(v)))} |"
        )
    return rows


def _paper_rows(key: str) -> list[str]:
    out = []
    for label, v in PAPER_TABLE3[key].items():
        out.append(
            f"| paper: {label} | "
            + " | ".join(_fmt(x) for x in v)
            + f" | {_fmt(float(np.mean(v)))} |"
        )
    return out


def _joints(idx: Sequence[int]) -> str:
    return ", ".join(f"J{j + 1}" for j in idx)


def _num(x: Any) -> float:
    return float(x) if not isinstance(x, str) else math.inf


def fixed_time_verdict(name: str, check: dict[str, Any], where: str) -> str:
    """One sentence on Theorem 1 for one run's ``fixed_time_check`` (control.settling).

    Verdict words: "holds on", "does not hold on", "cannot be checked there".
    """
    v = check["verdict"]
    bound = [_num(x) for x in check["bound_s"]]
    st_s = [_num(x) for x in check["settle_s_s"]]
    st_e = [_num(x) for x in check["settle_eps_s"]]
    tol_ms = check["tol_s"] * 1e3
    parts = []
    ok = [j for j, x in enumerate(v) if x == "holds"]
    bad = [j for j, x in enumerate(v) if x == "fails"]
    short = [j for j, x in enumerate(v) if x == "unchecked"]
    if ok:
        parts.append(f"holds on {_joints(ok)}")
    if bad:
        parts.append(
            f"does not hold on {_joints(bad)} ("
            + "; ".join(
                f"J{j + 1}: |s| settles at {_fmt(st_s[j])} s, |ε| at {_fmt(st_e[j])} s, "
                f"T1 + T2 = {_fmt(bound[j])} s"
                for j in bad
            )
            + ")"
        )
    if short:
        parts.append(
            f"the run ({_fmt(check['duration_s'])} s) is shorter than T1 + T2 "
            f"({', '.join(_fmt(bound[j]) for j in short)} s) on joints {_joints(short)}: "
            "the bound cannot be checked there"
            + (
                f" (|ε| settled at {', '.join(_fmt(st_e[j]) for j in short)} s)"
                if all(math.isfinite(st_e[j]) for j in short)
                else ""
            )
        )
    return (
        f"Fixed-time claim (Theorem 1: |s| and |ε| settle within T1 + T2, + {tol_ms:g} ms), "
        f"`{name}` {where}: " + "; ".join(parts) + "."
    )


def _fixed_time_runs(results: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    """``(controller, where, fixed_time_check)`` of every run the report checks."""
    out = []
    off = results.get("fixed_time_from_offset")
    if off is not None:
        where = (
            f"from an offset of ±{_fmt(abs(off['offset_rad'][0]))} rad on every joint "
            f"({_fmt(off['duration_s'])} s run)"
        )
        out += [(k, where, c) for k, c in off["controllers"].items()]
    for key, where in (
        ("controllers", "in the study's runs"),
        ("without_disturbance", "without τp"),
    ):
        if off is not None and key == "controllers":
            continue
        for k, c in results.get(key, {}).items():
            if c.get("fixed_time_check") is not None:
                out.append((k, where, c["fixed_time_check"]))
    return out


def _fixed_time_table(results: dict[str, Any]) -> list[str]:
    rows = [
        "| controller | run | joint | settle \\|s\\| [s] | settle \\|ε\\| [s] | T1 [s] | T2 [s] "
        "| T1 + T2 [s] | verdict |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for k, where, c in _fixed_time_runs(results):
        for j, v in enumerate(c["verdict"]):
            rows.append(
                f"| `{k}` | {where} | J{j + 1} | {_fmt(_num(c['settle_s_s'][j]))} | "
                f"{_fmt(_num(c['settle_eps_s'][j]))} | {_fmt(_num(c['t1_s'][j]))} | "
                f"{_fmt(_num(c['t2_s'][j]))} | {_fmt(_num(c['bound_s'][j]))} | {v} |"
            )
    return rows


def _beaters(
    by: str, metric: Mapping[str, float], verbs: tuple[str, str], than: str, unit: str
) -> str:
    """One sentence: the laws with a lower ``metric`` than the proposed law, e.g. "By
    mean IAE, `a` (x) beats `rbf-ftsmc-pp` (y rad·s)." or "…, no controller beats …".
    ``verbs``: the singular and plural verb; ``than``: what follows it (" less than")."""
    ours = metric[PROPOSED]
    better = [k for k in metric if k != PROPOSED and metric[k] < ours]
    if not better:
        return f"{by}, no controller {verbs[0]}{than} `{PROPOSED}`."
    who = ", ".join(f"`{k}` ({_fmt(metric[k])})" for k in better)
    verb = verbs[0] if len(better) == 1 else verbs[1]
    return f"{by}, {who} {verb}{than} `{PROPOSED}` ({_fmt(ours)} {unit})."


def claims(results: dict[str, Any]) -> list[str]:
    """The paragraph "Does the paper reproduce?": one sentence per claim, from the numbers.

    Verdict words (tests pin them both ways): "reproduces" / "does not reproduce" for
    Table 3's ordering, the workspace error and Figs 4-7; "beat `rbf-ftsmc-pp`" / "no
    controller beats"; the fixed-time sentences of :func:`fixed_time_verdict`.
    """
    scenario = results["scenario"]
    c = results["controllers"]
    names = list(c)
    mean_iae = {k: float(np.mean(v["iae"])) for k, v in c.items() if v["finite"]}
    mean_chat = {k: float(np.mean(v["chattering"])) for k, v in c.items() if v["finite"]}
    lines = []
    if mean_iae:
        best = min(mean_iae, key=mean_iae.__getitem__)
        ranked = sorted(mean_iae.items(), key=lambda kv: kv[1])
        lines.append(
            f"Lowest mean IAE: `{best}` ({_fmt(mean_iae[best])} rad·s). "
            + ", ".join(f"`{k}` {_fmt(v)}" for k, v in ranked)
            + "."
        )
    else:
        lines.append("No controller stayed finite.")
    bad = [k for k in names if not c[k]["finite"]]
    if bad:
        lines.append(
            "Diverged (non-finite state or torque): " + ", ".join(f"`{k}`" for k in bad) + "."
        )
    ours = c.get(PROPOSED)
    if ours is not None and ours["finite"]:
        lines.append(_beaters("By mean IAE", mean_iae, ("beats", "beat"), "", "rad·s"))
        lines.append(
            _beaters("By chattering", mean_chat, ("chatters", "chatter"), " less than", "N·m/s")
        )
        for other in names:
            if other == PROPOSED or not c[other]["finite"]:
                continue
            o = c[other]
            wins = int(np.sum(np.asarray(ours["iae"]) < np.asarray(o["iae"])))
            n = len(ours["iae"])
            ratio = mean_iae[PROPOSED] / max(mean_iae[other], 1e-300)
            chat = mean_chat[PROPOSED] / max(mean_chat[other], 1e-300)
            lines.append(
                f"`{PROPOSED}` vs `{other}`: lower IAE on {wins} of {n} joints; mean IAE "
                f"ratio {ratio:.2f}; chattering ratio {chat:.2f} "
                f"({'less' if chat < 1 else 'more'} chattering)."
            )
        if ours.get("cartesian_error_max_m") is not None:
            e = ours["cartesian_error_max_m"]
            verdict = "reproduces" if e < 0.015 else "does not reproduce"
            lines.append(
                "Workspace: the paper reports a handle error under 1.5 cm; here the maximum "
                f"is {e * 100:.2f} cm (RMS {ours['cartesian_error_rms_m'] * 100:.2f} cm): "
                f"the claim {verdict} in this simulation."
            )
        lines.append(
            f"Band violations (entries into |e| ≥ φ): `{PROPOSED}` {ours['band_violations']}; "
            + ", ".join(f"`{k}` {c[k]['band_violations']}" for k in names if k != PROPOSED)
            + "."
        )
    if scenario == "seed-7dof" and all(k in mean_iae for k in COMPOSED):
        order = sorted(COMPOSED, key=mean_iae.__getitem__)
        same = order == list(COMPOSED)
        lines.append(
            "Table 3's ordering (proposed < FTSMC with PP < FTSMC, by IAE) "
            + ("reproduces" if same else f"does not reproduce: here {' < '.join(order)}")
            + "."
        )
    if scenario == "seed-2dof" and ours is not None and ours["finite"]:
        for other, label in (
            ("nftsmc", "Controller 1 (eq 49)"),
            ("fxtsmc", "Controller 2 (eq 50)"),
        ):
            if other not in mean_iae:
                continue
            acc = mean_iae[PROPOSED] < mean_iae[other]
            calm = mean_chat[PROPOSED] < mean_chat[other]
            lines.append(
                f"Figs 4-7 claim the proposed law tracks more accurately than {label} "
                f"with less chattering: accuracy {'reproduces' if acc else 'does not reproduce'}, "
                f"less chattering {'reproduces' if calm else 'does not reproduce'}; peak |τ| "
                f"{_fmt(max(c[PROPOSED]['max_abs_torque']))} vs "
                f"{_fmt(max(c[other]['max_abs_torque']))} N·m (the paper reports ~200 N·m "
                "for the baselines)."
            )
    lines += [fixed_time_verdict(k, chk, where) for k, where, chk in _fixed_time_runs(results)]
    if mean_chat:
        lines.append(
            "Chattering index (total variation of τ per second, N·m/s, mean over joints): "
            + ", ".join(
                f"`{k}` {_fmt(v)}" for k, v in sorted(mean_chat.items(), key=lambda kv: kv[1])
            )
            + "."
        )
    return lines


def tuning_lines(results: dict[str, Any]) -> list[str]:
    """The tuning section: per law, the budget, how many trials were admissible, the
    chosen scales and the total IAE at the defaults (trial 0) and at the chosen trial."""
    tuning = results.get("tuning") or {}
    if not tuning:
        return []
    first = next(iter(tuning.values()))
    out = [
        "## Tuning",
        "",
        f"Every law: `{first['sampler']}`, seed {first['seed']}, {first['n_trials']} trials, "
        f"{first['objective']}; admissible: finite, max |τ| ≤ "
        f"{_fmt(max(first['constraints']['torque_ceiling_nm']))} N·m (per joint: the "
        "scenario's ceiling), chattering ≤ "
        f"{_fmt(first['constraints']['chattering_ceiling'])} N·m/s per joint. Two gain "
        "groups per law, each × a factor in [0.25, 4] (log-uniform); trial 0 is the "
        "defaults.",
        "",
        "| controller | groups (a; b) | admissible | chosen (a, b) | total IAE: defaults "
        "| chosen |",
        "|---|---|---|---|---|---|",
    ]
    for k, rec in tuning.items():
        sp = rec["search_space"]
        t0 = rec["trials"][0]
        d0 = _fmt(float(t0["iae_total"])) + ("" if t0["admissible"] else " (not admissible)")
        best = rec["best"]
        chosen = (
            (f"×{best['scale_a']:.3g}, ×{best['scale_b']:.3g}", _fmt(best["iae_total"]))
            if best is not None
            else ("none admissible: defaults kept", "–")
        )
        out.append(
            f"| `{k}` | {', '.join(sp['scale_a'])}; {', '.join(sp['scale_b'])} | "
            f"{rec['admissible']} of {rec['n_trials']} | {chosen[0]} | {d0} | {chosen[1]} |"
        )
    return [*out, ""]


def write_report(scn: Any, results: dict[str, Any], figures: Sequence[Path], out: Path) -> Path:
    """Write ``out/report.md`` from ``results`` (``results.json``) and the figure paths."""
    c = results["controllers"]
    names = list(c)
    n = len(next(iter(c.values()))["iae"])
    md = [
        f"# Study `{results['scenario']}`",
        "",
        f"Generated by `exorehab compare --scenario {results['scenario']}"
        + (" --tune" if results.get("tuned") else "")
        + "` from `results.json`.",
        "",
        f"**Set-up.** {results['description']}. Integrator {results['integrator']}, "
        f"dt = {results['dt'] * 1e3:g} ms, {results['duration']:g} s. "
        + (
            "Gains: tuned by the one procedure of `app/tuning.py` (below; results.json `tuning`)."
            if results.get("tuned")
            else "Gains: each controller's documented defaults (`control/gains.py`)."
        ),
        "",
        "## Tracking (cf. Table 3)",
        "",
    ]
    for key, unit in (("iae", "rad·s"), ("itae", "rad·s²"), ("ise", "rad²·s")):
        md += [f"**{key.upper()}** [{unit}]", "", *_table(results, key, names, n)]
        if results["scenario"] == "seed-7dof":
            md += _paper_rows(key)
        md.append("")
    md += ["## Torque", "", "**max |τ|** [N·m]", "", *_table(results, "max_abs_torque", names, n)]
    md += ["", "**RMS τ** [N·m]", "", *_table(results, "rms_torque", names, n)]
    md += ["", "**Chattering index** [N·m/s]: Σ|τ(k+1) − τ(k)| / T", ""]
    md += _table(results, "chattering", names, n)
    md += ["", "**max |e|** [rad]", "", *_table(results, "max_abs_error", names, n)]
    if any(c[k].get("cartesian_error_max_m") is not None for k in names):
        md += [
            "",
            "## Workspace",
            "",
            "| controller | max handle error [cm] | RMS [cm] |",
            "|---|---|---|",
        ]
        for k in names:
            e, r = c[k].get("cartesian_error_max_m"), c[k].get("cartesian_error_rms_m")
            if e is not None:
                md.append(f"| `{k}` | {e * 100:.3f} | {r * 100:.3f} |")
    md += ["", "## Fixed-time bounds (eqs 39 and 14) and the claim in closed loop", ""]
    for k in names:
        t1, t2 = c[k].get("reaching_bound_t1_s"), c[k].get("sliding_bound_t2_s")
        if t1 is not None:
            md.append(
                f"- `{k}`: T1 = [{', '.join(_fmt(x) for x in t1)}] s; "
                f"T2 = [{', '.join(_fmt(x) for x in t2)}] s."
            )
    if _fixed_time_runs(results):
        off = results.get("fixed_time_from_offset")
        md += [
            "",
            "Settling time of a signal: the first sample after which it stays within its "
            f"level to the end of the run (from the recorded, i.e. measured, e and ė). Levels: "
            f"|ε| ≤ ε_ℓ = {EPS_LEVEL:g} (ε of eq 8: |e| ≲ ε_ℓ φ, 0.1 mrad once φ = φf = 0.01 "
            "rad; for `ftsmc`, ε := e and the level is ε_ℓ φf [rad], the same |e|), "
            "|s| ≤ K sig^γ1(ε_ℓ) + Λ sig^γ2(ε_ℓ) at that level [1/s]. "
            f"Verdict: both within T1 + T2 + {SETTLE_TOL_S * 1e3:g} ms (sampling, the "
            'one-period hold of τ, ode3); "unchecked" where the run is shorter than '
            "that (`control/settling.py`). "
            + (
                "This scenario starts on its reference, so each composed law is run once "
                f"more from ±{_fmt(abs(off['offset_rad'][0]))} rad on every joint (signs "
                f"alternating, inside φ0), for {_fmt(off['duration_s'])} s = min(the "
                "scenario's duration, ⌈2 max(T1 + T2)⌉) (`app/fixed_time.py`)."
                if off is not None
                else "Measured on the study's own runs, which start at the stated offset."
            ),
            "",
            *_fixed_time_table(results),
        ]
    if "without_disturbance" in results:
        md += [
            "",
            "## Without the disturbance",
            "",
            "Mean IAE [rad·s]: "
            + ", ".join(
                f"`{k}` {_fmt(float(np.mean(v['iae'])))}"
                for k, v in results["without_disturbance"].items()
            )
            + ".",
        ]
    if results.get("tuning"):
        md += ["", *tuning_lines(results)]
    md += ["", "## Model information", ""] + [f"- {x}" for x in model_information(results, scn)]
    md += ["", "## Does the paper reproduce?", ""] + [f"- {x}" for x in claims(results)]
    md += ["", "Deviations from the paper that apply here:", ""]
    md += [f"- {d}" for d in deviations(results, scn)]
    md += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures]
    path = out / "report.md"
    path.write_text("\n".join(md) + "\n")
    return path
