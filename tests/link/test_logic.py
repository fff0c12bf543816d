"""The target's watchdog, enable and latch logic on a fake clock: no wall-clock windows.

The emulator is driven one datagram (:meth:`Emulator.handle`) and one period
(:meth:`Emulator.tick`) at a time while the test sets the clock, so "brakes 9.7 ms
after the last command, not at 8.7 ms" is exact here whatever the machine is doing.
The real-time figures (how late a real 1 kHz loop brakes on this machine) are the
bench's (``exorehab bench --only link``: ``watchdog_brake_ms``). The property tests run
with ``deadline=None``: hypothesis's default per-example deadline is a wall-clock window.
"""

from __future__ import annotations

import argparse
import socket
from collections.abc import Iterator

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant import Lifecycle
from plant.link import protocol as P
from plant.link.emulator import WATCHDOG_S, Emulator, parse_cpus, watchdog_due
from plant.link.hardware import is_stale

from .conftest import WAIT_S, FakeClock

DT = 1e-3
Q0 = [0.0, 0.3, 0.0, 0.8, 0.0, 0.0, 0.0]


class Rig:
    """An emulator on a fake clock (target time = ``clk.t``) and its host's socket."""

    def __init__(self, **kw: object) -> None:
        self.clk = FakeClock(0.0)
        self.emu = Emulator(clock=self.clk, q0=Q0, **kw)  # type: ignore[arg-type]
        self.host = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.host.bind(("127.0.0.1", 0))
        self.addr = self.host.getsockname()
        self.seq = 0
        self.emu.handle(P.encode_hello(0, 0.0, 1), self.addr)
        assert self.emu.host_addr == self.addr

    def send(
        self,
        mode: int = P.Mode.TORQUE,
        tau: float = 0.0,
        flags: int = 0,
        enable_id: int = 7,
        seq: int | None = None,
        addr: object = None,
    ) -> None:
        if seq is None:
            seq = self.seq
            self.seq += 1
        data = P.encode_command(seq, 0.0, np.full(7, tau), mode, flags, seq, enable_id)
        self.emu.handle(data, addr or self.addr)

    def enable(self, enable_id: int = 7) -> None:
        self.send(P.Mode.HOLD, flags=P.Flag.ENABLE_REQUEST, enable_id=enable_id)

    def tick_at(self, t: float) -> None:
        self.clk.t = t
        self.emu.tick()

    def state_of_next_tick(self, t: float) -> P.State:
        """Tick at ``t`` and return the STATE that period sent to the host."""
        self.host.setblocking(False)
        while True:  # drain the older ones
            try:
                self.host.recv(4096)
            except BlockingIOError:
                break
        self.host.settimeout(WAIT_S)
        self.tick_at(t)
        body = P.decode(self.host.recv(4096)).body
        assert isinstance(body, P.State)
        return body

    def close(self) -> None:
        self.emu.close()
        self.host.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


def _run_enabled(rig: Rig, periods: int, phase: float = 3e-4) -> float:
    """Enable, then ``periods`` periods: a tick at k ms, a torque command ``phase``
    later. Returns the time of the last command."""
    rig.clk.t = phase
    rig.enable()
    t = phase
    for k in range(1, periods + 1):
        rig.tick_at(k * DT)
        t = k * DT + phase
        rig.clk.t = t
        rig.send()
    return t


# ---------------------------------------------------------------- the rule itself
def test_the_default_watchdog_is_10_ms() -> None:
    assert WATCHDOG_S == 0.010


@settings(deadline=None)
@given(
    dt=st.floats(1e-4, 2e-2),
    periods=st.integers(1, 100),
    phase=st.floats(0.0, 1.0, exclude_max=True),
    t0=st.floats(0.0, 1e4),
)
def test_with_periods_on_time_the_rule_fires_at_the_last_period_before_the_limit(
    dt: float, periods: int, phase: float, t0: float
) -> None:
    w = periods * dt
    c = t0 + phase * dt  # the command arrived between two periods
    ticks = [t0 + k * dt for k in range(1, periods + 3)]
    due = [watchdog_due(t, c, dt, w) for t in ticks]
    assert any(due)
    first = due.index(True)
    assert all(due[first:])  # once due, due: it latches by being checked every period
    eps = 1e-9 * max(1.0, t0)
    gap = ticks[first] - c
    assert w - dt - eps <= gap < w + eps  # never before W - dt, never a period late


def test_after_a_stall_of_the_target_the_rule_fires_at_the_first_period() -> None:
    assert not watchdog_due(0.0085, 0.0, DT, 0.010)  # 9.5 ms: the next would be 10.5
    assert watchdog_due(0.0091, 0.0, DT, 0.010)
    assert watchdog_due(0.5, 0.0, DT, 0.010)  # a 500 ms stall: at once


