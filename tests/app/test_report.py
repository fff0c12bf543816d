"""The report's words follow the numbers, both ways (app.report on synthetic results).

Each headline claim is fed results where it holds and results where it fails, and the
exact verdict sentence is checked; the fixed-time verdicts come from
:func:`control.settling.check_fixed_time` on signals whose settling time is known.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.report import claims, deviations, model_information, write_report
from app.studies import SCENARIOS, gains_dict
from control.gains import FtsmcGains, default_gains, with_overrides
from control.settling import check_fixed_time

P = "rbf-ftsmc-pp"


def _ctrl(name: str, n: int, iae: float, chat: float = 100.0, **kw: Any) -> dict[str, Any]:
    c: dict[str, Any] = {
        "iae": [iae] * n,
        "itae": [iae] * n,
        "ise": [iae**2] * n,
        "max_abs_error": [0.01] * n,
        "chattering": [chat] * n,
        "max_abs_torque": [50.0] * n,
        "rms_torque": [10.0] * n,
        "band_violations": 0,
        "finite": True,
        "gains": gains_dict(default_gains(name, n)),
        "cartesian_error_max_m": None,
        "cartesian_error_rms_m": None,
        "fixed_time_check": None,
    }
    c.update(kw)
    return c


def _results(scenario: str, ctrls: dict[str, dict[str, Any]], **kw: Any) -> dict[str, Any]:
    scn = SCENARIOS[scenario]
    return {
        "scenario": scenario,
        "robot": scn.robot,
        "dt": 1e-3,
        "duration": scn.duration,
        "integrator": "ode3",
        "description": scn.description,
        "tuned": False,
        "controllers": ctrls,
        **kw,
    }


def _seven(iae: dict[str, float], cart: float = 0.005) -> dict[str, Any]:
    c = {k: _ctrl(k, 7, v) for k, v in iae.items()}
    c[P]["cartesian_error_max_m"], c[P]["cartesian_error_rms_m"] = cart, cart / 2
    return _results("seed-7dof", c)


def _line(lines: list[str], start: str) -> str:
    hits = [x for x in lines if x.startswith(start)]
    assert len(hits) == 1, (start, lines)
    return hits[0]


def test_table3_ordering_both_ways() -> None:
    ok = claims(_seven({P: 0.1, "ftsmc-pp": 0.2, "ftsmc": 0.3, "pd-gravity": 0.05}))
    assert _line(ok, "Table 3's ordering") == (
        "Table 3's ordering (proposed < FTSMC with PP < FTSMC, by IAE) reproduces."
    )
    bad = claims(_seven({P: 0.25, "ftsmc-pp": 0.2, "ftsmc": 0.3}))
    assert _line(bad, "Table 3's ordering") == (
        "Table 3's ordering (proposed < FTSMC with PP < FTSMC, by IAE) does not reproduce: "
        "here ftsmc-pp < rbf-ftsmc-pp < ftsmc."
    )


@pytest.mark.parametrize(("cart", "word"), [(0.0149, "reproduces"), (0.0151, "does not reproduce")])
def test_workspace_claim_both_ways(cart: float, word: str) -> None:
    line = _line(claims(_seven({P: 0.1, "ftsmc-pp": 0.2, "ftsmc": 0.3}, cart)), "Workspace:")
    assert line.endswith(
        f"here the maximum is {cart * 100:.2f} cm (RMS {cart * 50:.2f} cm): "
        f"the claim {word} in this simulation."
    )


def _two(iae: dict[str, float], chat: dict[str, float]) -> dict[str, Any]:
    return _results("seed-2dof", {k: _ctrl(k, 2, v, chat[k]) for k, v in iae.items()})


def test_figs_4_7_accuracy_and_chattering_both_ways() -> None:
    names = (P, "nftsmc", "fxtsmc")
    lines = claims(
        _two(
            dict(zip(names, (0.1, 0.2, 0.05), strict=True)),
            dict(zip(names, (100.0, 50.0, 200.0), strict=True)),
        )
    )
    c1 = _line(lines, "Figs 4-7 claim the proposed law tracks more accurately than Controller 1")
    c2 = _line(lines, "Figs 4-7 claim the proposed law tracks more accurately than Controller 2")
    assert "accuracy reproduces, less chattering does not reproduce;" in c1
    assert "accuracy does not reproduce, less chattering reproduces;" in c2


def test_who_beats_the_proposed_law_names_every_one_both_ways() -> None:
    names = (P, "nftsmc", "fxtsmc", "pd-gravity", "computed-torque")
    iae = dict(zip(names, (0.1, 0.2, 0.05, 0.01, 0.08), strict=True))
    chat = dict(zip(names, (100.0, 50.0, 200.0, 300.0, 99.0), strict=True))
    lines = claims(_two(iae, chat))
    assert _line(lines, "By mean IAE") == (
        "By mean IAE, `fxtsmc` (0.05), `pd-gravity` (0.01), `computed-torque` (0.08) beat "
        "`rbf-ftsmc-pp` (0.1 rad·s)."
    )
    assert _line(lines, "By chattering") == (
        "By chattering, `nftsmc` (50), `computed-torque` (99) chatter less than "
        "`rbf-ftsmc-pp` (100 N·m/s)."
    )
    best = claims(
        _two(dict.fromkeys(names, 0.2) | {P: 0.1}, dict.fromkeys(names, 200.0) | {P: 1.0})
    )
    assert _line(best, "By mean IAE") == "By mean IAE, no controller beats `rbf-ftsmc-pp`."
    assert _line(best, "By chattering") == (
        "By chattering, no controller chatters less than `rbf-ftsmc-pp`."
    )


def _check(tau: float, duration: float) -> dict[str, Any]:
    """A ``ftsmc`` fixed_time_check, ε := e = 0.5 e^(−t/τ): settles at τ ln 5000 (1e-4 rad)."""
    g = with_overrides(default_gains("ftsmc", 2), beta1=3.0, beta2=3.0)  # T1 + T2 = 1.136 s
    assert isinstance(g, FtsmcGains)
    t = np.arange(0.0, duration, 1e-3)
    e = 0.5 * np.exp(-t / tau)[:, None] * np.ones(2)
    return check_fixed_time(t, e, np.gradient(e, t, axis=0), np.zeros_like(e), g, False).as_dict()


HEAD = "Fixed-time claim (Theorem 1: |s| and |ε| settle within T1 + T2, + 10 ms), `ftsmc` "


def test_fixed_time_verdicts_both_ways_and_run_too_short() -> None:
    def line(chk: dict[str, Any]) -> str:
        r = _two({P: 0.1, "ftsmc": 0.2}, {P: 1.0, "ftsmc": 1.0})
        r["controllers"]["ftsmc"]["fixed_time_check"] = chk
        return _line(claims(r), HEAD)

    assert line(_check(0.1, 3.0)) == HEAD + "in the study's runs: holds on J1, J2."
    slow = _check(0.3, 3.0)
    st = f"{slow['settle_eps_s'][0]:.4g}"  # the first sample after τ ln 5000 = 2.555 s
    assert slow["settle_eps_s"][0] == pytest.approx(0.3 * math.log(5000), abs=1e-3)
    assert line(slow) == (
        HEAD + "in the study's runs: does not hold on J1, J2 (J1: |s| settles at 0 s, |ε| at "
        f"{st} s, T1 + T2 = 1.136 s; J2: |s| settles at 0 s, |ε| at {st} s, T1 + T2 = 1.136 s)."
    )
    assert line(_check(0.1, 1.0)) == (
        HEAD + "in the study's runs: the run (1 s) is shorter than T1 + T2 (1.136, 1.136 s) on "
        "joints J1, J2: the bound cannot be checked there (|ε| settled at 0.852, 0.852 s)."
    )


def test_fixed_time_from_offset_is_reported_where_the_scenario_starts_on_its_reference() -> None:
    r = _seven({P: 0.1, "ftsmc-pp": 0.2, "ftsmc": 0.3})
    r["fixed_time_from_offset"] = {
        "offset_rad": [0.05, -0.05] * 3 + [0.05],
        "duration_s": 3.0,
        "controllers": {"ftsmc": _check(0.3, 3.0)},
    }
    line = _line(claims(r), HEAD)
    assert line.startswith(HEAD + "from an offset of ±0.05 rad on every joint (3 s run): does not")


def test_deviations_are_per_scenario() -> None:
    two = deviations(_two({P: 0.1, "ftsmc": 0.2, "fxtsmc": 0.1}, {P: 1, "ftsmc": 1, "fxtsmc": 1}))
    seven = deviations(_seven({P: 0.1, "ftsmc-pp": 0.2, "ftsmc": 0.3, "pd-gravity": 0.1}))
    for d, here, absent in (
        (
            two,
            ("eq 48 is used exactly as printed", "eq 33 literally, k = 256", "eq 50"),
            ("ETS-MARSE stand-in", "structured"),
        ),
        (
            seven,
            ("ETS-MARSE stand-in", "structured layout", "k = 163"),
            ("eq 48", "eq 50", "eq 49"),
        ),
    ):
        text = "\n".join(d)
        for h in here:
            assert h in text, h
        for a in absent:
            assert a not in text, a
        assert "β4 = 0.3" in text and "Γ_i = β4_i / ⟨‖φ_(i)‖²⟩" in text  # normalised rate
        assert "δ = 0.05" in text  # the continuation
    only_pd = deviations(_two({"pd-gravity": 0.1}, {"pd-gravity": 1.0}))
    assert not any("β4" in x or "δ =" in x or "reading (b)" in x for x in only_pd)


def test_model_information_follows_what_the_scenario_did() -> None:
    seven = model_information(_seven({P: 0.1, "ftsmc": 0.3}), SCENARIOS["seed-7dof"])
    ours = _line(seven, f"`{P}`")
    assert "ridge-fitted offline to N = −Cq̇ − G − F of `ets-marse`" in ours
    assert "carries friction, which the FTSMC variants do not get" in ours
    assert "unknown to every controller" in seven[0]
    assert "(no F)." in _line(seven, "`ftsmc`")
    two = model_information(
        _two({P: 0.1, "ftsmc": 0.2}, {P: 1.0, "ftsmc": 1.0}), SCENARIOS["seed-2dof"]
    )
    assert "cold-started (Ŵ = 0)" in _line(two, f"`{P}`")
    assert "this arm's model has no friction: F = 0" in _line(two, "`ftsmc`")
    assert "also the simulated plant" in two[0]


def test_write_report_writes_the_verdicts(tmp_path: Path) -> None:
    r = _seven({P: 0.25, "ftsmc-pp": 0.2, "ftsmc": 0.3}, cart=0.02)
    r["controllers"]["ftsmc"]["fixed_time_check"] = _check(0.1, 1.0)
    md = write_report(SCENARIOS["seed-7dof"], r, [], tmp_path).read_text()
    assert "by IAE) does not reproduce: here ftsmc-pp < rbf-ftsmc-pp < ftsmc." in md
    assert "the claim does not reproduce in this simulation." in md
    assert "the bound cannot be checked there" in md
    assert (
        "| `ftsmc` | in the study's runs | J1 | 0 | 0.852 | 1.1 | 0.0353 | 1.136 | unchecked |"
        in md
    )


def test_the_added_laws_are_declared_where_they_run() -> None:
    h, dob = "rbf-ftsmc-pp-hardened", "computed-torque-dob"
    names = (P, h, dob)
    r = _two(dict.fromkeys(names, 0.1), dict.fromkeys(names, 1.0))
    text = "\n".join(deviations(r))
    assert (
        f"`{h}` is not the paper's law: the proposed law with declared deviations (a slower "
        "eq 44, β4 = 0.03; ė low-passed at 25 Hz inside the law; τ saturated inside the law at "
        "(500, 500) N·m, eq 44 held still while saturated; the band-edge gain bounded: the "
        "transform continued linearly past |e/φ| = 1 − δ with δ = 0.5 (the paper's law: 0.05))"
    ) in text
    assert f"δ = 0.05 for `{P}`; δ = 0.5 for `{h}`" in text  # the continuation, per law
    assert f"`{dob}` is not in the paper" in text
    assert f"β4 = 0.3 (`{P}`), 0.03 (`{h}`)" in text
    info = model_information(r, SCENARIOS["seed-2dof"])
    assert "disturbance observer's estimate d̂" in _line(info, f"`{dob}`")
    assert "an RBF (k = 256, full layout)" in _line(info, f"`{h}`")
    plain = "\n".join(deviations(_two({P: 0.1}, {P: 1.0})))
    assert "is not the paper's law" not in plain and "is not in the paper" not in plain
