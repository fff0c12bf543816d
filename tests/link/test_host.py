"""``HardwarePlant`` against a scripted fake target (a plain UDP socket on 127.0.0.1):
handshake failures, bad packets, gaps, duplicates and reordering, and the stale and
fault logic on a fake clock.

The plant's clock is a :class:`FakeClock` (frozen unless a test moves it), so the
stale limit, the deadlines and ``fault_t`` are exact whatever the machine is doing;
the sockets only carry the datagrams, and every wait for one is bounded
(:data:`WAIT_S`), never a timing window. How fast a real loop notices a dead target
is the bench's figure (``exorehab bench --only link``: ``kill_detect_ms``).
"""

from __future__ import annotations

import re
import select
import socket
import struct
import threading
import zlib
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from plant import InvalidParameter, JointCommand, Lifecycle, LifecycleError
from plant.link import HardwarePlant, LinkError
from plant.link import protocol as P

from .conftest import WAIT_S, FakeClock

ENABLED = int(P.Status.ENABLED | P.Status.BRAKE)


def _state(seq: int, q: float = 0.0, status: int = 5, enable_id: int = 0, faults: int = 0) -> bytes:
    z = np.zeros(7)
    return P.encode_state(
        seq, seq * 1e-3, np.full(7, q), z, z, np.zeros(3), status, faults, 0, enable_id, -1, -1,
        0, 0,
    )  # fmt: skip


class FakeTarget:
    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(WAIT_S)
        self.port = self.sock.getsockname()[1]
        self.host: Any = None

    def answer_hello(self, make_ack: Callable[[P.Hello, int], bytes], states: bool = True) -> None:
        data, self.host = self.sock.recvfrom(4096)
        f = P.decode(data)
        assert isinstance(f.body, P.Hello)
        self.sock.sendto(make_ack(f.body, f.seq), self.host)
        if states:
            self.sock.sendto(_state(0), self.host)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.host)

    def commands(self, n: int) -> list[P.Command]:
        """The next ``n`` commands the plant sent (bounded wait for each)."""
        out: list[P.Command] = []
        while len(out) < n:
            body = P.decode(self.sock.recvfrom(4096)[0]).body
            if isinstance(body, P.Command):
                out.append(body)
        return out

    def drain(self) -> None:
        self.sock.setblocking(False)
        try:
            while True:
                self.sock.recv(4096)
        except BlockingIOError:
            pass
        finally:
            self.sock.settimeout(WAIT_S)


@pytest.fixture
def target() -> Iterator[FakeTarget]:
    t = FakeTarget()
    yield t
    t.sock.close()


def _ok_ack(h: P.Hello, seq: int) -> bytes:
    return P.encode_hello_ack(seq, 0.0, h.nonce, 1e-3, True, "fake")


def _configure(plant: HardwarePlant, target: FakeTarget, make_ack: Any = _ok_ack) -> None:
    th = threading.Thread(target=target.answer_hello, args=(make_ack,), daemon=True)
    th.start()
    try:
        plant.configure()
    finally:
        th.join(timeout=WAIT_S)


def _plant(target: FakeTarget, clk: FakeClock, **kw: Any) -> HardwarePlant:
    return HardwarePlant("127.0.0.1", target.port, clock=clk, **kw)


def _until(plant: HardwarePlant, pred: Callable[[], bool]) -> None:
    """Read (the fake clock does not move) until ``pred()``, each wait bounded."""
    while True:
        plant.read()
        if pred():
            return
        r, _, _ = select.select([plant.fileno()], [], [], WAIT_S)
        assert r, "the datagram never arrived"


def _activate(plant: HardwarePlant, target: FakeTarget, seq: int = 10) -> int:
    """Activate; the fake target confirms the enable it is asked for. Returns its id."""
    seen: list[int] = []

    def confirm() -> None:
        while True:
            body = P.decode(target.sock.recvfrom(4096)[0]).body
            if isinstance(body, P.Command) and body.flags & P.Flag.ENABLE_REQUEST:
                break
        assert body.mode == P.Mode.HOLD
        seen.append(body.enable_id)
        target.send(_state(seq, status=ENABLED, enable_id=body.enable_id))

    th = threading.Thread(target=confirm, daemon=True)
    th.start()
    plant.activate()
    th.join(timeout=WAIT_S)
    assert plant.lifecycle is Lifecycle.ACTIVE and seen
    return seen[0]


