"""The host ↔ robot-target wire format: fixed little-endian frames over UDP (1 kHz).

Every datagram is one frame::

    header (20 B) | payload (payload_len B) | crc32 (4 B)

``header = <I B B H I d``: magic ``0x4B4C5845`` ("EXLK"), version, message type,
payload length, sequence number (u32, per sender and per type, wraps), timestamp
(sender's clock [s], f64). The CRC32 (``zlib.crc32``) covers header + payload. The
layout of every payload is fixed by its type (see ``docs/link-protocol.md``); a frame
whose length does not match its type exactly is rejected. :func:`decode` never raises
anything but :class:`ProtocolError`, whose ``reason`` names the rejection (for the
counters): ``short``, ``oversize``, ``magic``, ``version``, ``type``, ``length``,
``crc``.

Imports only the standard library and numpy.
"""

from __future__ import annotations

import enum
import struct
import zlib
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ..errors import PlantError

__all__ = [
    "COMMAND",
    "HEADER",
    "HELLO",
    "HELLO_ACK",
    "MAGIC",
    "MAX_FRAME",
    "N_JOINTS",
    "STATE",
    "VERSION",
    "Command",
    "Fault",
    "Flag",
    "Frame",
    "Hello",
    "HelloAck",
    "Mode",
    "MsgType",
    "ProtocolError",
    "State",
    "Status",
    "decode",
    "encode_command",
    "encode_hello",
    "encode_hello_ack",
    "encode_state",
    "peek_version",
    "seq_ahead",
]

Vec = npt.NDArray[np.float64]

MAGIC = 0x4B4C5845  # b"EXLK" little-endian
VERSION = 1
N_JOINTS = 7
MAX_FRAME = 512  # [B] anything longer is rejected before parsing

HEADER = struct.Struct("<IBBHId")  # magic, version, type, payload_len, seq, timestamp
CRC = struct.Struct("<I")


class MsgType(enum.IntEnum):
    HELLO = 1  # host → target
    HELLO_ACK = 2  # target → host
    STATE = 3  # target → host, every period
    COMMAND = 4  # host → target, every period


class Mode(enum.IntEnum):
    DISABLE = 0  # brakes on, torque off; ends the enable epoch
    HOLD = 1  # enabled, brakes on (no torque): the state right after an enable
    TORQUE = 2  # enabled, brakes released, apply ``tau``


class Flag(enum.IntFlag):
    ENABLE_REQUEST = 1  # command: ask the target to enable (a new ``enable_id``)


class Status(enum.IntFlag):
    ENABLED = 1  # accepting torque/hold commands of the current enable epoch
    ESTOP = 2  # the e-stop is pressed
    BRAKE = 4  # brakes engaged (torque off)
    LATCHED = 8  # braked by a fault; needs a fresh enable request


class Fault(enum.IntFlag):
    WATCHDOG = 1  # no valid command for the watchdog time
    ESTOP = 2  # braked because the e-stop was pressed
    OVERRUN = 4  # the target missed its own period at least once (informational)
    HOST_DISABLE = 8  # braked by a DISABLE command


# payloads (fixed size each)
_J = f"{N_JOINTS}d"
STATE = struct.Struct(f"<{_J}{_J}{_J}3dIIIIddII")
"""q, qd, tau_measured, handle_force, status, faults, last_cmd_seq, enable_id,
last_cmd_rx_t [s, target clock], brake_t [s, target clock; -1 = not braked since
enable], cmd_hold_us (time the echoed command waited on the target), rx_rejected."""
COMMAND = struct.Struct(f"<{_J}BBHII")
"""tau, mode, flags, reserved, heartbeat, enable_id."""
HELLO = struct.Struct("<HHI")
"""version, n_joints, nonce."""
HELLO_ACK = struct.Struct("<HHIdB15s")
"""version, n_joints, echoed nonce, target dt [s], accepted (0/1), robot name."""

_PAYLOAD = {
    MsgType.HELLO: HELLO.size,
    MsgType.HELLO_ACK: HELLO_ACK.size,
    MsgType.STATE: STATE.size,
    MsgType.COMMAND: COMMAND.size,
}


