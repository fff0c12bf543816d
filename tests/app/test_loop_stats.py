"""The loop's own health figures: lateness against each cycle's own deadline (overruns
included), its own cost per period, missed periods, and the rate over the last second.

All on injected clocks: a script of wake-ups and work times, no wall clock.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.runner import ControlLoop, LogHistogram, LoopStats
from control.base import RefSample
from plant import PatientProfile, SimConfig, SimulatedPlant

from .conftest import FnRef, PDGravity

Q0 = np.radians([0.0, 40.0, 0.0, 60.0, 0.0, 0.0, 0.0])
DT = 1e-3


class ScriptClock:
    """Time moves only when told: ``work`` [s] is added to each cycle's work (the time
    between its wake-up and the end of its work), ``oversleep`` [s] to a wake-up."""

    def __init__(self) -> None:
        self.t = 0.0
        self.work: list[float] = []  # consumed one per cycle, default 0
        self.oversleep: list[float] = []

    def now(self) -> float:
        return self.t

    def wait_until(self, deadline: float) -> float:
        self.t = max(self.t, deadline) + (self.oversleep.pop(0) if self.oversleep else 0.0)
        return self.t


class WorkingRef(FnRef):
    """A reference whose ``update`` advances the clock by the cycle's scripted work."""

    def __init__(self, clock: ScriptClock) -> None:
        fixed = RefSample(Q0, np.zeros(7), np.zeros(7))
        super().__init__(lambda t, s: fixed)
        self.clock = clock

    def update(self, t, dt, state):  # type: ignore[no-untyped-def]
        if self.clock.work:
            self.clock.t += self.clock.work.pop(0)
        return super().update(t, dt, state)


@pytest.fixture
def rig(ets):  # type: ignore[no-untyped-def]
    clock = ScriptClock()
    plant = SimulatedPlant(ets, SimConfig(), PatientProfile(), q0=Q0)
    loop = ControlLoop(plant, PDGravity(ets), WorkingRef(clock), clock=clock, keep_lateness=True)
    loop.start()
    return loop, clock


def test_an_overrun_is_one_late_cycle_against_its_own_deadline(rig) -> None:  # type: ignore[no-untyped-def]
    loop, clock = rig
    clock.work = [1e-4, 7.5e-3, 1e-4, 1e-4]  # the second cycle's work stalls 7.5 ms
    for _ in range(4):
        loop.cycle()
    st = loop.stats
    # cycle 2 was due at 1 ms and its work ended at 8.5 ms: 7.5 ms late, not 0
    assert st.lateness == pytest.approx([0.0, 7.5e-3, 0.0, 0.0], abs=1e-9)
    assert st.missed == 7  # the slots at 2..8 ms are skipped (and still counted)
    h = st.health(DT)
    assert h["lateness_max_us"] == pytest.approx(7500.0, abs=0.1)
    assert h["missed_deadlines"] == 7 and h["cycles"] == 4
    # the loop's own cost: wake-up to the end of its work, the stall included
    assert h["own_cost_max_us"] == pytest.approx(7500.0, abs=0.1)
    assert h["own_cost_p50_us"] == pytest.approx(100.0, rel=0.02)


def test_a_late_wake_up_is_its_cycles_lateness(rig) -> None:  # type: ignore[no-untyped-def]
    loop, clock = rig
    clock.oversleep = [3e-4]  # the first wait wakes 0.3 ms late: that is cycle 2
    for _ in range(3):
        loop.cycle()
    assert loop.stats.lateness == pytest.approx([0.0, 3e-4, 0.0], abs=1e-9)
    assert loop.stats.missed == 0


def test_the_stall_still_drives_the_deadline_policy(ets) -> None:  # type: ignore[no-untyped-def]
    from app.safety import FaultCode, Safety, SafetyConfig

    clock = ScriptClock()
    plant = SimulatedPlant(ets, SimConfig(), PatientProfile(), q0=Q0)
    safety = Safety(SafetyConfig.for_robot(ets), ets, DT)
    loop = ControlLoop(plant, PDGravity(ets), WorkingRef(clock), safety=safety, clock=clock)
    loop.start()
    clock.work = [0.0, 0.025]  # a 25 ms stall: over the 20 ms gap
    loop.cycle()
    loop.cycle()
    assert safety.fault is not None and safety.fault.code is FaultCode.DEADLINE
    assert loop.stats.lateness_max_s == pytest.approx(0.025, abs=1e-9)


def test_rate_and_missed_per_second_are_the_last_seconds(rig) -> None:  # type: ignore[no-untyped-def]
    loop, clock = rig
    for _ in range(1500):  # 1.5 s on time
        loop.cycle()
    h = loop.stats.health(DT, clock.now())
    assert h["rate_hz"] == pytest.approx(1000.0, abs=1.0) and h["missed_per_s"] == 0
    clock.work = [0.0] * 100 + [5.5e-3] * 10  # ten 5.5 ms stalls: 50 slots missed
    for _ in range(1000):
        loop.cycle()
    h = loop.stats.health(DT, clock.now())
    assert h["missed_per_s"] == 50
    assert h["rate_hz"] == pytest.approx(950.0, abs=2.0)  # cycles run, not slots
    assert h["missed_deadlines"] == 50
    # a loop that stopped cycling (a braked session) has no rate, not its last one
    assert loop.stats.health(DT, clock.now() + 5.0)["rate_hz"] == 0.0


def test_histogram_percentiles_match_the_samples() -> None:
    rng = np.random.default_rng(3)
    late = np.concatenate([rng.exponential(40e-6, 20000), rng.uniform(1e-3, 30e-3, 300)])
    st = LoopStats()
    st.start(0.0)
    for k, x in enumerate(late):
        st.cycles += 1
        st.record(float(x), 1e-4, k * 1e-3)
    for p in (50, 90, 99, 99.9):
        exact = np.percentile(late, p) * 1e6
        assert st.percentile_us(p) == pytest.approx(exact, rel=1 / 32, abs=1.0)
    h = st.health(1e-3)
    assert h["lateness_max_us"] == pytest.approx(late.max() * 1e6, abs=0.1)
    assert h["lateness_p99_us"] <= h["lateness_max_us"]


def test_histogram_bins_cover_every_value_once() -> None:
    edges = [LogHistogram.value(i) for i in range(LogHistogram.BINS - 1)]
    assert edges == sorted(edges)
    for us in (0.0, 0.4, 1.0, 63.9, 64.0, 65.0, 127.0, 128.0, 1000.0, 7500.0, 1e6, 5e7):
        i = LogHistogram.index(us)
        assert 0 <= i < LogHistogram.BINS
        if us < 2**20:
            assert LogHistogram.value(i) == pytest.approx(us, rel=1 / 64, abs=1.0)
    assert LogHistogram.index(-5.0) == 0
    assert LogHistogram.index(1e9) == LogHistogram.BINS - 1


def test_health_is_cheap_and_the_record_is_constant_size() -> None:
    """Status is built ~30 times a second: O(bins), not O(run length)."""
    st = LoopStats()
    assert st.late_hist.counts.size == st.cost_hist.counts.size == LogHistogram.BINS < 1000
    for k in range(5000):
        st.cycles += 1
        st.record(1e-5, 1e-4, k * 1e-3)
    assert st.lateness == []  # nothing grows unless asked