def test_handshake_timeout_is_a_clear_link_error() -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))  # a port nobody answers on (bound, silent)
    port = s.getsockname()[1]
    clk = FakeClock(0.0, step=0.025)  # 25 ms of fake time per look at the clock
    plant = HardwarePlant("127.0.0.1", port, handshake_timeout=0.3, clock=clk)
    with pytest.raises(LinkError, match=rf"127\.0\.0\.1:{port}.*no answer within 0\.3 s") as e:
        plant.configure()
    assert e.value.kind == "handshake"
    assert clk.t >= 0.3  # it gave up at its deadline on its clock, not before
    hellos = plant.link_stats["hello"]
    assert isinstance(hellos, int) and 5 <= hellos <= 7  # a HELLO every 50 ms
    assert plant.lifecycle is Lifecycle.UNCONFIGURED
    with pytest.raises(LifecycleError):
        plant.read()
    s.close()


def test_a_target_speaking_another_version_is_refused(target: FakeTarget) -> None:
    def v2_ack(h: P.Hello, seq: int) -> bytes:
        good = P.encode_hello_ack(seq, 0.0, h.nonce, 1e-3, True)
        body = good[:4] + bytes([2]) + good[5:-4]
        return body + struct.pack("<I", zlib.crc32(body))

    plant = _plant(target, FakeClock())
    with pytest.raises(LinkError, match=r"version 2.*version 1") as e:
        _configure(plant, target, v2_ack)
    assert e.value.kind == "version"
    assert plant.lifecycle is Lifecycle.UNCONFIGURED


def test_a_target_refusing_the_joint_count_is_refused(target: FakeTarget) -> None:
    def refuse(h: P.Hello, seq: int) -> bytes:
        return P.encode_hello_ack(seq, 0.0, h.nonce, 1e-3, False)

    plant = _plant(target, FakeClock())
    with pytest.raises(LinkError, match="refused the handshake"):
        _configure(plant, target, refuse)


def test_bad_packets_are_counted_and_never_raise(target: FakeTarget) -> None:
    plant = _plant(target, FakeClock())
    _configure(plant, target)
    assert plant.lifecycle is Lifecycle.CONFIGURED and plant.robot_name == "fake"
    good = _state(1, q=0.25)
    bad_crc = bytearray(good)
    bad_crc[40] ^= 0x10
    junk = {
        "oversize": bytes(4000),
        "short": b"\x00",
        "magic": b"\xff" * len(good),
        "version": good[:4] + b"\x07" + good[5:],
        "type": good[:5] + b"\x63" + good[6:],
        "length": good[:-3],
        "crc": bytes(bad_crc),
        "unexpected": P.encode_command(0, 0.0, np.zeros(7), 2, 0, 0, 0),
    }
    for data in junk.values():
        for _ in range(3):
            target.send(data)
    target.send(good)  # last: once it is in, so is all the junk (one sender, in order)
    _until(plant, lambda: plant.read().seq == 1)
    s = plant.read()
    assert s.seq == 1 and np.allclose(s.q, 0.25)
    st = plant.link_stats
    assert st["malformed"] == 3 * len(junk)
    assert st["rejected"] == dict.fromkeys(junk, 3)
    assert plant.fault is None
    plant.close()


def test_gaps_duplicates_and_reordering(target: FakeTarget) -> None:
    plant = _plant(target, FakeClock())
    _configure(plant, target)
    for seq in (1, 2, 2, 5, 4, 6):
        target.send(_state(seq, q=seq))
    _until(plant, lambda: plant.link_stats["rx"] == 7)
    s = plant.read()
    assert s.seq == 6 and np.allclose(s.q, 6.0)
    st = plant.link_stats
    assert st["gaps"] == 2 and st["late"] == 2 and st["rx"] == 7
    assert plant.read() is s  # nothing new: the same sample, the same seq
    plant.close()


def test_sequence_numbers_wrap_without_a_gap(target: FakeTarget) -> None:
    plant = _plant(target, FakeClock())
    _configure(plant, target)
    top, half = 0xFFFFFFFF, (1 << 31) - 1
    # from 0 (the handshake's state) up to the top in two legal steps, then across the
    # wrap: 0 follows 2**32 - 1 with no gap; ``top`` again afterwards is an old packet
    seqs = (half, 2 * half, top, 0, 1, top, 3)
    for seq in seqs:
        target.send(_state(seq, q=seq % 7))
    _until(plant, lambda: plant.link_stats["rx"] == 1 + len(seqs))
    st = plant.link_stats
    assert plant.read().seq == 3
    assert st["gaps"] == 2 * (half - 1) + 1  # the two big steps, and seq 2
    assert st["late"] == 1
    plant.close()


