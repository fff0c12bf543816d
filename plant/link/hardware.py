"""``HardwarePlant``: the :class:`~plant.types.Plant` protocol over the UDP link.

Lifecycle (as every plant): ``configure`` opens the socket and handshakes (version
and joint count checked; no answer → :class:`LinkError`); ``activate`` sends an
enable request with a *new* enable id and waits until the target confirms it (the
target stays in HOLD, brakes on, until the first torque command); ``write`` sends one
torque command; ``deactivate`` sends DISABLE (brakes on).

**Faults.** ``read`` drains the socket without blocking and returns the newest state.
It never raises for a link fault; instead the fault is latched in :attr:`fault` (a
:class:`LinkError` whose ``kind`` says why) and the plant, at once, tells the target to
brake (DISABLE, sent three times) and drops to *configured*. Faults:

- ``stale``: no fresh state for more than ``stale_periods`` periods (time-based, so a
  slow caller that finds fresh packets in the socket is not stale). While stale,
  ``read`` keeps returning the last sample, with the same ``seq``, so the safety
  layer's own SENSOR_STALE check trips too;
- ``target_brake``: the target reports it is no longer enabled (its watchdog fired);
- ``estop``: the target reports its e-stop pressed.

Once faulted, ``write`` raises :class:`LinkError`; only a successful ``activate``
(which needs fresh state and a fresh enable) clears the fault. The runtime maps
``plant.fault`` to ``FaultCode.LINK`` (``docs/link-protocol.md``).

``JointState.t`` is the target's clock re-zeroed at the first sample read after
``configure``/``activate`` (as ``SimulatedPlant``'s time starts at 0), ``seq`` the
target's state sequence number.

**The clock is injected** (``clock=``, default ``time.perf_counter``): arrivals are
time-stamped, staleness judged, and the handshake/enable deadlines and ``fault_t``
measured on it, so tests drive the stale and fault logic with a fake clock (the
socket waits are real ``select`` calls, bounded by the deadlines on that clock).
"""

from __future__ import annotations

import contextlib
import gc
import math
import os
import random
import select
import socket
import time
from collections import Counter
from collections.abc import Callable, Iterator

import numpy as np
import numpy.typing as npt

from ..errors import InvalidParameter, LifecycleError
from ..types import JointCommand, JointState, Lifecycle
from . import protocol as P
from .errors import LinkError

__all__ = ["HardwarePlant", "LinkClock", "is_stale", "realtime_priority"]

Vec = npt.NDArray[np.float64]

_RING = 4096  # command send times kept for RTT matching (by seq mod _RING)
_RTT_KEEP = 1 << 16  # RTT samples kept for the percentiles


