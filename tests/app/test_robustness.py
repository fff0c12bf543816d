"""``exorehab study robustness``: margins, the report's words, and a tiny real study."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import pytest

from app.cli import main
from app.robustness import (
    AXES,
    Axis,
    RunSpec,
    axis_margin,
    build_specs,
    margins_of,
    render_report,
    scenario_for,
    widest,
)

ISSUE_KEYS = ("lag_ms", "delay_ms", "noise_mrad", "mass_mismatch", "patient_mass_kg")


# ------------------------------------------------------------------ margins, synthetic
def test_the_margin_is_contiguous_from_nominal() -> None:
    vals = [0.0, 1.0, 2.0, 3.0, 4.0]
    passed = {0.0: True, 1.0: True, 2.0: False, 3.0: True, 4.0: True}  # 3, 4 are lucky
    assert axis_margin(vals, passed, 0.0) == (0.0, 1.0, None, 2.0)
    every = dict.fromkeys(vals, True)
    assert axis_margin(vals, every, 0.0) == (0.0, 4.0, None, None)


def test_two_sided_margins_walk_each_side_outward() -> None:
    vals = [-0.3, -0.2, -0.1, 0.0, 0.1, 0.2, 0.3]
    passed = dict.fromkeys(vals, True) | {-0.3: False, 0.2: False}
    assert axis_margin(vals, passed, 0.0) == (-0.2, 0.1, -0.3, 0.2)
    # a failure right next to nominal on one side: that side's margin is the nominal
    passed = dict.fromkeys(vals, True) | {-0.1: False}
    assert axis_margin(vals, passed, 0.0) == (0.0, 0.3, -0.1, None)


def test_failing_at_nominal_gives_no_margin_and_missing_points_are_errors() -> None:
    vals = [0.0, 1.0, 2.0]
    assert axis_margin(vals, {0.0: False, 1.0: True, 2.0: True}, 0.0)[:2] == (None, None)
    with pytest.raises(ValueError, match="nominal"):
        axis_margin(vals, {1.0: True, 2.0: True}, 0.0)
    with pytest.raises(ValueError, match=r"no result at \[2.0\]"):
        axis_margin(vals, {0.0: True, 1.0: True}, 0.0)


def _runs(table: dict[str, dict[float, bool]], exercises: tuple[str, ...] = ("a", "b")) -> list:
    """Run records: ``table[axis][value]`` is the pass of exercise "a"; "b" always passes."""
    runs: list[dict[str, Any]] = []
    for ex in exercises:
        runs.append({"axis": "nominal", "value": 0.0, "exercise": ex, "pass": True})
        for axis, col in table.items():
            for v, ok in col.items():
                if v != AXES[axis].nominal:
                    runs.append({"axis": axis, "value": v, "exercise": ex, "pass": ok or ex != "a"})
    return runs


def test_a_point_passes_only_if_every_exercise_passes_there() -> None:
    ax = AXES["velocity_filter_hz"]  # one-sided, swept down from 200 Hz
    runs = _runs({ax.name: {10.0: True, 25.0: True, 50.0: False, 100.0: True, 200.0: True}})
    got = margins_of(runs, [ax], "pass")
    assert got["margins"] == {ax.name: 100.0}  # exercise "a" fails at 50 Hz
    assert got["first_failure"] == {ax.name: {"lo": 50.0}}
    mm = AXES["mass_mismatch"]
    runs = _runs({mm.name: dict.fromkeys(mm.full, True) | {0.3: False}})
    assert margins_of(runs, [mm], "pass")["margins"] == {mm.name: [-0.3, 0.2]}


# ------------------------------------------------------------------ the report's words
def _results(margins: dict[str, dict[str, Any]]) -> dict[str, Any]:
    names = list(next(iter(margins.values())))
    grid = {
        a: {
            "values": list(AXES[a].full),
            "nominal": AXES[a].nominal,
            "label": AXES[a].label,
            "unit": AXES[a].unit,
            "two_sided": AXES[a].two_sided,
        }
        for a in names
    }
    return {
        "robot": "ets-marse",
        "dt": 1e-3,
        "integrator": "ode3",
        "quick": False,
        "exercises": ["cartesian-square"],
        "duration_s": 2.0,
        "seeds": [0],
        "runs_total": 0,
        "criteria": {"handle_error_max_m": 0.015, "torque_limits_nm": [40.0], "band": "phi"},
        "grid": grid,
        "controllers": {
            c: {
                "margins": m,
                "margins_without_band": m,
                "first_failure": {a: {} for a in m},
                "runs": [],
            }
            for c, m in margins.items()
        },
    }


def _line(report: str, axis: str) -> str:
    return next(ln for ln in report.splitlines() if ln.startswith(f"- **{axis}**"))


def test_the_report_names_the_law_with_the_widest_margin_both_ways() -> None:
    one = _results(
        {
            "rbf-ftsmc-pp": {"lag_ms": 2.0, "patient_mass_kg": [60.0, 90.0]},
            "ftsmc": {"lag_ms": 7.0, "patient_mass_kg": [40.0, 150.0]},
        }
    )
    text = render_report(one)
    assert "**ftsmc** has the widest margin (7)" in _line(text, "lag_ms")
    assert "**ftsmc** has the widest margin ([40, 150] (the whole swept range))" in _line(
        text, "patient_mass_kg"
    )
    assert widest(one, "lag_ms") == ["ftsmc"]
    other = _results(
        {
            "rbf-ftsmc-pp": {"lag_ms": 10.0, "patient_mass_kg": [40.0, 150.0]},
            "ftsmc": {"lag_ms": 1.0, "patient_mass_kg": [40.0, 150.0]},
        }
    )
    text = render_report(other)
    assert "**rbf-ftsmc-pp** has the widest margin (10 (the whole swept range))" in _line(
        text, "lag_ms"
    )
    assert "a tie between all 2 laws" in _line(text, "patient_mass_kg")
    assert "| lag_ms (0 ms) | 10 | 1 | rbf-ftsmc-pp |" in text


def test_the_report_says_when_a_law_fails_at_nominal_or_none_passes() -> None:
    res = _results({"pd-gravity": {"lag_ms": None}, "ftsmc": {"lag_ms": 3.0}})
    text = render_report(res)
    assert "| lag_ms (0 ms) | fails at nominal | 3 | ftsmc |" in text
    res = _results({"pd-gravity": {"lag_ms": None}, "ftsmc": {"lag_ms": None}})
    assert "no law passes at the nominal point" in _line(render_report(res), "lag_ms")
    res = _results({"pd-gravity": {"lag_ms": 0.0}, "ftsmc": {"lag_ms": 0.0}})
    text = render_report(res)
    assert "no law passes beyond the nominal value" in _line(text, "lag_ms")
    assert "| lag_ms (0 ms) | 0 | 0 | — (no law passes beyond the nominal value) |" in text


# ------------------------------------------------------------------ specs and inputs
def test_every_axis_of_the_issue_is_swept_and_bad_settings_are_refused() -> None:
    assert set(ISSUE_KEYS) <= set(AXES)
    assert {"velocity_filter_hz", "friction_scale", "patient_height_m", "mas", "tremor_nm"} <= set(
        AXES
    )
    specs = build_specs(["ftsmc"], list(AXES.values()), ["elbow-flexion"], 1.0, quick=True)
    assert {s.axis for s in specs} == {"nominal", *AXES}
    # the nominal, 2 off-nominal values per axis, and the two heat maps' 2 × 2 cells
    assert len(specs) == 1 + 2 * len(AXES) + 4 + 4
    assert {(s.axis, s.axis2) for s in specs if s.axis2} == {
        ("lag_ms", "noise_mrad"),
        ("noise_mrad", "velocity_filter_hz"),
    }
    scn = scenario_for(RunSpec("ftsmc", "elbow-flexion", "delay_ms", 3.0, 0, 1.0))
    assert scn.sim.delay_steps == 3
    scn = scenario_for(RunSpec("ftsmc", "elbow-flexion", "mass_mismatch", -0.2, 0, 1.0))
    assert scn.mass_mismatch == -0.2 and scn.patient is not None
    with pytest.raises(ValueError, match="whole number"):
        scenario_for(RunSpec("ftsmc", "elbow-flexion", "delay_ms", 1.5, 0, 1.0))
    with pytest.raises(ValueError, match="integer"):
        scenario_for(RunSpec("ftsmc", "elbow-flexion", "mas", 1.5, 0, 1.0))
    with pytest.raises(ValueError, match="sorted"):
        Axis("x", "x", "", 0.0, (1.0, 0.0), (0.0,))


def test_the_cli_refuses_unknown_controllers_and_axes(tmp_path: Path) -> None:
    for flag, bad in (("--controllers", "ftsmc,nope"), ("--axes", "lag_ms,wobble")):
        with pytest.raises(SystemExit, match=r"nope|wobble"):
            main(["study", "robustness", "--out", str(tmp_path), "--quick", flag, bad])
    with pytest.raises(SystemExit):
        main(["study"])  # a study must be named


# ------------------------------------------------------------------ a tiny real study
def test_a_tiny_real_study_through_the_cli(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "rob"
    argv = ["study", "robustness", "--out", str(out), "--quick", "--workers", "1", "--quiet"]
    argv += ["--controllers", "rbf-ftsmc-pp,ftsmc", "--axes", "noise_mrad,lag_ms", "--json"]
    assert main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    res = json.loads((out / "results.json").read_text())
    assert printed["controllers"] == {c: r["margins"] for c, r in res["controllers"].items()}
    assert set(res["controllers"]) == {"rbf-ftsmc-pp", "ftsmc"}
    assert res["grid"]["lag_ms"]["values"] == [0.0, 5.0, 10.0]
    assert res["exercises"] == ["cartesian-square"] and res["seeds"] == [0]
    for entry in res["controllers"].values():
        assert set(entry["margins"]) == {"lag_ms", "noise_mrad"}
        assert len(entry["runs"]) == 1 + 2 + 2 + 4  # nominal, two axes, the heat map
        for r in entry["runs"]:
            assert {"iae_mean", "handle_error_max_m", "peak_torque_nm", "chattering_mean"} <= set(r)
            assert {"band_violations", "finite", "pass", "reasons"} <= set(r)
            assert r["pass"] == (not r["reasons"])
            assert r["pass_without_band"] == all(x.startswith("band") for x in r["reasons"])
    # zero lag passes for the proposed law (its nominal run), a large lag fails for some law
    rbf = res["controllers"]["rbf-ftsmc-pp"]["runs"]
    nominal = next(r for r in rbf if r["axis"] == "nominal")
    assert nominal["pass"], nominal["reasons"]
    # (the issue: rbf-ftsmc-pp diverges at 5 ms of lag)
    lag = {c: e["margins"]["lag_ms"] for c, e in res["controllers"].items()}
    assert lag["rbf-ftsmc-pp"] is not None and lag["rbf-ftsmc-pp"] < 10.0
    rbf_lag10 = next(
        r
        for r in res["controllers"]["rbf-ftsmc-pp"]["runs"]
        if r["axis"] == "lag_ms" and r["value"] == 10.0 and "axis2" not in r
    )
    assert not rbf_lag10["pass"] and rbf_lag10["reasons"]
    assert [h["file"] for h in res["heatmaps"]] == ["heatmap_lag_noise.png"]
    assert not (out / "heatmap_noise_filter.png").exists()  # its filter axis was not studied
    for name in ("margins.png", "heatmap_lag_noise.png", "chattering_noise.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    report = (out / "report.md").read_text()
    assert "| lag_ms (0 ms) |" in report and "widest" in report
    reach = {k: -1.0 if v is None else v for k, v in lag.items()}  # one-sided, nominal 0
    assert widest(res, "lag_ms") == [k for k in lag if reach[k] == max(reach.values())]
    assert all(f"### {c}" in report for c in res["controllers"])


def test_mismatch_reaches_the_plant_and_not_the_controller() -> None:
    """``Scenario.mass_mismatch``/``friction_scale`` change the run; their nominal values
    reproduce the nominal run exactly (the hook in ``run_controller``)."""
    from app.robustness import run_one

    def spec(axis: str, value: float) -> RunSpec:
        return RunSpec("pd-gravity", "elbow-flexion", axis, value, 0, 0.3)

    nominal = run_one(spec("nominal", 0.0))
    assert run_one(spec("mass_mismatch", 0.0))["iae_mean"] == nominal["iae_mean"]
    assert run_one(spec("friction_scale", 1.0))["iae_mean"] == nominal["iae_mean"]
    assert run_one(spec("mass_mismatch", 0.3))["iae_mean"] != nominal["iae_mean"]
    assert run_one(spec("friction_scale", 3.0))["iae_mean"] != nominal["iae_mean"]


def test_command_saturation_is_declared_per_law_and_is_what_the_law_does() -> None:
    """The declaration (``GainConfig.command_limit``) matches the law's behaviour: far
    off its reference (0.3 rad and 3 rad/s on every joint) a law that declares a limit
    stays within it, and a law that declares none commands beyond the device's limits."""
    import numpy as np

    from app.robustness import command_saturation, law_and_gains
    from app.studies import SEVEN_DOF_LAWS
    from control.base import RefSample
    from control.controllers import make_controller
    from plant import JointState, load_robot

    robot = load_robot("ets-marse")
    q0 = 0.5 * (robot.lower + robot.upper)  # mid-range
    ref = RefSample(q0, np.zeros(robot.n), np.zeros(robot.n))
    far = JointState(0.0, q0 + 0.3, np.full(robot.n, 3.0), np.zeros(robot.n), np.zeros(3), 0)
    declared = {}
    for label in (*SEVEN_DOF_LAWS, "hardened-without-saturation"):
        law, g = law_and_gains(label)
        lim = g.command_limit(robot.effort)
        declared[label] = lim is not None
        assert (command_saturation(label) is None) == (lim is None)
        ctrl = make_controller(law, robot, gains=g)
        ctrl.reset(far)
        tau = np.abs(ctrl.update(0.0, 1e-3, far, ref).tau)
        if lim is None:
            assert np.any(tau > robot.effort), (label, tau)
        else:
            assert np.all(tau <= lim + 1e-9), (label, tau, lim)
    assert declared == {
        **dict.fromkeys(SEVEN_DOF_LAWS, False),
        "rbf-ftsmc-pp-hardened": True,
        "computed-torque-dob": True,
        "hardened-without-saturation": False,
    }