class ProtocolError(PlantError, ValueError):
    """A datagram that is not a valid frame; ``reason`` is one short word."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True, slots=True)
class Hello:
    version: int
    n_joints: int
    nonce: int


@dataclass(frozen=True, slots=True)
class HelloAck:
    version: int
    n_joints: int
    nonce: int
    dt: float
    accepted: bool
    robot: str


@dataclass(frozen=True, slots=True)
class State:
    q: Vec
    qd: Vec
    tau: Vec
    force: Vec
    status: int
    faults: int
    last_cmd_seq: int
    enable_id: int
    last_cmd_rx_t: float
    brake_t: float
    cmd_hold_us: int
    rx_rejected: int


@dataclass(frozen=True, slots=True)
class Command:
    tau: Vec
    mode: int
    flags: int
    heartbeat: int
    enable_id: int


@dataclass(frozen=True, slots=True)
class Frame:
    type: MsgType
    seq: int
    t: float
    body: Hello | HelloAck | State | Command


def _frame(mtype: MsgType, seq: int, t: float, payload: bytes) -> bytes:
    head = HEADER.pack(MAGIC, VERSION, int(mtype), len(payload), seq & 0xFFFFFFFF, t)
    body = head + payload
    return body + CRC.pack(zlib.crc32(body))


def encode_hello(seq: int, t: float, nonce: int, version: int = VERSION) -> bytes:
    payload = HELLO.pack(version, N_JOINTS, nonce & 0xFFFFFFFF)
    if version == VERSION:
        return _frame(MsgType.HELLO, seq, t, payload)
    head = HEADER.pack(MAGIC, version, int(MsgType.HELLO), len(payload), seq, t)
    return head + payload + CRC.pack(zlib.crc32(head + payload))


def encode_hello_ack(
    seq: int, t: float, nonce: int, dt: float, accepted: bool, robot: str = "ets-marse"
) -> bytes:
    payload = HELLO_ACK.pack(
        VERSION, N_JOINTS, nonce & 0xFFFFFFFF, dt, int(accepted), robot.encode()[:15]
    )
    return _frame(MsgType.HELLO_ACK, seq, t, payload)


def encode_state(
    seq: int,
    t: float,
    q: Vec,
    qd: Vec,
    tau: Vec,
    force: Vec,
    status: int,
    faults: int,
    last_cmd_seq: int,
    enable_id: int,
    last_cmd_rx_t: float,
    brake_t: float,
    cmd_hold_us: int,
    rx_rejected: int,
) -> bytes:
    payload = STATE.pack(
        *q,
        *qd,
        *tau,
        *force,
        status,
        faults,
        last_cmd_seq & 0xFFFFFFFF,
        enable_id & 0xFFFFFFFF,
        last_cmd_rx_t,
        brake_t,
        max(0, min(int(cmd_hold_us), 0xFFFFFFFF)),
        rx_rejected & 0xFFFFFFFF,
    )
    return _frame(MsgType.STATE, seq, t, payload)


def encode_command(
    seq: int, t: float, tau: Vec, mode: int, flags: int, heartbeat: int, enable_id: int
) -> bytes:
    payload = COMMAND.pack(
        *tau, int(mode), int(flags), 0, heartbeat & 0xFFFFFFFF, enable_id & 0xFFFFFFFF
    )
    return _frame(MsgType.COMMAND, seq, t, payload)


def seq_ahead(new: int, last: int) -> int:
    """How far sequence number ``new`` is ahead of ``last``, modulo 2**32 (it wraps).

    1 is the next frame, ``d > 1`` means ``d - 1`` frames are missing (a gap); 0 means
    a duplicate or an older, reordered frame (a distance of 2**31 or more counts as
    behind, not ahead). Both ends use it: the host for states, the target for commands.
    """
    d = (new - last) & 0xFFFFFFFF
    return 0 if d >= 1 << 31 else d


def peek_version(buf: bytes) -> int | None:
    """The version field of a frame with a valid magic (``None`` otherwise)."""
    if len(buf) < HEADER.size:
        return None
    magic, version = struct.unpack_from("<IB", buf)
    return int(version) if magic == MAGIC else None


def decode(buf: bytes) -> Frame:
    """Parse and validate one datagram; raise :class:`ProtocolError` if it is not valid."""
    n = len(buf)
    if n > MAX_FRAME:
        raise ProtocolError("oversize", f"frame of {n} B exceeds {MAX_FRAME} B")
    if n < HEADER.size + CRC.size:
        raise ProtocolError("short", f"frame of {n} B is shorter than header + CRC")
    magic, version, mtype, plen, seq, t = HEADER.unpack_from(buf)
    if magic != MAGIC:
        raise ProtocolError("magic", f"bad magic 0x{magic:08x}")
    if version != VERSION:
        raise ProtocolError("version", f"protocol version {version}, expected {VERSION}")
    try:
        mt = MsgType(mtype)
    except ValueError:
        raise ProtocolError("type", f"unknown message type {mtype}") from None
    if plen != _PAYLOAD[mt] or n != HEADER.size + plen + CRC.size:
        raise ProtocolError("length", f"{mt.name} frame of {n} B (payload {plen} B) has bad length")
    end = HEADER.size + plen
    (crc,) = CRC.unpack_from(buf, end)
    if crc != zlib.crc32(memoryview(buf)[:end]):
        raise ProtocolError("crc", "CRC32 mismatch")
    off = HEADER.size
    body: Hello | HelloAck | State | Command
    if mt is MsgType.STATE:
        v = STATE.unpack_from(buf, off)
        j = N_JOINTS
        a = np.array(v[: 3 * j + 3], dtype=np.float64)
        status, faults, echo, eid, rx_t, brake_t, hold_us, rejected = v[3 * j + 3 :]
        body = State(
            a[:j], a[j : 2 * j], a[2 * j : 3 * j], a[3 * j :],
            status, faults, echo, eid, rx_t, brake_t, hold_us, rejected,
        )  # fmt: skip
    elif mt is MsgType.COMMAND:
        v = COMMAND.unpack_from(buf, off)
        body = Command(
            np.array(v[:N_JOINTS], dtype=np.float64),
            v[N_JOINTS],
            v[N_JOINTS + 1],
            v[N_JOINTS + 3],
            v[N_JOINTS + 4],
        )
    elif mt is MsgType.HELLO:
        body = Hello(*HELLO.unpack_from(buf, off))
    else:
        ver, nj, nonce, dt, acc, name = HELLO_ACK.unpack_from(buf, off)
        body = HelloAck(
            ver, nj, nonce, dt, bool(acc), name.rstrip(b"\0").decode("ascii", "replace")
        )
    return Frame(mt, int(seq), float(t), body)
