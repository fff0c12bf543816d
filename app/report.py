"""``report.md`` of a comparison study, generated from ``results.json`` (never by hand).

It holds a Table-3-style table (IAE, ITAE, ISE per joint), the torque and
chattering figures, the fixed-time bounds T1/T2, the paper's own numbers for the
7-DoF study, and a paragraph on whether the paper's claims reproduce, with the
deviations that apply. Every sentence with a number is computed from the results.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["PAPER_TABLE3", "write_report"]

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

DEVIATIONS = [
    "The 7-DoF study is a simulation of our ETS-MARSE stand-in (link lengths, inertias, "
    "friction and limits are tagged estimates, `plant/params.py`), with a simulated human "
    "arm; the paper's Table 3 is a hardware experiment. Absolute numbers are not expected "
    "to match, only orderings.",
    "eq 48 is used exactly as printed for `seed-2dof` (D is indefinite near θ2 = 0; the "
    "trajectory stays in θ2 ∈ [1.25, 2.0] where it is definite); the consistent arm is "
    "`two-link-seed-consistent`.",
    "`ftsmc-pp` and `ftsmc` follow reading (b) of control.md §7: in place of the RBF they "
    "keep the nominal model's C q̇ + G, applied the same way to both.",
    "β4 = 0.3 (undefined in the paper) is read as the RBF adaptation rate of eq 44.",
    "eq 50 is used with D θ̈d (the paper prints D θ̇d); eqs 49-50 carry singularity floors "
    "on |ė| and |e| (their gains record them).",
    "The robust term needs β3 ≥ |RΦD⁻¹(τp + Ñ)| (control.md §4); the paper's eqs 31, 38, "
    "40 drop the RΦD⁻¹ factor.",
    "Model information differs: `rbf-ftsmc-pp` uses D(q) only plus the RBF; the FTSMC "
    "variants, `nftsmc` and `fxtsmc` use D, C, G; `computed-torque` also F; `pd-gravity` G.",
]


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


def _claims(results: dict[str, Any], scenario: str) -> list[str]:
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
    ours = c.get("rbf-ftsmc-pp")
    if ours is not None and ours["finite"]:
        for other in ("ftsmc-pp", "ftsmc", "nftsmc", "fxtsmc", "pd-gravity", "computed-torque"):
            if other not in c or not c[other]["finite"]:
                continue
            o = c[other]
            wins = int(np.sum(np.asarray(ours["iae"]) < np.asarray(o["iae"])))
            n = len(ours["iae"])
            ratio = float(np.mean(ours["iae"])) / max(float(np.mean(o["iae"])), 1e-300)
            chat = float(np.mean(ours["chattering"])) / max(float(np.mean(o["chattering"])), 1e-300)
            lines.append(
                f"`rbf-ftsmc-pp` vs `{other}`: lower IAE on {wins} of {n} joints; mean IAE "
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
            f"Band violations (entries into |e| ≥ φ): `rbf-ftsmc-pp` {ours['band_violations']}; "
            + ", ".join(f"`{k}` {c[k]['band_violations']}" for k in names if k != "rbf-ftsmc-pp")
            + "."
        )
    if scenario == "seed-7dof" and all(
        k in mean_iae for k in ("rbf-ftsmc-pp", "ftsmc-pp", "ftsmc")
    ):
        order = sorted(("rbf-ftsmc-pp", "ftsmc-pp", "ftsmc"), key=mean_iae.__getitem__)
        paper = ["rbf-ftsmc-pp", "ftsmc-pp", "ftsmc"]
        same = order == paper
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
            acc = mean_iae["rbf-ftsmc-pp"] < mean_iae[other]
            calm = mean_chat["rbf-ftsmc-pp"] < mean_chat[other]
            lines.append(
                f"Figs 4-7 claim the proposed law tracks more accurately than {label} "
                f"with less chattering: accuracy {'reproduces' if acc else 'does not reproduce'}, "
                f"less chattering {'reproduces' if calm else 'does not reproduce'}; peak |τ| "
                f"{_fmt(max(c['rbf-ftsmc-pp']['max_abs_torque']))} vs "
                f"{_fmt(max(c[other]['max_abs_torque']))} N·m (the paper reports ~200 N·m "
                "for the baselines)."
            )
    if mean_chat:
        lines.append(
            "Chattering index (total variation of τ per second, N·m/s, mean over joints): "
            + ", ".join(
                f"`{k}` {_fmt(v)}" for k, v in sorted(mean_chat.items(), key=lambda kv: kv[1])
            )
            + "."
        )
    return lines


def write_report(scn: Any, results: dict[str, Any], figures: Sequence[Path], out: Path) -> Path:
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
            "Gains: tuned by the one grid procedure (results.json `tuning`)."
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
    md += ["", "## Fixed-time bounds (eqs 39 and 14)", ""]
    for k in names:
        t1, t2 = c[k].get("reaching_bound_t1_s"), c[k].get("sliding_bound_t2_s")
        if t1 is not None:
            md.append(
                f"- `{k}`: T1 = [{', '.join(_fmt(x) for x in t1)}] s; "
                f"T2 = [{', '.join(_fmt(x) for x in t2)}] s."
            )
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
    md += ["", "## Does the paper reproduce?", ""] + [
        f"- {x}" for x in _claims(results, results["scenario"])
    ]
    md += ["", "Deviations from the paper that apply here:", ""] + [f"- {d}" for d in DEVIATIONS]
    md += ["", "## Figures", ""] + [f"![{p.stem}]({p.name})" for p in figures]
    path = out / "report.md"
    path.write_text("\n".join(md) + "\n")
    return path
