"""``bench_link``: its exercise and law are control's, and it reports every figure."""

from __future__ import annotations

import numpy as np

from control.gains import default_gains
from control.trajectories import make_exercise
from plant import load_robot
from plant.link.bench import FIGURES, KD, KP, bench_link, elbow_reference


def test_the_bench_exercise_is_the_first_half_of_elbow_flexion() -> None:
    traj = make_exercise("elbow-flexion", load_robot("ets-marse"))
    for t in np.linspace(0.0, 5.0, 23):
        q, qd = elbow_reference(float(t), 5.0)
        ref = traj.sample(float(t))
        np.testing.assert_allclose(q, ref.q, atol=1e-12)
        np.testing.assert_allclose(qd, ref.qd, atol=1e-9)


def test_the_bench_law_has_the_pd_gravity_default_gains() -> None:
    g = default_gains("pd-gravity", 7)
    np.testing.assert_array_equal(np.asarray(g.kp), KP)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(np.asarray(g.kd), KD)  # type: ignore[attr-defined]


def test_bench_link_runs_and_reports_every_figure() -> None:
    """The bench runs and reports every figure, with sane types. Not whether the
    real-time figures are good: that is what the bench is for, on the machine it runs
    on. This run has a tolerant watchdog and stale limit (500 ms, not 10), so a host
    stall cannot brake it (a CI run once failed here on a VM stall); what is asserted
    of the watchdog and stale figures is only the rule's lower bound, which no stall
    can break (a stall only makes them later)."""
    limit_ms = 500.0
    out = bench_link(seconds=1.0, watchdog_ms=limit_ms, stale_ms=limit_ms)
    print(f"\nbench_link(1 s, tolerant): {out}")
    assert tuple(out) == FIGURES
    assert out["faults"] == []  # with 500 ms limits: nothing braked or went stale
    assert out["cycles"] == 1000
    for key in ("rtt_p50_us", "rtt_p99_us", "rtt_total_p50_us"):
        assert isinstance(out[key], float) and out[key] > 0, key  # type: ignore[operator]
    assert out["rtt_p50_us"] <= out["rtt_p99_us"]  # type: ignore[operator]
    for key in ("rate_hz", "tx_hz"):
        assert isinstance(out[key], float) and out[key] > 0, key  # type: ignore[operator]
    assert isinstance(out["gaps"], int) and out["gaps"] >= 0
    assert isinstance(out["host_realtime"], bool) and isinstance(out["target_realtime"], bool)
    for key in ("iae_link", "iae_inprocess"):
        v = np.array(out[key])
        assert v.shape == (7,) and np.all(np.isfinite(v)) and np.all(v >= 0), key
    for key in ("err_max_link_rad", "err_max_inprocess_rad"):
        assert isinstance(out[key], float) and out[key] >= 0, key  # type: ignore[operator]
    assert out["watchdog_ms"] == out["stale_ms"] == limit_ms
    brake, stop_brake, kill = (
        out["watchdog_brake_ms"], out["host_stop_to_brake_ms"], out["kill_detect_ms"]
    )  # fmt: skip
    assert isinstance(brake, float) and isinstance(stop_brake, float)
    assert isinstance(kill, float) and kill > 0
    assert brake >= limit_ms - 1.0 - 1e-6  # the target's rule: never before W - dt


def test_the_cli_subcommand_registers_with_the_emulator_flags() -> None:
    import argparse

    from plant.link.cli import register, run_emulator

    parser = argparse.ArgumentParser(prog="exorehab")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["emulator", "--port", "0", "--drop", "0.05", "--delay-ms", "2"])
    assert args.func is run_emulator
    assert (args.port, args.drop, args.delay_ms, args.patient_height) == (0, 0.05, 2.0, 1.75)