def test_the_ablation_rows_revert_one_switch_each() -> None:
    """Each ablation row is the hardened law with exactly one switch back at the paper's
    value; with 5 ms of lag (2 s of the square) the slow adaptation is the one that
    matters: without it the law leaves its band, the hardened law does not."""
    from app.robustness import ABLATIONS, RunSpec, law_and_gains, run_one
    from control.gains import default_gains

    hard = default_gains("rbf-ftsmc-pp-hardened", 7)
    for label, (law, over) in ABLATIONS.items():
        got_law, g = law_and_gains(label)
        assert got_law == law == "rbf-ftsmc-pp-hardened"
        changed = [k for k in over if getattr(g, k) != getattr(hard, k)]
        assert changed == list(over), label  # that switch, and only the ones listed
        assert all(
            getattr(g, f) == getattr(hard, f) for f in g.__dataclass_fields__ if f not in over
        )
    lag = {c: run_one(RunSpec(c, "cartesian-square", "lag_ms", 5.0, 0, 2.0)) for c in
           ("rbf-ftsmc-pp-hardened", "hardened-without-slow-eq44")}  # fmt: skip
    assert lag["rbf-ftsmc-pp-hardened"]["pass"], lag["rbf-ftsmc-pp-hardened"]["reasons"]
    assert not lag["hardened-without-slow-eq44"]["pass"]
    assert any(r.startswith("band") for r in lag["hardened-without-slow-eq44"]["reasons"])