# ---------------------------------------------------------------- stale, on the clock
@pytest.mark.parametrize(("dt", "periods"), [(1e-3, 10), (2e-3, 5), (1e-3, 50), (5e-4, 3)])
def test_stale_is_declared_after_the_configured_periods_on_the_clock(
    target: FakeTarget, dt: float, periods: int
) -> None:
    clk = FakeClock(0.0)
    plant = _plant(target, clk, dt=dt, stale_periods=periods)
    _configure(plant, target)  # its first state arrived at t = 0
    _activate(plant, target)  # the confirming state also at t = 0
    limit = dt * periods
    clk.t = limit  # exactly the limit: still fresh
    plant.read()
    assert plant.fault is None and plant.lifecycle is Lifecycle.ACTIVE
    target.drain()
    clk.t = limit + 1e-9  # just past it: stale, latched, the target told to brake
    plant.read()
    assert plant.fault is not None and plant.fault.kind == "stale"
    assert f"limit {limit * 1e3:.0f} ms" in str(plant.fault)
    assert plant.fault_t == clk.t
    assert plant.lifecycle is Lifecycle.CONFIGURED
    assert [c.mode for c in target.commands(3)] == [P.Mode.DISABLE] * 3
    st = plant.link_stats
    assert st["stale_events"] == 1 and st["faults"] == 1
    with pytest.raises(LinkError, match="write\\(\\) refused"):
        plant.write(JointCommand(np.zeros(7)))
    plant.close()


def test_a_slow_caller_that_finds_fresh_states_is_not_stale(target: FakeTarget) -> None:
    """Time-based, and arrivals are stamped when drained: a caller late by 50 ms
    (5 limits) that finds a fresh state waiting is not stale."""
    clk = FakeClock(0.0)
    plant = _plant(target, clk, stale_periods=10)
    _configure(plant, target)
    clk.t = 0.050
    target.send(_state(1))
    r, _, _ = select.select([plant.fileno()], [], [], WAIT_S)
    assert r
    assert plant.read().seq == 1
    assert plant.fault is None and plant.link_stats["stale_events"] == 0
    clk.t = 0.050 + 0.0099  # ... and stale is then counted from that arrival
    plant.read()
    assert plant.fault is None
    clk.t = 0.050 + 0.0101
    plant.read()
    assert plant.fault is not None and plant.fault.kind == "stale"
    plant.close()


def test_while_stale_the_last_sample_repeats_and_episodes_count_once(
    target: FakeTarget,
) -> None:
    clk = FakeClock(0.0)
    plant = _plant(target, clk, stale_periods=10)
    _configure(plant, target)
    s0 = plant.read()
    clk.t = 0.020
    for _ in range(5):  # the safety layer sees the same seq: its SENSOR_STALE trips too
        assert plant.read() is s0
    assert plant.link_stats["stale_events"] == 1
    first = plant.fault
    target.send(_state(1))  # fresh again: the episode ends, the fault stays latched
    _until(plant, lambda: plant.read().seq == 1)
    assert plant.fault is first
    clk.t = 0.040
    plant.read()
    st = plant.link_stats
    assert st["stale_events"] == 2 and st["faults"] == 1  # a second episode, one fault
    assert plant.fault is first  # the first fault wins
    plant.close()


def test_activate_needs_a_fresh_state(target: FakeTarget) -> None:
    clk = FakeClock(0.0)
    plant = _plant(target, clk, stale_periods=10)
    _configure(plant, target)
    clk.t = 0.030
    with pytest.raises(LinkError, match=r"no fresh state .* for 30 ms") as e:
        plant.activate()
    assert e.value.kind == "stale"
    with pytest.raises(LinkError):
        plant.write(JointCommand(np.zeros(7)))
    plant.close()


