"""The wire format: pack → unpack identity, and every corruption rejected.

Every property test runs with ``deadline=None``: hypothesis's default 200 ms deadline
per example is a wall-clock window, and a run beside a CPU hog here broke it (436 ms for one
example of a 9 ms test). What is tested here is the format, not the speed.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.link import protocol as P

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
vec7 = st.lists(finite, min_size=7, max_size=7).map(np.array)
vec3 = st.lists(finite, min_size=3, max_size=3).map(np.array)
u32 = st.integers(0, 0xFFFFFFFF)
u8 = st.integers(0, 255)


@st.composite
def state_frames(draw: st.DrawFn) -> tuple[bytes, dict[str, object]]:
    kw: dict[str, object] = dict(
        seq=draw(u32),
        t=draw(finite),
        q=draw(vec7),
        qd=draw(vec7),
        tau=draw(vec7),
        force=draw(vec3),
        status=draw(u32),
        faults=draw(u32),
        last_cmd_seq=draw(u32),
        enable_id=draw(u32),
        last_cmd_rx_t=draw(finite),
        brake_t=draw(finite),
        cmd_hold_us=draw(u32),
        rx_rejected=draw(u32),
    )
    return P.encode_state(**kw), kw  # type: ignore[arg-type]


@st.composite
def command_frames(draw: st.DrawFn) -> tuple[bytes, dict[str, object]]:
    kw: dict[str, object] = dict(
        seq=draw(u32),
        t=draw(finite),
        tau=draw(vec7),
        mode=draw(u8),
        flags=draw(u8),
        heartbeat=draw(u32),
        enable_id=draw(u32),
    )
    return P.encode_command(**kw), kw  # type: ignore[arg-type]


def any_frame() -> st.SearchStrategy[bytes]:
    hello = st.builds(lambda s, t, n: P.encode_hello(s, t, n), u32, finite, u32)
    ack = st.builds(
        lambda s, t, n, dt, a: P.encode_hello_ack(s, t, n, dt, a), u32, finite, u32, finite,
        st.booleans(),
    )  # fmt: skip
    return st.one_of(
        state_frames().map(lambda x: x[0]), command_frames().map(lambda x: x[0]), hello, ack
    )


@settings(deadline=None)
@given(state_frames())
def test_state_round_trip(fk: tuple[bytes, dict[str, object]]) -> None:
    data, kw = fk
    assert len(data) == P.HEADER.size + P.STATE.size + 4
    f = P.decode(data)
    assert f.type is P.MsgType.STATE and f.seq == kw["seq"] and f.t == kw["t"]
    b = f.body
    assert isinstance(b, P.State)
    for name in ("q", "qd", "tau", "force"):
        np.testing.assert_array_equal(getattr(b, name), kw[name])
    for name in ("status", "faults", "last_cmd_seq", "enable_id", "cmd_hold_us", "rx_rejected"):
        assert getattr(b, name) == kw[name]
    assert b.last_cmd_rx_t == kw["last_cmd_rx_t"] and b.brake_t == kw["brake_t"]


@settings(deadline=None)
@given(command_frames())
def test_command_round_trip(fk: tuple[bytes, dict[str, object]]) -> None:
    data, kw = fk
    f = P.decode(data)
    assert f.type is P.MsgType.COMMAND and f.seq == kw["seq"] and f.t == kw["t"]
    b = f.body
    assert isinstance(b, P.Command)
    np.testing.assert_array_equal(b.tau, kw["tau"])
    assert (b.mode, b.flags, b.heartbeat, b.enable_id) == (
        kw["mode"],
        kw["flags"],
        kw["heartbeat"],
        kw["enable_id"],
    )


@settings(deadline=None)
@given(u32, finite, u32, finite, st.booleans())
def test_handshake_round_trip(seq: int, t: float, nonce: int, dt: float, ok: bool) -> None:
    h = P.decode(P.encode_hello(seq, t, nonce)).body
    assert h == P.Hello(P.VERSION, P.N_JOINTS, nonce)
    a = P.decode(P.encode_hello_ack(seq, t, nonce, dt, ok, "ets-marse")).body
    assert a == P.HelloAck(P.VERSION, P.N_JOINTS, nonce, dt, ok, "ets-marse")


@settings(max_examples=300, deadline=None)
@given(any_frame(), st.data())
def test_any_single_byte_corruption_is_rejected(data: bytes, d: st.DataObject) -> None:
    i = d.draw(st.integers(0, len(data) - 1))
    x = d.draw(st.integers(1, 255))
    bad = bytearray(data)
    bad[i] ^= x
    with pytest.raises(P.ProtocolError):
        P.decode(bytes(bad))


@settings(deadline=None)
@given(any_frame(), st.data())
def test_truncated_or_extended_frames_are_rejected(data: bytes, d: st.DataObject) -> None:
    cut = d.draw(st.integers(0, len(data) - 1))
    with pytest.raises(P.ProtocolError) as e:
        P.decode(data[:cut])
    assert e.value.reason in ("short", "length")
    extra = d.draw(st.binary(min_size=1, max_size=64))
    with pytest.raises(P.ProtocolError) as e:
        P.decode(data + extra)
    assert e.value.reason in ("length", "oversize")


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=2 * P.MAX_FRAME))
def test_random_bytes_only_ever_raise_protocol_error(data: bytes) -> None:
    try:
        P.decode(data)
    except P.ProtocolError as e:
        assert e.reason in ("short", "oversize", "magic", "version", "type", "length", "crc")


def _reframe(head: bytes, payload: bytes) -> bytes:
    body = head + payload
    return body + struct.pack("<I", zlib.crc32(body))


def test_each_rejection_has_its_reason() -> None:
    good = P.encode_command(1, 0.0, np.zeros(7), 2, 0, 1, 1)
    payload = good[P.HEADER.size : -4]
    cases = {
        "oversize": b"\0" * (P.MAX_FRAME + 1),
        "short": good[:10],
        "magic": _reframe(P.HEADER.pack(0xDEADBEEF, 1, 4, len(payload), 1, 0.0), payload),
        "version": _reframe(P.HEADER.pack(P.MAGIC, 9, 4, len(payload), 1, 0.0), payload),
        "type": _reframe(P.HEADER.pack(P.MAGIC, 1, 77, len(payload), 1, 0.0), payload),
        "length": _reframe(P.HEADER.pack(P.MAGIC, 1, 3, len(payload), 1, 0.0), payload),
        "crc": good[:-1] + bytes([good[-1] ^ 1]),
    }
    for reason, data in cases.items():
        with pytest.raises(P.ProtocolError) as e:
            P.decode(data)
        assert e.value.reason == reason, reason
    assert P.peek_version(cases["version"]) == 9
    assert P.peek_version(cases["magic"]) is None
    assert isinstance(P.decode(good).body, P.Command)


def test_layout_is_fixed_little_endian() -> None:
    """The documented sizes (docs/link-protocol.md): a change here is a new version."""
    assert (P.HEADER.size, P.STATE.size, P.COMMAND.size) == (20, 232, 68)
    assert (P.HELLO.size, P.HELLO_ACK.size) == (8, 32)
    assert all(s.format.startswith("<") for s in (P.HEADER, P.STATE, P.COMMAND, P.HELLO))
    f = P.encode_state(5, 1.5, *(np.zeros(7),) * 3, np.zeros(3), 1, 0, 4, 9, 0.0, -1.0, 0, 0)
    assert f[:4] == b"EXLK" and f[4] == P.VERSION and f[5] == P.MsgType.STATE