# ------------------------------------------------------------------ the hardened law's targets
def _target_results(
    chat: dict[str, tuple[float, float]], band_at_lag5: int, nonfinite: bool = False
) -> dict[str, Any]:
    """Two laws on lag and noise: ``chat[law] = (noise-free, at 0.1 mrad)`` chattering
    [N·m/s]; the hardened law has ``band_at_lag5`` band entries at 5 ms of lag."""
    res = _results(
        {
            "rbf-ftsmc-pp-hardened": {"lag_ms": 2.0 if band_at_lag5 else 10.0, "noise_mrad": 0.5},
            "pd-gravity": {"lag_ms": 10.0 if band_at_lag5 else 2.0, "noise_mrad": 0.25},
        }
    )
    for law, (c0, c1) in chat.items():
        runs = res["controllers"][law]["runs"]
        for axis, vals in (
            ("lag_ms", AXES["lag_ms"].full),
            ("noise_mrad", AXES["noise_mrad"].full),
        ):
            for v in vals:
                nominal = v == AXES[axis].nominal
                c = c0 if axis == "lag_ms" or v == 0.0 else (c1 if v == 0.1 else 10 * c1)
                bad = law == "rbf-ftsmc-pp-hardened" and axis == "lag_ms" and v == 5.0
                runs.append(
                    {
                        "axis": "nominal" if nominal else axis,
                        "value": 0.0 if nominal else v,
                        "exercise": "a",
                        "finite": not (nonfinite and bad),
                        "band_violations": band_at_lag5 if bad else 0,
                        "chattering_mean": float(c),
                        "pass": True,
                    }
                )
    return res


