"""``exorehab bench --only soak``: it runs (K = 1, a few seconds), reports every key with
its type, and counts its e-stop. Real-time figures are the bench's to measure, never
asserted here; the cause rule and the e-stop alignment are tested on made-up data."""

from __future__ import annotations

import pytest

from app.bench import SECTIONS
from app.bench_soak import bench_soak, classify, estop_latency

NUM = (int, float)


def test_the_soak_is_a_bench_section() -> None:
    assert "soak" in SECTIONS


def test_estop_latency_puts_the_session_clock_on_the_estop_event() -> None:
    rows = [
        (1.99, "running", [1.0] * 7),
        (2.00, "running", [0.5] * 7),  # before the e-stop's session_t
        (2.01, "stopped", [0.0] * 7),
        (2.02, "stopped", [0.0] * 7),
    ]
    # sent at 100.000 s; the runtime journalled the e-stop at 100.012 s, session_t 2.004:
    # the row at 2.01 is 6 ms later on the session clock, so at 100.018 s
    ms, t_row = estop_latency(100.0, 100.012, 2.004, rows)  # type: ignore[misc]
    assert t_row == 2.01 and ms == pytest.approx(18.0, abs=1e-6)
    assert estop_latency(100.0, 100.012, 3.0, rows) is None  # no braked row after it


def test_the_cause_rule() -> None:
    at = 1000.0
    stalls = [(999.0, 25_000.0, 25), (999.5, 800.0, 0)]  # a 25 ms stall 1 s before
    cause, ev = classify("the control loop stalled for 28 ms", at, stalls)
    assert cause == "host" and ev["baseline_worst_ms"] == 25.0  # ≥ 80 % of 28 ms
    assert classify("the control loop stalled for 40 ms", at, stalls)[0] == "software"
    assert classify("the control loop stalled for 28 ms", at + 5, stalls)[0] == "software"
    assert classify("the control loop missed 30 periods within one second", at, stalls)[0] == (
        "host"
    )
    assert classify("the control loop missed 60 periods within one second", at, stalls)[0] == (
        "software"
    )
    assert classify("J4 moving at 95°/s exceeds 90°/s", at, stalls)[0] == "software"
    big = [(999.7, 450_000.0, 450)]
    reason = "the control runtime stopped answering (heartbeat lost)"
    assert classify(reason, at, big)[0] == "host"
    assert classify(reason, at, stalls)[0] == "software"


def test_bench_soak_runs_and_reports_every_key() -> None:
    out = bench_soak(
        sessions=1, seconds=5.0, streams=4, rest_per_s=5.0, body_mb=2.0, body_every_s=2.0
    )
    print(f"\nbench_soak(1 × 5 s): {out}")
    assert out["sessions"] == 1
    assert isinstance(out["completed"], int) and 0 <= out["completed"] <= 1
    assert isinstance(out["faults"], list)
    for f in out["faults"]:
        assert isinstance(f["session"], int) and isinstance(f["reason"], str)
        assert f["cause"] in ("software", "host", "injected")
    # the e-stop: pressed, answered, found in the telemetry, listed as injected
    assert out["estops"] == 1
    assert [f["cause"] for f in out["faults"]].count("injected") == 1
    assert set(out["estop_ms"]) == {"p50", "p99", "max"}
    assert all(isinstance(out["estop_ms"][k], float) for k in ("p50", "p99", "max"))
    press = out["per_session"][0]["estop"]
    assert press["status"] == 200 and press["state"] == "stopped" and press["latched"] is True
    assert isinstance(press["answer_ms"], float) and isinstance(press["receipt_ms"], float)
    assert out["per_session"][0]["runs"] >= 2  # re-armed and started again
    loop = out["loop"]
    for key in ("lateness_p99_us", "lateness_max_us", "missed_per_s", "own_cost_us"):
        assert isinstance(loop[key], NUM) and loop[key] >= 0, key
    hb = out["host_baseline"]
    assert isinstance(hb["bare_loop_max_us"], float) and hb["bare_loop_max_us"] >= 0
    assert isinstance(hb["timeline"], list)
    web = out["load"]["web"]
    assert sum(web["body"].values()) >= 1  # the big body went at least once (413 or reset)
    assert web["rest_total"] >= 1 and out["load"]["streams"]["opened"] >= 1