def test_the_host_stale_rule_is_strictly_more_than_the_limit() -> None:
    assert not is_stale(0.010, 0.0, 0.010)  # exactly the limit: still fresh
    assert is_stale(0.010 + 1e-9, 0.0, 0.010)
    assert is_stale(0.0, -np.inf, 0.010)  # never a state: stale
    assert not is_stale(5.0, 5.0, 0.001)


@settings(deadline=None)
@given(last=st.integers(0, 0xFFFFFFFF), d=st.integers(1, (1 << 31) - 1))
def test_seq_ahead_wraps_and_tells_newer_from_older(last: int, d: int) -> None:
    assert P.seq_ahead((last + d) & 0xFFFFFFFF, last) == d
    assert P.seq_ahead((last - d) & 0xFFFFFFFF, last) == 0  # older (reordered)
    assert P.seq_ahead(last, last) == 0  # duplicate


# ---------------------------------------------------------------- the emulator on it
def test_the_target_brakes_at_the_last_period_before_10_ms_without_a_command(rig: Rig) -> None:
    emu = rig.emu
    c = _run_enabled(rig, 5)  # the last command at 5.3 ms
    assert emu.enabled and emu.sim.lifecycle is Lifecycle.ACTIVE
    for k in range(6, 15):  # up to 14 ms: 8.7 ms since the command, the next would be 9.7
        rig.tick_at(k * DT)
        assert emu.enabled, f"braked early, at {k} ms"
    st = rig.state_of_next_tick(15 * DT)  # 9.7 ms since, the next would be 10.7: brake now
    assert not emu.enabled and emu.latched
    assert emu.brake_t == pytest.approx(15 * DT) and emu.faults & P.Fault.WATCHDOG
    assert emu.brake_t - c == pytest.approx(9.7e-3)
    assert emu.c["watchdog_trips"] == 1
    # what the host is told, in that period's state
    assert not st.status & P.Status.ENABLED
    assert st.status & P.Status.BRAKE and st.status & P.Status.LATCHED
    assert st.faults & P.Fault.WATCHDOG and st.brake_t == pytest.approx(15 * DT)
    assert st.last_cmd_rx_t == pytest.approx(c)


def test_commands_every_period_never_trip_the_watchdog(rig: Rig) -> None:
    _run_enabled(rig, 3000)
    assert rig.emu.enabled and rig.emu.c["watchdog_trips"] == 0


def test_commands_just_inside_the_limit_never_trip_it(rig: Rig) -> None:
    """A command every 9 periods (the next check would be 9.7 ms after): no brake."""
    emu = rig.emu
    c = _run_enabled(rig, 1)
    for k in range(2, 2000):
        rig.tick_at(k * DT)
        if k % 9 == 0:
            c = k * DT + 3e-4
            rig.clk.t = c
            rig.send()
    assert emu.enabled and emu.c["watchdog_trips"] == 0
    assert emu.last_cmd_rx_t == pytest.approx(c)


def test_a_stall_of_the_target_brakes_at_the_first_period_after_it(rig: Rig) -> None:
    emu = rig.emu
    _run_enabled(rig, 5)
    rig.tick_at(6 * DT)
    assert emu.enabled
    rig.tick_at(36 * DT)  # the target's own loop was stalled 30 ms
    assert not emu.enabled and emu.brake_t == pytest.approx(36 * DT)
    assert emu.faults & P.Fault.WATCHDOG


@pytest.mark.parametrize("bad", ["duplicate", "older", "other_epoch", "other_peer", "no_id"])
def test_commands_that_do_not_count_do_not_feed_the_watchdog(rig: Rig, bad: str) -> None:
    """Arriving every period, yet the target brakes exactly as if the host were silent."""
    emu = rig.emu
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    c = _run_enabled(rig, 5)
    last_seq = rig.seq - 1
    for k in range(6, 16):
        rig.tick_at(k * DT)
        if k == 14:
            assert emu.enabled, "braked early"
        rig.clk.t = k * DT + 3e-4
        if bad == "duplicate":
            rig.send(seq=last_seq)
        elif bad == "older":
            rig.send(seq=last_seq - 3)
        elif bad == "other_epoch":
            rig.send(enable_id=8)
        elif bad == "other_peer":
            rig.send(addr=other.getsockname())
        else:
            rig.send(enable_id=0)
    other.close()
    assert not emu.enabled and emu.faults & P.Fault.WATCHDOG
    assert emu.brake_t == pytest.approx(15 * DT) and emu.last_cmd_rx_t == pytest.approx(c)