def test_the_hardened_laws_targets_follow_the_numbers_both_ways() -> None:
    from app.robustness import chattering_frontier, hardened_targets

    good = _target_results(
        {"rbf-ftsmc-pp-hardened": (100.0, 150.0), "pd-gravity": (50.0, 900.0)}, 0
    )
    t = hardened_targets(good)
    assert t is not None
    assert t["finite"]["met"] and all(b["met"] for b in t["band"])
    assert t["chattering"]["ratio"] == pytest.approx(1.5) and t["chattering"]["met"]
    assert t["chattering"]["laws_meeting"] == ["rbf-ftsmc-pp-hardened"]
    assert t["margins_below_a_baseline"]["margins"] == {}
    text = render_report(good)
    assert "Inside its band at lag_ms = 5 ms: **met**" in text
    assert "2× the noise-free value: **met** (150 against 100 N·m/s, 1.5×)" in text
    assert "Margins not below any other law's (all criteria): **met** on every axis" in text
    # the implied gain: (900 − 50) N·m/s over 2/√π · 0.1 mrad / 1 ms
    gain = chattering_frontier(good)["pd-gravity"]["implied_gain"]
    assert gain == pytest.approx(850.0 / (2 / math.pi**0.5 * 1e-4 / 1e-3))

    bad = _target_results(
        {"rbf-ftsmc-pp-hardened": (20.0, 250.0), "pd-gravity": (50.0, 60.0)}, 7, True
    )
    t = hardened_targets(bad)
    assert t is not None and not t["finite"]["met"] and t["finite"]["nonfinite"] == 1
    assert [b["met"] for b in t["band"]] == [False, True]
    assert not t["chattering"]["met"] and t["chattering"]["laws_meeting"] == ["pd-gravity"]
    assert t["margins_below_a_baseline"]["margins"] == {"lag_ms": ["pd-gravity"]}
    text = render_report(bad)
    assert "(all criteria): **not met** on lag_ms (wider: pd-gravity)" in text
    assert "Finite at every sweep point: **not met** (1 of" in text
    assert "Inside its band at lag_ms = 5 ms: **not met**: 7 band entries over 1 runs" in text
    assert "**not met** (250 against 20 N·m/s, 12.5×); meeting it: pd-gravity" in text
    # a law absent from the study: no section; a grid without 0.1 mrad: not judged
    assert "against its targets" not in render_report(_results({"ftsmc": {"lag_ms": 1.0}}))