class HardwarePlant:
    """A ``Plant`` whose arm is behind the link at ``(host, port)``; see the module doc."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 47000,
        dt: float = 1e-3,
        stale_periods: int = 10,
        handshake_timeout: float = 1.0,
        enable_timeout: float = 0.2,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        if not 1e-4 <= dt <= 0.02:
            raise InvalidParameter(f"dt = {dt!r} s is outside [1e-4, 0.02]")
        if stale_periods < 1:
            raise InvalidParameter("stale_periods must be >= 1")
        if not 0 < port < 65536:
            raise InvalidParameter(f"port {port!r} is outside 1..65535")
        self.host, self.port = host, int(port)
        self.n = P.N_JOINTS
        self.dt = float(dt)
        self.stale_periods = int(stale_periods)
        self.stale_s = self.stale_periods * self.dt
        self.handshake_timeout = float(handshake_timeout)
        self.enable_timeout = float(enable_timeout)
        self.clock = clock
        self.fault: LinkError | None = None
        self.fault_t = math.nan  # ``clock()`` when ``fault`` was latched
        self.fault_state: P.State | None = None  # the newest target state at that moment
        self.robot_name = ""
        self.target_dt = math.nan
        self._lifecycle = Lifecycle.UNCONFIGURED
        self._sock: socket.socket | None = None
        self._cmd_seq = 0
        self._heartbeat = 0
        self._enable_id = random.randrange(1, 1 << 31)
        self._send_t = np.zeros(_RING)
        self._send_seq = np.full(_RING, -1, dtype=np.int64)
        self._rtt = np.zeros(_RTT_KEEP)
        self._rtt_total = np.zeros(_RTT_KEEP)
        self._n_rtt = 0
        np.percentile(self._rtt[:2], 50)  # its first call is slow (~40 ms): not mid-session
        self._zero = np.zeros(self.n)
        self._newest: int | None = None
        self._raw: P.State | None = None
        self._raw_t = 0.0
        self._last_fresh = -math.inf
        self._last_echo = -1
        self._is_stale = False
        self._sample: JointState | None = None
        self._sample_seq: int | None = None
        self._t_zero: float | None = None
        self._c: Counter[str] = Counter()
        self._rejected: Counter[str] = Counter()

    # ---------------------------------------------------------------- lifecycle
    @property
    def lifecycle(self) -> Lifecycle:
        return self._lifecycle

    def configure(self) -> None:
        """Open the socket and handshake; raise :class:`LinkError` if the target fails."""
        if self._lifecycle is Lifecycle.ACTIVE:
            raise LifecycleError("configure() while active: deactivate() first")
        self.close()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        sock.connect((self.host, self.port))
        self._sock = sock
        self._reset_rx()
        try:
            self._handshake()
        except BaseException:
            self.close()
            raise
        self.fault = None
        self._lifecycle = Lifecycle.CONFIGURED

    def activate(self) -> None:
        """Enable torque on the target (a fresh enable id); it confirms or this raises."""
        if self._lifecycle is Lifecycle.UNCONFIGURED:
            raise LifecycleError("activate() needs configure() first")
        if self._lifecycle is Lifecycle.ACTIVE:
            return
        self._poll()
        if self._stale():
            raise LinkError(
                f"cannot enable: no fresh state from the robot target at "
                f"{self.host}:{self.port} for {self._age_ms():.0f} ms",
                "stale",
            )
        self._enable_id = (self._enable_id % 0x7FFFFFFF) + 1
        deadline = self.clock() + self.enable_timeout
        next_send = 0.0
        while True:
            now = self.clock()
            if now >= next_send:
                self._send(P.Mode.HOLD, self._zero, P.Flag.ENABLE_REQUEST)
                next_send = now + self.dt
            self._wait(min(next_send, deadline) - self.clock())
            self._poll()
            st = self._raw
            if st is not None and st.status & P.Status.ESTOP:
                self._send_disable()
                raise LinkError("cannot enable: the robot's e-stop is pressed", "estop")
            if st is not None and st.status & P.Status.ENABLED and st.enable_id == self._enable_id:
                break
            if self.clock() >= deadline:
                self._send_disable()
                raise LinkError(
                    f"the robot target did not confirm the enable within "
                    f"{self.enable_timeout * 1e3:.0f} ms",
                    "enable",
                )
        self.fault = None
        self._t_zero = None
        self._lifecycle = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        """Torque off, brakes on (DISABLE to the target). Keeps a latched fault."""
        if self._lifecycle is Lifecycle.ACTIVE:
            self._lifecycle = Lifecycle.CONFIGURED
        if self._sock is not None:
            self._send_disable()

    def close(self) -> None:
        """Brake the target and close the socket (→ unconfigured)."""
        if self._sock is not None:
            self._send_disable()
            self._sock.close()
            self._sock = None
        self._lifecycle = Lifecycle.UNCONFIGURED

    def __enter__(self) -> HardwarePlant:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- I/O
    def read(self) -> JointState:
        """The newest state (non-blocking); a repeated ``seq`` means no fresh sample."""
        if self._lifecycle is Lifecycle.UNCONFIGURED:
            raise LifecycleError("read() needs configure() first")
        self._poll()
        newest = self._newest
        if self._sample_seq != newest:
            st, t = self._raw, self._raw_t
            assert st is not None and newest is not None  # the handshake waited for one
            if self._t_zero is None:
                self._t_zero = t
            self._sample = JointState(t - self._t_zero, st.q, st.qd, st.tau, st.force, newest)
            self._sample_seq = newest
        assert self._sample is not None
        return self._sample

    def write(self, cmd: JointCommand) -> None:
        """Send ``cmd.tau`` (n,) [N·m] as this period's torque command."""
        if self.fault is not None:
            raise LinkError(f"write() refused: {self.fault}", self.fault.kind)
        if self._lifecycle is not Lifecycle.ACTIVE:
            raise LifecycleError(f"write() refused: plant is {self._lifecycle.value}, not active")
        tau = cmd.tau
        if tau.shape != (self.n,):
            raise InvalidParameter(f"torque command has shape {tau.shape}, expected ({self.n},)")
        self._send(P.Mode.TORQUE, tau, 0)

    def poll(self) -> None:
        """Drain the socket now (time-stamps arrivals; :class:`LinkClock` calls it)."""
        if self._lifecycle is not Lifecycle.UNCONFIGURED:
            self._poll()

    def fileno(self) -> int:
        """The socket's descriptor (-1 when closed), for ``select``."""
        return self._sock.fileno() if self._sock is not None else -1

    # ---------------------------------------------------------------- stats
    @property
    def link_stats(self) -> dict[str, object]:
        """Counters and latency: ``rtt_*_us`` is the network round trip (command sent →
        state echoing it received, minus the time the command waited on the target);
        ``rtt_total_*_us`` includes that wait (up to one target period)."""
        k = min(self._n_rtt, _RTT_KEEP)
        out: dict[str, object] = dict(self._c)
        for key in ("rx", "tx", "gaps", "late", "malformed", "stale_events", "faults"):
            out.setdefault(key, 0)
        out["rejected"] = dict(self._rejected)
        out["rtt_samples"] = self._n_rtt
        for name, arr in (("rtt", self._rtt[:k]), ("rtt_total", self._rtt_total[:k])):
            for p in (50, 99):
                out[f"{name}_p{p}_us"] = round(float(np.percentile(arr, p)), 1) if k else None
            out[f"{name}_max_us"] = round(float(arr.max()), 1) if k else None
        out["last_rx_age_ms"] = round(self._age_ms(), 3)
        st = self._raw
        out["target_status"] = int(st.status) if st is not None else None
        out["target_faults"] = int(st.faults) if st is not None else None
        out["target_rx_rejected"] = int(st.rx_rejected) if st is not None else None
        out["fault"] = str(self.fault) if self.fault is not None else None
        return out

    # ---------------------------------------------------------------- internals
    def _reset_rx(self) -> None:
        self._newest = None
        self._raw = None
        self._raw_t = 0.0
        self._last_fresh = -math.inf
        self._last_echo = -1
        self._is_stale = False
        self._sample = None
        self._sample_seq = None
        self._t_zero = None

    def _handshake(self) -> None:
        nonce = random.randrange(1 << 32)
        t_start = self.clock()
        deadline = t_start + self.handshake_timeout
        next_hello = 0.0
        acked = False
        where = f"{self.host}:{self.port}"
        while True:
            now = self.clock()
            if now >= deadline:
                what = "no first state" if acked else "no answer"
                raise LinkError(
                    f"handshake with the robot target at {where} failed: {what} within "
                    f"{self.handshake_timeout:.1f} s (is the target or emulator running?)",
                    "handshake",
                )
            if not acked and now >= next_hello:
                self._send_raw(P.encode_hello(self._c["hello"], now, nonce))
                self._c["hello"] += 1
                next_hello = now + 0.05
            self._wait(min(next_hello if not acked else deadline, deadline) - now)
            for data in self._recv_all():
                try:
                    f = P.decode(data)
                except P.ProtocolError as e:
                    if e.reason == "version":
                        v = P.peek_version(data)
                        raise LinkError(
                            f"the robot target at {where} speaks link protocol version {v}; "
                            f"this host speaks version {P.VERSION}",
                            "version",
                        ) from None
                    self._reject(e.reason)
                    continue
                if f.type is P.MsgType.HELLO_ACK and isinstance(f.body, P.HelloAck):
                    ack = f.body
                    if ack.nonce != nonce:
                        continue
                    if ack.version != P.VERSION or ack.n_joints != self.n or not ack.accepted:
                        raise LinkError(
                            f"the robot target at {where} refused the handshake (version "
                            f"{ack.version}, {ack.n_joints} joints; host: version {P.VERSION}, "
                            f"{self.n} joints)",
                            "version",
                        )
                    acked = True
                    self.robot_name, self.target_dt = ack.robot, ack.dt
                elif acked and f.type is P.MsgType.STATE:
                    self._on_state(f, self.clock())
            if acked and self._raw is not None:
                return

    def _wait(self, timeout: float) -> None:
        if timeout > 0 and self._sock is not None:
            select.select([self._sock], [], [], timeout)

    def _recv_all(self) -> list[bytes]:
        out: list[bytes] = []
        sock = self._sock
        if sock is None:
            return out
        while True:
            try:
                out.append(sock.recv(2048))
            except BlockingIOError:
                break
            except ConnectionRefusedError:  # ICMP port unreachable: nobody listens
                self._c["unreachable"] += 1
            except OSError:
                self._c["rx_errors"] += 1
                break
        return out

    def _poll(self) -> None:
        """Drain the socket; then check staleness and the target's status."""
        for data in self._recv_all():
            now = self.clock()
            try:
                f = P.decode(data)
            except P.ProtocolError as e:
                self._reject(e.reason)
                continue
            if f.type is P.MsgType.STATE:
                self._on_state(f, now)
            elif f.type is not P.MsgType.HELLO_ACK:  # a late ack is harmless
                self._reject("unexpected")
        if self._lifecycle is Lifecycle.UNCONFIGURED:
            return
        if self._stale():
            if not self._is_stale:
                self._is_stale = True
                self._c["stale_events"] += 1
                self._fail(
                    LinkError(
                        f"link to the robot target lost: no fresh state for "
                        f"{self._age_ms():.0f} ms (limit {self.stale_s * 1e3:.0f} ms)",
                        "stale",
                    )
                )
            return
        self._is_stale = False
        st = self._raw
        if self._lifecycle is Lifecycle.ACTIVE and st is not None:
            if st.status & P.Status.ESTOP:
                self._fail(LinkError("the robot's e-stop was pressed", "estop"))
            elif not st.status & P.Status.ENABLED or st.enable_id != self._enable_id:
                why = " by its watchdog" if st.faults & P.Fault.WATCHDOG else ""
                self._fail(
                    LinkError(
                        f"the robot target braked{why} (faults 0x{st.faults:x}): "
                        f"commands stopped reaching it",
                        "target_brake",
                    )
                )

    def _on_state(self, f: P.Frame, now: float) -> None:
        st = f.body
        if not isinstance(st, P.State):
            return
        self._c["rx"] += 1
        seq = f.seq
        if self._newest is not None:
            d = P.seq_ahead(seq, self._newest)
            if d == 0:  # a duplicate or an older (reordered) packet
                self._c["late"] += 1
                return
            self._c["gaps"] += d - 1
        self._newest = seq
        self._raw, self._raw_t = st, f.t
        self._last_fresh = now
        e = st.last_cmd_seq
        if e != self._last_echo:
            self._last_echo = e
            i = e % _RING
            if self._send_seq[i] == e:
                total = (now - self._send_t[i]) * 1e6
                j = self._n_rtt % _RTT_KEEP
                self._rtt_total[j] = total
                self._rtt[j] = max(0.0, total - st.cmd_hold_us)
                self._n_rtt += 1

    def _stale(self) -> bool:
        return is_stale(self.clock(), self._last_fresh, self.stale_s)

    def _age_ms(self) -> float:
        age = self.clock() - self._last_fresh
        return age * 1e3 if math.isfinite(age) else math.inf

    def _reject(self, reason: str) -> None:
        self._c["malformed"] += 1
        self._rejected[reason] += 1

    def _fail(self, err: LinkError) -> None:
        if self.fault is not None:
            return
        self.fault = err
        self.fault_t = self.clock()
        self.fault_state = self._raw
        self._c["faults"] += 1
        if self._lifecycle is Lifecycle.ACTIVE:
            self._lifecycle = Lifecycle.CONFIGURED
        self._send_disable()

    def _send_disable(self) -> None:
        for _ in range(3):
            self._send(P.Mode.DISABLE, self._zero, 0)

    def _send(self, mode: int, tau: Vec, flags: int) -> None:
        seq = self._cmd_seq
        self._cmd_seq = (seq + 1) & 0xFFFFFFFF
        self._heartbeat = (self._heartbeat + 1) & 0xFFFFFFFF
        now = self.clock()
        data = P.encode_command(seq, now, tau, mode, flags, self._heartbeat, self._enable_id)
        i = seq % _RING
        self._send_t[i] = now
        self._send_seq[i] = seq
        self._send_raw(data)

    def _send_raw(self, data: bytes) -> None:
        if self._sock is None:
            return
        try:
            self._sock.send(data)
            self._c["tx"] += 1
        except ConnectionRefusedError:
            self._c["unreachable"] += 1
        except OSError:
            self._c["tx_errors"] += 1


