"""``bench_link``: its exercise and law are control's, and its figures are sane."""

from __future__ import annotations

import numpy as np

from control.gains import default_gains
from control.trajectories import make_exercise
from plant import load_robot
from plant.link.bench import KD, KP, bench_link, elbow_reference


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
    out = bench_link(seconds=1.0)
    print(f"\nbench_link(1 s): {out}")
    for key in ("rtt_p50_us", "rtt_p99_us", "rate_hz", "iae_link", "iae_inprocess"):
        assert key in out
    assert 0 < out["rtt_p50_us"] <= out["rtt_p99_us"] < 5000  # type: ignore[operator]
    assert 900 < out["rate_hz"] < 1100  # type: ignore[operator]
    link, inproc = np.array(out["iae_link"]), np.array(out["iae_inprocess"])
    assert link.shape == inproc.shape == (7,)
    # the same exercise and law: the link adds delay, not a different result
    assert np.all(link < inproc * 2 + 1e-3) and np.all(inproc < link * 2 + 1e-3)


def test_the_cli_subcommand_registers_with_the_emulator_flags() -> None:
    import argparse

    from plant.link.cli import register, run_emulator

    parser = argparse.ArgumentParser(prog="exorehab")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["emulator", "--port", "0", "--drop", "0.05", "--delay-ms", "2"])
    assert args.func is run_emulator
    assert (args.port, args.drop, args.delay_ms, args.patient_height) == (0, 0.05, 2.0, 1.75)
