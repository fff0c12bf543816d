"""The one tuning procedure (app/tuning.py): same budget, space, objective and
constraints for every law; seeded; the chosen gains are the best admissible trial."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from app.cli import main
from app.studies import SCENARIOS, run_controller
from app.tuning import SCALE_RANGE, SEARCH_SPACE, TUNE_GROUPS, _scaled, tune, tune_all
from control.controllers import CONTROLLER_NAMES
from control.gains import default_gains

# the 2-DoF study, cut to 1 s: the step from the offset and the first cycle of τp
SHORT = dataclasses.replace(SCENARIOS["seed-2dof"], duration=1.0)


def test_every_law_has_a_search_space_with_its_defaults_at_the_centre() -> None:
    assert set(TUNE_GROUPS) == set(CONTROLLER_NAMES) == set(SEARCH_SPACE)
    lo, hi = SCALE_RANGE
    assert math.sqrt(lo * hi) == pytest.approx(1.0) and hi / lo >= 4  # defaults well inside
    for name, (group_a, group_b) in TUNE_GROUPS.items():
        base = default_gains(name, 2)
        assert _scaled(base, name, 1.0, 1.0) == base
        g = _scaled(base, name, lo, hi)
        for f in dataclasses.fields(base):  # type: ignore[arg-type]
            want = np.asarray(getattr(base, f.name))
            if f.name in group_a:
                want = want * lo
            elif f.name in group_b:
                want = want * hi
            assert np.array_equal(np.asarray(getattr(g, f.name)), want), (name, f.name)


def _admissible(metrics: dict, scn) -> bool:
    return (
        bool(metrics["finite"])
        and max(metrics["max_abs_torque"]) <= min(scn.tune_torque_max)
        and max(metrics["chattering"]) <= scn.tune_chatter_max
    )


def test_tuning_keeps_the_least_iae_admissible_trial() -> None:
    gains, info = tune(SHORT, "computed-torque", trials=5, seed=3)
    trials = info["trials"]
    assert info["n_trials"] == len(trials) == 5
    assert (trials[0]["scale_a"], trials[0]["scale_b"]) == (1.0, 1.0)  # the defaults first
    lo, hi = SCALE_RANGE
    assert all(lo <= t[k] <= hi for t in trials for k in ("scale_a", "scale_b"))
    ok = [t for t in trials if t["admissible"]]
    assert trials[0]["admissible"], "computed-torque's defaults are admissible here"
    best = min(ok, key=lambda t: t["iae_total"])
    assert info["best"]["trial"] == best["trial"] and info["admissible"] == len(ok)
    assert best["iae_total"] <= trials[0]["iae_total"]  # never worse than the defaults
    rerun = run_controller(SHORT, "computed-torque", gains)
    assert sum(rerun.metrics["iae"]) == pytest.approx(best["iae_total"], rel=1e-12)
    assert _admissible(rerun.metrics, SHORT)
    # every trial's admissibility is what its own numbers say
    for t in trials:
        assert t["admissible"] == (
            t["finite"]
            and max(t["max_abs_torque"]) <= 200.0
            and max(t["chattering"]) <= SHORT.tune_chatter_max
        )


def test_a_law_whose_defaults_break_the_torque_ceiling_is_not_kept_at_them() -> None:
    """pd-gravity's defaults peak above 200 N·m on the 2-DoF step: the defaults trial
    is inadmissible and never chosen; whatever is chosen keeps under the ceiling."""
    gains, info = tune(SHORT, "pd-gravity", trials=12, seed=0)
    first = info["trials"][0]
    assert max(first["max_abs_torque"]) > 200.0 and not first["admissible"]
    assert info["best"] is not None, "12 trials found no gains under the ceiling"
    assert info["best"]["trial"] != 0
    rerun = run_controller(SHORT, "pd-gravity", gains)
    assert _admissible(rerun.metrics, SHORT)


def test_a_trial_outside_a_gains_valid_range_is_inadmissible_not_a_crash(monkeypatch) -> None:
    """A scale that takes a gain past its declared range (here: a space up to ×10⁴) is
    recorded as an inadmissible trial with the reason, never run and never chosen; the
    study goes on (on seed-7dof, ×3.6 on K took J7 past 2/dt and ended the study)."""
    import app.tuning as T
    from control.base import InvalidGain

    monkeypatch.setattr(T, "SCALE_RANGE", (0.25, 1e4))
    _, info = tune(SHORT, "computed-torque", trials=6, seed=1)
    bad = [t for t in info["trials"] if "invalid" in t]
    assert bad, "no trial left the valid range: the test does not test it"
    base = default_gains("computed-torque", 2)
    for t in bad:
        assert not t["admissible"] and "must be in" in t["invalid"]
        with pytest.raises(InvalidGain):
            _scaled(base, "computed-torque", t["scale_a"], t["scale_b"])
    assert info["best"] is not None and "invalid" not in info["trials"][info["best"]["trial"]]
    assert info["constraints"]["gains_in_range"] is True


def test_the_search_is_seeded() -> None:
    a = tune(SHORT, "nftsmc", trials=3, seed=5)[1]["trials"]
    b = tune(SHORT, "nftsmc", trials=3, seed=5)[1]["trials"]
    c = tune(SHORT, "nftsmc", trials=3, seed=6)[1]["trials"]
    assert a == b
    assert [(t["scale_a"], t["scale_b"]) for t in a[1:]] != [
        (t["scale_a"], t["scale_b"]) for t in c[1:]
    ]


def test_bad_budgets_are_refused() -> None:
    with pytest.raises(ValueError, match="trials must be >= 1"):
        tune(SHORT, "pd-gravity", trials=0)
    with pytest.raises(SystemExit, match="--trials must be at least 1"):
        main(["compare", "--scenario", "seed-2dof", "--out", "/nonexistent", "--tune",
              "--trials", "0", "--quiet"])  # fmt: skip


def test_laws_tuned_in_parallel_match_the_serial_tuning() -> None:
    names = ("computed-torque", "pd-gravity")
    serial = tune_all(SHORT, names, trials=3, seed=1, workers=1)
    parallel = tune_all(SHORT, names, trials=3, seed=1, workers=2)
    for n in names:
        assert json.dumps(serial[n][1]) == json.dumps(parallel[n][1])
        assert serial[n][0] == parallel[n][0]


def test_compare_tune_records_one_procedure_for_every_law(tmp_path, monkeypatch) -> None:
    scn = dataclasses.replace(SHORT, controllers=("computed-torque", "fxtsmc"), duration=0.5)
    monkeypatch.setitem(SCENARIOS, "seed-2dof", scn)
    out = tmp_path / "tuned"
    main(["compare", "--scenario", "seed-2dof", "--out", str(out), "--tune", "--trials", "2",
          "--workers", "1", "--quiet"])  # fmt: skip
    results = json.loads((out / "results.json").read_text())
    tuning = results["tuning"]
    assert set(tuning) == {"computed-torque", "fxtsmc"} and results["tuned"] is True
    for name, rec in tuning.items():
        assert rec["n_trials"] == 2 and len(rec["trials"]) == 2
        assert rec["sampler"].startswith("optuna.samplers.TPESampler")
        assert rec["constraints"]["torque_ceiling_nm"] == [200.0, 200.0]
        assert rec["search_space"] == json.loads(json.dumps(SEARCH_SPACE[name]))
        if rec["best"] is not None:  # the study's run is the chosen trial's
            iae = sum(results["controllers"][name]["iae"])
            assert iae == pytest.approx(rec["best"]["iae_total"], rel=1e-12)
    # the report's tuning table: a row per law, its numbers those of results.json
    report = (out / "report.md").read_text()
    assert "## Tuning" in report and "grid" not in report
    for name, rec in tuning.items():
        groups = ", ".join(SEARCH_SPACE[name]["scale_a"])
        (row,) = [x for x in report.splitlines() if x.startswith(f"| `{name}` | {groups};")]
        assert f"| {rec['admissible']} of 2 |" in row
        best = rec["best"]
        want = f"×{best['scale_a']:.3g}, ×{best['scale_b']:.3g}" if best else "none admissible"
        assert want in row


def test_compare_runs_the_laws_asked_for_and_refuses_unknown_ones(tmp_path, monkeypatch) -> None:
    scn = dataclasses.replace(SHORT, duration=0.3)
    monkeypatch.setitem(SCENARIOS, "seed-2dof", scn)
    out = tmp_path / "chosen"
    main(["compare", "--scenario", "seed-2dof", "--out", str(out), "--quiet",
          "--controllers", "computed-torque-dob,pd-gravity"])  # fmt: skip
    results = json.loads((out / "results.json").read_text())
    assert list(results["controllers"]) == ["computed-torque-dob", "pd-gravity"]
    for bad in ("pd-gravity,no-such-law", "pd-gravity,pd-gravity", ","):
        with pytest.raises(SystemExit, match="controllers must be distinct names"):
            main(["compare", "--scenario", "seed-2dof", "--out", str(tmp_path / "x"),
                  "--quiet", "--controllers", bad])  # fmt: skip
