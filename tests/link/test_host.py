"""``HardwarePlant`` against a scripted fake target (a plain UDP socket on 127.0.0.1):
handshake failures, bad packets, gaps, duplicates and reordering."""

from __future__ import annotations

import socket
import struct
import threading
import time
import zlib
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from plant import InvalidParameter, JointCommand, Lifecycle, LifecycleError
from plant.link import HardwarePlant, LinkError
from plant.link import protocol as P


def _state(seq: int, q: float = 0.0, status: int = 5, enable_id: int = 0) -> bytes:
    z = np.zeros(7)
    return P.encode_state(
        seq, seq * 1e-3, np.full(7, q), z, z, np.zeros(3), status, 0, 0, enable_id, -1, -1, 0, 0
    )


class FakeTarget:
    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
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
        th.join(timeout=3.0)


def test_handshake_timeout_is_a_clear_link_error() -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))  # a port nobody answers on (bound, silent)
    port = s.getsockname()[1]
    plant = HardwarePlant("127.0.0.1", port, handshake_timeout=0.3)
    t0 = time.perf_counter()
    with pytest.raises(LinkError, match=rf"127\.0\.0\.1:{port}.*no answer within 0\.3 s") as e:
        plant.configure()
    assert e.value.kind == "handshake"
    assert 0.29 < time.perf_counter() - t0 < 1.0
    assert plant.lifecycle is Lifecycle.UNCONFIGURED
    with pytest.raises(LifecycleError):
        plant.read()
    s.close()


def test_a_target_speaking_another_version_is_refused(target: FakeTarget) -> None:
    def v2_ack(h: P.Hello, seq: int) -> bytes:
        good = P.encode_hello_ack(seq, 0.0, h.nonce, 1e-3, True)
        body = good[:4] + bytes([2]) + good[5:-4]
        return body + struct.pack("<I", zlib.crc32(body))

    plant = HardwarePlant("127.0.0.1", target.port, handshake_timeout=1.0)
    with pytest.raises(LinkError, match=r"version 2.*version 1") as e:
        _configure(plant, target, v2_ack)
    assert e.value.kind == "version"
    assert plant.lifecycle is Lifecycle.UNCONFIGURED


def test_a_target_refusing_the_joint_count_is_refused(target: FakeTarget) -> None:
    def refuse(h: P.Hello, seq: int) -> bytes:
        return P.encode_hello_ack(seq, 0.0, h.nonce, 1e-3, False)

    plant = HardwarePlant("127.0.0.1", target.port, handshake_timeout=1.0)
    with pytest.raises(LinkError, match="refused the handshake"):
        _configure(plant, target, refuse)


def test_bad_packets_are_counted_and_never_raise(target: FakeTarget) -> None:
    plant = HardwarePlant("127.0.0.1", target.port, stale_periods=200)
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
    target.send(good)
    time.sleep(0.02)
    s = plant.read()
    assert s.seq == 1 and np.allclose(s.q, 0.25)
    st = plant.link_stats
    assert st["malformed"] == 3 * len(junk)
    assert st["rejected"] == dict.fromkeys(junk, 3)
    assert plant.fault is None
    plant.close()


def test_gaps_duplicates_and_reordering(target: FakeTarget) -> None:
    plant = HardwarePlant("127.0.0.1", target.port, stale_periods=200)
    _configure(plant, target)
    for seq in (1, 2, 2, 5, 4, 6):
        target.send(_state(seq, q=seq))
    time.sleep(0.02)
    s = plant.read()
    assert s.seq == 6 and np.allclose(s.q, 6.0)
    st = plant.link_stats
    assert st["gaps"] == 2 and st["late"] == 2 and st["rx"] == 7
    assert plant.read() is s  # nothing new: the same sample, the same seq
    plant.close()


def test_stale_target_latches_a_fault_and_refuses_enable(target: FakeTarget) -> None:
    plant = HardwarePlant("127.0.0.1", target.port, stale_periods=10)
    _configure(plant, target)
    time.sleep(0.03)
    plant.read()
    assert plant.fault is not None and plant.fault.kind == "stale"
    assert plant.link_stats["stale_events"] == 1
    with pytest.raises(LinkError, match="no fresh state"):
        plant.activate()
    with pytest.raises(LinkError):
        plant.write(JointCommand(np.zeros(7)))
    plant.close()


def test_write_is_refused_unless_active_and_checks_shape(target: FakeTarget) -> None:
    plant = HardwarePlant("127.0.0.1", target.port, stale_periods=200)
    with pytest.raises(LifecycleError):
        plant.write(JointCommand(np.zeros(7)))
    _configure(plant, target)
    with pytest.raises(LifecycleError, match="not active"):
        plant.write(JointCommand(np.zeros(7)))

    # the fake target confirms the enable it is asked for
    def confirm() -> None:
        data, _ = target.sock.recvfrom(4096)
        c = P.decode(data).body
        assert isinstance(c, P.Command) and c.flags & P.Flag.ENABLE_REQUEST
        assert c.mode == P.Mode.HOLD
        target.send(
            _state(10, status=int(P.Status.ENABLED | P.Status.BRAKE), enable_id=c.enable_id)
        )

    th = threading.Thread(target=confirm, daemon=True)
    th.start()
    plant.activate()
    th.join(timeout=3.0)
    assert plant.lifecycle is Lifecycle.ACTIVE
    with pytest.raises(InvalidParameter):
        plant.write(JointCommand(np.zeros(6)))
    plant.deactivate()
    assert plant.lifecycle is Lifecycle.CONFIGURED
    plant.close()