# ---------------------------------------------------------------- target-reported faults
@pytest.mark.parametrize(
    ("status", "faults", "enable_id", "kind", "words"),
    [
        (int(P.Status.BRAKE | P.Status.LATCHED), int(P.Fault.WATCHDOG), None, "target_brake",
         "braked by its watchdog"),
        (int(P.Status.BRAKE | P.Status.LATCHED), int(P.Fault.HOST_DISABLE), None,
         "target_brake", "braked \\(faults 0x8\\)"),
        (ENABLED, 0, 12345, "target_brake", "braked"),  # enabled, but another epoch
        (ENABLED | int(P.Status.ESTOP), int(P.Fault.ESTOP), None, "estop", "e-stop"),
    ],
)  # fmt: skip
def test_what_the_target_reports_faults_an_active_host(
    target: FakeTarget, status: int, faults: int, enable_id: int | None, kind: str, words: str
) -> None:
    clk = FakeClock(0.0)
    plant = _plant(target, clk)
    _configure(plant, target)
    eid = _activate(plant, target)
    plant.write(JointCommand(np.zeros(7)))
    target.drain()
    eid_sent = eid if enable_id is None else enable_id
    target.send(_state(11, status=status, enable_id=eid_sent, faults=faults))
    _until(plant, lambda: plant.fault is not None)
    assert plant.fault is not None and plant.fault.kind == kind
    assert re.search(words, str(plant.fault)), plant.fault
    assert plant.fault_state is not None and plant.fault_state.status == status
    assert plant.lifecycle is Lifecycle.CONFIGURED
    assert [c.mode for c in target.commands(3)] == [P.Mode.DISABLE] * 3
    plant.close()


def test_a_configured_host_ignores_the_target_being_braked(target: FakeTarget) -> None:
    """Before activate the target is braked by design: not a fault."""
    plant = _plant(target, FakeClock())
    _configure(plant, target)
    target.send(_state(1, status=int(P.Status.BRAKE | P.Status.LATCHED)))
    _until(plant, lambda: plant.read().seq == 1)
    assert plant.fault is None
    plant.close()


# ---------------------------------------------------------------- latch and re-enable
def test_a_fault_latches_until_a_fresh_enable(target: FakeTarget) -> None:
    clk = FakeClock(0.0)
    plant = _plant(target, clk, stale_periods=10)
    _configure(plant, target)
    first = _activate(plant, target)
    clk.t = 0.011
    plant.read()
    assert plant.fault is not None and plant.lifecycle is Lifecycle.CONFIGURED
    for _ in range(3):  # latched: every write refused, staying put does not clear it
        with pytest.raises(LinkError):
            plant.write(JointCommand(np.zeros(7)))
    plant.deactivate()
    assert plant.fault is not None  # deactivate keeps it
    target.send(_state(20))  # the link is back
    _until(plant, lambda: plant.read().seq == 20)
    assert plant.fault is not None  # fresh data alone does not clear it either
    target.drain()
    second = _activate(plant, target, seq=21)  # a re-arm: a new enable id
    assert second != first and plant.fault is None
    plant.write(JointCommand(np.full(7, 1.5)))
    (cmd,) = target.commands(1)
    assert cmd.mode == P.Mode.TORQUE and cmd.enable_id == second
    np.testing.assert_array_equal(cmd.tau, np.full(7, 1.5))
    plant.close()


def test_enable_times_out_on_the_clock_when_the_target_never_confirms(
    target: FakeTarget,
) -> None:
    clk = FakeClock(0.0)
    plant = _plant(target, clk, stale_periods=10**6, enable_timeout=0.2)
    _configure(plant, target)
    clk.step = 1e-3  # fake time now passes as the plant looks at its clock
    with pytest.raises(LinkError, match="did not confirm the enable within 200 ms") as e:
        plant.activate()
    assert e.value.kind == "enable"
    assert clk.t >= 0.2
    assert plant.lifecycle is Lifecycle.CONFIGURED
    cmds = target.commands(2)
    assert cmds[0].flags & P.Flag.ENABLE_REQUEST and cmds[0].mode == P.Mode.HOLD
    plant.close()


def test_write_is_refused_unless_active_and_checks_shape(target: FakeTarget) -> None:
    plant = _plant(target, FakeClock())
    with pytest.raises(LifecycleError):
        plant.write(JointCommand(np.zeros(7)))
    _configure(plant, target)
    with pytest.raises(LifecycleError, match="not active"):
        plant.write(JointCommand(np.zeros(7)))
    _activate(plant, target)
    with pytest.raises(InvalidParameter):
        plant.write(JointCommand(np.zeros(6)))
    plant.deactivate()
    assert plant.lifecycle is Lifecycle.CONFIGURED
    plant.close()