def is_stale(now: float, last_fresh: float, limit_s: float) -> bool:
    """The host's stale rule: no fresh state for *more* than ``limit_s`` (exactly
    ``limit_s`` is still fresh; never a state: stale)."""
    return now - last_fresh > limit_s


class LinkClock:
    """A runner clock (``now``/``wait_until``) that keeps draining the link while it waits.

    Like ``app.runner.RealtimeClock`` (sleep, then spin for the last ``spin_s``), but
    the sleep is a ``select`` on the plant's socket: each state is time-stamped when
    it arrives (accurate RTT, stale detection between periods) instead of when the
    next ``read`` happens.
    """

    def __init__(self, plant: HardwarePlant, spin_s: float = 2e-4) -> None:
        self.plant = plant
        self.spin_s = spin_s
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def wait_until(self, deadline: float) -> float:
        plant = self.plant
        while True:
            remaining = deadline - self.now() - self.spin_s
            if remaining <= 0:
                break
            fd = plant.fileno()
            if fd < 0:
                time.sleep(remaining)
                break
            r, _, _ = select.select([fd], [], [], remaining)
            if r:
                plant.poll()
        while (now := self.now()) < deadline:  # spin, still draining (µs per poll)
            plant.poll()
        return now


@contextlib.contextmanager
def realtime_priority(priority: int = 40, no_gc: bool = True) -> Iterator[bool]:
    """Run the block under ``SCHED_FIFO`` (if allowed) and without the cyclic GC.

    Yields whether real-time scheduling was granted. On a loaded machine an ordinary
    process can be descheduled for 10-20 ms — longer than the target's 10 ms
    watchdog; a real-time host loop must not be. Restores the previous policy.
    """
    granted = False
    old: tuple[int, os.sched_param] | None = None
    if hasattr(os, "sched_setscheduler"):
        try:
            old = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            granted = True
        except OSError:
            granted = False
    gc_was = gc.isenabled()
    if no_gc:
        gc.disable()
    try:
        yield granted
    finally:
        if no_gc and gc_was:
            gc.enable()
        if granted and old is not None:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, old[0], old[1])