def test_after_the_brake_old_commands_get_no_motion_and_only_a_new_enable_clears_it(
    rig: Rig,
) -> None:
    emu = rig.emu
    _run_enabled(rig, 5)
    rig.tick_at(20 * DT)
    assert not emu.enabled and emu.latched
    q = emu.sim.q.copy()
    for k in range(21, 121):  # the host comes back and just resumes its torque commands
        rig.clk.t = k * DT - 5e-4
        rig.send(tau=5.0)
        rig.tick_at(k * DT)
    assert not emu.enabled and emu.latched and emu.c["ignored_cmds"] == 100
    np.testing.assert_array_equal(emu.sim.q, q)  # braked: the arm did not move
    rig.enable(7)  # the same enable id again: refused
    rig.tick_at(121 * DT)
    assert not emu.enabled and emu.c["enable_refused"] == 1
    rig.clk.t = 121.5 * DT
    rig.enable(9)  # a fresh id: enabled, latch and faults cleared, brake still on (HOLD)
    st = rig.state_of_next_tick(122 * DT)
    assert emu.enabled and not emu.latched and emu.faults == 0 and emu.active_id == 9
    assert st.status & P.Status.ENABLED and st.status & P.Status.BRAKE
    assert st.brake_t == -1.0 and st.enable_id == 9
    np.testing.assert_array_equal(emu.sim.q, q)  # HOLD: still not moving
    rig.clk.t = 122.5 * DT
    rig.send(enable_id=9)  # the first torque releases the brake
    st = rig.state_of_next_tick(123 * DT)
    assert not st.status & P.Status.BRAKE and emu.sim.lifecycle is Lifecycle.ACTIVE


def test_disable_brakes_at_once(rig: Rig) -> None:
    emu = rig.emu
    _run_enabled(rig, 5)
    rig.clk.t = 5.5 * DT
    rig.send(P.Mode.DISABLE)
    assert not emu.enabled and emu.latched and emu.faults == P.Fault.HOST_DISABLE
    assert emu.brake_t == pytest.approx(5.5 * DT)  # in the handler, not at the next period


def test_a_new_host_brakes_an_enabled_target(rig: Rig) -> None:
    emu = rig.emu
    _run_enabled(rig, 5)
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    rig.clk.t = 5.6 * DT
    addr = other.getsockname()
    emu.handle(P.encode_hello(0, 0.0, 2), addr)
    other.close()
    assert not emu.enabled and emu.latched and emu.faults & P.Fault.HOST_DISABLE
    assert emu.host_addr == addr


def test_estop_brakes_blocks_enable_and_stays_latched_after_release(rig: Rig) -> None:
    emu = rig.emu
    _run_enabled(rig, 5)
    rig.clk.t = 5.5 * DT
    emu._set_estop(True)
    assert not emu.enabled and emu.latched and emu.faults & P.Fault.ESTOP
    rig.enable(10)
    assert not emu.enabled and emu.c["enable_refused"] == 1
    st = rig.state_of_next_tick(6 * DT)
    assert st.status & P.Status.ESTOP
    emu._set_estop(False)
    rig.tick_at(7 * DT)
    assert emu.latched and not emu.enabled  # released, still latched
    rig.clk.t = 7.5 * DT
    rig.enable(11)
    assert emu.enabled and not emu.latched


def test_a_non_finite_torque_never_reaches_the_motors(rig: Rig) -> None:
    emu = rig.emu
    _run_enabled(rig, 2)
    rig.clk.t = 2.5 * DT
    rig.send(tau=float("nan"))
    assert emu.mode == P.Mode.HOLD and emu.c["nonfinite_cmds"] == 1
    assert np.isfinite(emu.tau).all()
    rig.tick_at(3 * DT)
    assert emu.enabled and emu.sim.lifecycle is not Lifecycle.ACTIVE  # HOLD: brakes on


def test_the_target_watchdog_is_configurable() -> None:
    r = Rig(watchdog_s=0.5)
    try:
        c = _run_enabled(r, 5)
        for k in range(6, 505):  # the next check at 505 ms would be 500.7 ms after
            r.tick_at(k * DT)
        assert r.emu.enabled
        r.tick_at(505 * DT)
        assert not r.emu.enabled and r.emu.brake_t - c == pytest.approx(0.4997)
    finally:
        r.close()


@pytest.mark.parametrize(
    ("text", "cpus"), [("0", {0}), ("1,3", {1, 3}), ("0,2-4", {0, 2, 3, 4}), (" 2 - 3 ", {2, 3})]
)
def test_the_emulator_cpu_list_parses(text: str, cpus: set[int]) -> None:
    assert parse_cpus(text) == cpus


@pytest.mark.parametrize("text", ["", "a", "1,,2", "-1", "3-x"])
def test_a_bad_emulator_cpu_list_is_refused_in_words(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError, match="CPUs as 0 or 0,2-3"):
        parse_cpus(text)
