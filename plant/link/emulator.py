"""The robot side of the link: the simulated ETS-MARSE (with the patient) in real time.

Run ``python -m plant.link.emulator --port P`` (``--port 0`` picks a free port). On
start it prints one JSON line on stdout: ``{"ready": true, "port": …,
"control_port": …, "pid": …, "t0": …}`` (``t0``: ``time.perf_counter()`` at target
time 0, the system-wide monotonic clock on Linux).

Every period (1 kHz, sleep-then-spin pacing; the sleep is a ``select`` on the
sockets, so commands are time-stamped as they arrive): check the watchdog, step the
physics one period with the latest accepted torque (zero-order hold), send one STATE.

**Enable and the watchdog.** The target boots braked. It enables only on a command
with ``ENABLE_REQUEST`` and an enable id it has never seen; later commands count only
if they carry the current enable id and a newer sequence number (duplicates, older
reordered packets and other epochs are ignored). If no valid command arrives for
the watchdog time (10 ms) it brakes: ``SimulatedPlant.deactivate()`` — torque off,
brakes on, the arm stops where it is — and latches; the check runs every period and
fires at the last period before the 10 ms are up (:func:`watchdog_due`: 9–10 ms after
the last command when the periods come on time; at the first period after a stall of
the target itself).
The latch (also set by the e-stop, a DISABLE command or a new handshake) clears only
with a fresh enable request: a host that reconnects and simply resumes its torque
commands gets no motion.

**Fault injection** (flags at start, or at runtime on the control port: one JSON
object per datagram, e.g. ``{"op": "set", "drop": 0.05}``, ``{"op": "set",
"freeze": true}``, ``{"op": "status"}``, ``{"op": "quit"}``; every reply is the
status as JSON): ``drop`` (each packet, both directions), ``delay_ms`` and
``jitter_ms`` (both directions), ``duplicate``, ``reorder`` (outgoing), ``freeze``
(stop sending state; still obeys commands), ``disconnect`` (stop sending and ignore
everything received), ``estop`` (pressed: brake and latch; released: stays latched).

A request may carry an ``"id"``; the reply echoes it (so a client that retries can
tell a late reply from the one it waits for).

Bad datagrams are counted by reason and never stop the loop.

**The clock is injected** (``Emulator(clock=…)``, default ``time.perf_counter``): the
watchdog, enable and latch logic run on it, so tests drive them with a fake clock
through :meth:`Emulator.handle` (one datagram in) and :meth:`Emulator.tick` (one
period) without sockets' timing or sleeps; :meth:`Emulator.run` is the real-time loop.
"""

from __future__ import annotations

import argparse
import heapq
import json
import math
import os
import select
import socket
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..types import JointCommand, Lifecycle
from . import protocol as P

__all__ = ["Emulator", "Impairments", "main", "watchdog_due"]

WATCHDOG_S = 0.010
SPIN_S = 2e-4


def watchdog_due(now: float, last_cmd_rx_t: float, dt: float, watchdog_s: float) -> bool:
    """The target's watchdog rule, checked once per period at ``now``: brake if the
    *next* period would come ``watchdog_s`` or more after the last valid command.

    So, with periods on time, it fires at the last period before ``watchdog_s`` is up
    (between ``watchdog_s - dt`` and ``watchdog_s`` after the command), never later;
    after a stall of the target's own loop it fires at the first period that runs.
    """
    return now + dt - last_cmd_rx_t >= watchdog_s


@dataclass
class Impairments:
    """Network faults applied by the emulator (probabilities per packet, times in ms)."""

    drop: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    freeze: bool = False
    disconnect: bool = False

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class _Queue:
    """Delayed / duplicated / reordered packets of one direction, released by time."""

    heap: list[tuple[float, int, bytes, Any]] = field(default_factory=list)
    held: tuple[bytes, Any] | None = None
    n: int = 0


class Emulator:
    """One emulated robot target; :meth:`run` serves until ``quit`` (or ``duration``)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        control_port: int = 0,
        dt: float = 1e-3,
        patient: tuple[float, float] | None = (1.75, 75.0),
        q0: Sequence[float] | None = None,
        impairments: Impairments | None = None,
        watchdog_s: float = WATCHDOG_S,
        seed: int = 0,
        clock: Callable[[], float] = time.perf_counter,
    ) -> None:
        from .. import PatientProfile, SimConfig, SimulatedPlant, load_robot

        self.dt = dt
        self.watchdog_s = watchdog_s
        self.imp = impairments or Impairments()
        self.rng = np.random.default_rng(seed)
        prof = PatientProfile(patient[0], patient[1]) if patient is not None else None
        robot = load_robot("ets-marse")
        q = None if q0 is None else np.asarray(q0, dtype=float)
        self.sim = sim = SimulatedPlant(robot, SimConfig(dt=dt), prof, q0=q)
        sim.configure()
        sim.activate()  # warm the compiled kernels now, not in the first enabled period
        sim.write(JointCommand(np.zeros(P.N_JOINTS)))
        sim.reset(q)
        sim.deactivate()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ctl.bind((host, control_port))
        self.ctl.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.control_port = self.ctl.getsockname()[1]
        self.host_addr: Any = None
        self.enabled = False
        self.estop = False
        self.latched = False
        self.active_id = 0
        self.used_ids: set[int] = set()
        self.mode = int(P.Mode.DISABLE)
        self.tau = np.zeros(P.N_JOINTS)
        self.last_cmd_seq: int | None = None
        self.last_cmd_rx_t = -1.0
        self.brake_t = -1.0
        self.faults = 0
        self.state_seq = 0
        self.ack_seq = 0
        self.c: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.lateness_max = 0.0
        self.out_q = _Queue()
        self.in_q = _Queue()
        self.running = True
        self.parent_pid: int | None = None  # set: exit when the parent process changes
        self.clock = clock
        self.t0 = clock()

    # ---------------------------------------------------------------- clock
    def now(self) -> float:
        """Target time [s]: the injected clock, re-zeroed at construction."""
        return self.clock() - self.t0

    # ---------------------------------------------------------------- one step
    def tick(self) -> None:
        """One period now (what :meth:`run` does each period, without the pacing)."""
        self._tick(self.now())

    def handle(self, data: bytes, addr: Any) -> None:
        """One datagram from ``addr``, received now (no impairments applied)."""
        self._handle(data, addr, self.now())

    # ---------------------------------------------------------------- main loop
    def run(self, duration: float | None = None) -> None:
        dt = self.dt
        deadline = self.now()
        stop_at = math.inf if duration is None else deadline + duration
        ticks = 0
        while self.running and deadline < stop_at:
            ticks += 1
            if self.parent_pid is not None and ticks % 500 == 0 and os.getppid() != self.parent_pid:
                break  # the process that started us is gone (tests, bench): do not linger
            try:
                self._tick(deadline)
            except Exception as e:  # never die on one bad period; count and go on
                self.c["tick_errors"] += 1
                self.c[f"error:{type(e).__name__}"] += 1
            deadline += dt
            self._wait_until(deadline)
            late = self.now() - deadline
            if late > dt:  # overran a whole period: skip ahead instead of bursting
                self.c["overruns"] += 1
                self.faults |= P.Fault.OVERRUN
                deadline = self.now()
            self.lateness_max = max(self.lateness_max, late)

    def _wait_until(self, deadline: float) -> None:
        socks = [self.sock, self.ctl]
        while True:
            now = self.now()
            wake = self._next_release()
            remaining = min(deadline, wake) - now - SPIN_S
            if remaining > 0:
                r, _, _ = select.select(socks, [], [], remaining)
                if r:
                    self._receive()
                continue
            self._release(self.now())
            if now >= deadline:
                break
            if deadline - now <= SPIN_S:
                while self.now() < deadline:  # spin, still time-stamping arrivals
                    self._receive()
                break

    def _tick(self, t: float) -> None:
        self._receive()
        now = self.now()
        self._release(now)
        if self.enabled and watchdog_due(now, self.last_cmd_rx_t, self.dt, self.watchdog_s):
            self.c["watchdog_trips"] += 1
            self._brake(P.Fault.WATCHDOG, now)
        sim = self.sim
        if self.enabled and self.mode == P.Mode.TORQUE:
            if sim.lifecycle is not Lifecycle.ACTIVE:
                sim.activate()
            sim.write(JointCommand(self.tau))
        elif sim.lifecycle is Lifecycle.ACTIVE:
            sim.deactivate()
        self._send_state(now)

    # ---------------------------------------------------------------- state out
    def _status(self) -> int:
        s = 0
        if self.enabled:
            s |= P.Status.ENABLED
        if self.estop:
            s |= P.Status.ESTOP
        if self.sim.lifecycle is not Lifecycle.ACTIVE:
            s |= P.Status.BRAKE
        if self.latched:
            s |= P.Status.LATCHED
        return s

    def _send_state(self, now: float) -> None:
        imp = self.imp
        if imp.freeze or imp.disconnect or self.host_addr is None:
            return
        st = self.sim.read()
        sent = self.now()  # the command's wait on the target ends as the state leaves
        hold_us = (sent - self.last_cmd_rx_t) * 1e6 if self.last_cmd_rx_t >= 0 else 0.0
        data = P.encode_state(
            self.state_seq,
            now,
            st.q,
            st.qd,
            st.tau_measured,
            st.handle_force,
            self._status(),
            self.faults,
            self.last_cmd_seq if self.last_cmd_seq is not None else 0xFFFFFFFF,
            self.active_id,
            self.last_cmd_rx_t,
            self.brake_t,
            int(hold_us),
            sum(self.rejected.values()),
        )
        self.state_seq = (self.state_seq + 1) & 0xFFFFFFFF
        self._impair_out(data, self.host_addr, now)

    def _impair_out(self, data: bytes, addr: Any, now: float) -> None:
        imp, rng = self.imp, self.rng
        if imp.drop > 0 and rng.random() < imp.drop:
            self.c["dropped_out"] += 1
            return
        copies = 2 if imp.duplicate > 0 and rng.random() < imp.duplicate else 1
        q = self.out_q
        for _ in range(copies):
            if imp.reorder > 0 and q.held is None and rng.random() < imp.reorder:
                q.held = (data, addr)  # goes out after the next packet
                continue
            release = now + self._delay()
            self._push(q, release, data, addr)
            if q.held is not None:
                self._push(q, release + 1e-6, *q.held)
                q.held = None
        self._release(now)

    def _delay(self) -> float:
        imp = self.imp
        d = imp.delay_ms
        if imp.jitter_ms > 0:
            d += self.rng.uniform(-imp.jitter_ms, imp.jitter_ms)
        return max(0.0, d) * 1e-3

    def _push(self, q: _Queue, release: float, data: bytes, addr: Any) -> None:
        q.n += 1
        heapq.heappush(q.heap, (release, q.n, data, addr))

    def _next_release(self) -> float:
        heads = [q.heap[0][0] for q in (self.out_q, self.in_q) if q.heap]
        return min(heads) if heads else math.inf

    def _release(self, now: float) -> None:
        out = self.out_q.heap
        while out and out[0][0] <= now:
            _, _, data, addr = heapq.heappop(out)
            try:
                self.sock.sendto(data, addr)
                self.c["tx_state"] += 1
            except OSError:
                self.c["tx_errors"] += 1
        inq = self.in_q.heap
        while inq and inq[0][0] <= now:
            _, _, data, addr = heapq.heappop(inq)
            self._handle(data, addr, self.now())

    # ---------------------------------------------------------------- input
    def _receive(self) -> None:
        for _ in range(256):  # bounded: never starve the period
            try:
                data, addr = self.sock.recvfrom(4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.c["rx_errors"] += 1
                continue
            imp = self.imp
            now = self.now()
            if imp.disconnect:
                self.c["ignored_disconnected"] += 1
                continue
            if imp.drop > 0 and self.rng.random() < imp.drop:
                self.c["dropped_in"] += 1
                continue
            delay = self._delay()
            if delay > 0:
                self._push(self.in_q, now + delay, data, addr)
            else:
                self._handle(data, addr, now)
        for _ in range(16):
            try:
                data, addr = self.ctl.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            self._control(data, addr)

    def _handle(self, data: bytes, addr: Any, now: float) -> None:
        try:
            f = P.decode(data)
        except P.ProtocolError as e:
            self.rejected[e.reason] += 1
            if e.reason == "version" and len(data) > 5 and data[5] == P.MsgType.HELLO:
                self._send_ack(addr, 0, accepted=False)  # so the host can say why
            return
        body = f.body
        if isinstance(body, P.Hello):
            self._on_hello(body, addr, now)
        elif isinstance(body, P.Command):
            self._on_command(f.seq, body, addr, now)
        else:
            self.rejected["unexpected"] += 1

    def _send_ack(self, addr: Any, nonce: int, accepted: bool) -> None:
        data = P.encode_hello_ack(self.ack_seq, self.now(), nonce, self.dt, accepted)
        self.ack_seq += 1
        try:
            self.sock.sendto(data, addr)
        except OSError:
            self.c["tx_errors"] += 1

    def _on_hello(self, h: P.Hello, addr: Any, now: float) -> None:
        ok = h.n_joints == P.N_JOINTS
        self.c["hello"] += 1
        if ok and addr != self.host_addr:
            if self.enabled:
                self._brake(P.Fault.HOST_DISABLE, now)  # a new host: a new session
            self.host_addr = addr
            self.last_cmd_seq = None
        self._send_ack(addr, h.nonce, ok)

    def _on_command(self, seq: int, cmd: P.Command, addr: Any, now: float) -> None:
        if addr != self.host_addr:
            self.rejected["peer"] += 1
            return
        last = self.last_cmd_seq
        if last is not None and P.seq_ahead(seq, last) == 0:  # a duplicate or older
            self.c["stale_cmds"] += 1
            return
        self.last_cmd_seq = seq
        self.c["rx_cmd"] += 1
        if cmd.mode == P.Mode.DISABLE:
            self.last_cmd_rx_t = now
            if self.enabled:
                self._brake(P.Fault.HOST_DISABLE, now)
            return
        if cmd.flags & P.Flag.ENABLE_REQUEST and not (
            self.enabled and cmd.enable_id == self.active_id
        ):
            if self.estop or cmd.enable_id == 0 or cmd.enable_id in self.used_ids:
                self.c["enable_refused"] += 1
                return
            self.used_ids.add(cmd.enable_id)
            self.enabled, self.latched = True, False
            self.active_id = cmd.enable_id
            self.faults = 0
            self.brake_t = -1.0
            self.mode = int(P.Mode.HOLD)
            self.tau[:] = 0.0
            self.last_cmd_rx_t = now
            self.c["enables"] += 1
            return
        if not self.enabled or cmd.enable_id != self.active_id:
            self.c["ignored_cmds"] += 1
            return
        self.last_cmd_rx_t = now
        self.mode = int(cmd.mode) if cmd.mode in (P.Mode.HOLD, P.Mode.TORQUE) else int(P.Mode.HOLD)
        tau = cmd.tau
        if np.isfinite(tau).all():
            self.tau[:] = tau
        else:  # a non-finite torque never reaches the motors
            self.c["nonfinite_cmds"] += 1
            self.mode = int(P.Mode.HOLD)

    def _brake(self, why: int, now: float) -> None:
        self.enabled = False
        self.latched = True
        self.faults |= why
        self.brake_t = now
        self.mode = int(P.Mode.DISABLE)
        self.tau[:] = 0.0
        if self.sim.lifecycle is Lifecycle.ACTIVE:
            self.sim.deactivate()
        self.c["brakes"] += 1

    # ---------------------------------------------------------------- control channel
    def status(self) -> dict[str, Any]:
        now = self.now()
        return {
            "t": now,
            "t0": self.t0,
            "port": self.port,
            "enabled": self.enabled,
            "estop": self.estop,
            "latched": self.latched,
            "brake": self.sim.lifecycle is not Lifecycle.ACTIVE,
            "faults": self.faults,
            "brake_t": self.brake_t,
            "last_cmd_rx_t": self.last_cmd_rx_t,
            "last_cmd_seq": self.last_cmd_seq,
            "state_seq": self.state_seq,
            "q": [float(x) for x in self.sim.q],
            "sim_t": self.sim.t,
            "lateness_max_us": round(self.lateness_max * 1e6, 1),
            "counters": dict(self.c),
            "rejected": dict(self.rejected),
            "impairments": self.imp.as_dict(),
        }

    def _control(self, data: bytes, addr: Any) -> None:
        rid: Any = None
        try:
            msg = json.loads(data.decode("utf-8"))
            if not isinstance(msg, dict):
                raise ValueError("not an object")
            rid = msg.pop("id", None)
            op = msg.get("op", "status")
            if op == "set":
                for k, v in msg.items():
                    if k == "op":
                        continue
                    if k == "estop":
                        self._set_estop(bool(v))
                    elif k in ("freeze", "disconnect"):
                        setattr(self.imp, k, bool(v))
                    elif k in ("drop", "duplicate", "reorder"):
                        setattr(self.imp, k, min(max(float(v), 0.0), 1.0))
                    elif k in ("delay_ms", "jitter_ms"):
                        setattr(self.imp, k, min(max(float(v), 0.0), 1000.0))
                    else:
                        raise ValueError(f"unknown setting {k!r}")
            elif op == "quit":
                self.running = False
            elif op != "status":
                raise ValueError(f"unknown op {op!r}")
            reply: dict[str, Any] = {"ok": True, **self.status()}
        except Exception as e:
            self.c["bad_control"] += 1
            reply = {"ok": False, "error": str(e)}
        if rid is not None:
            reply["id"] = rid
        try:
            self.ctl.sendto(json.dumps(reply).encode(), addr)
        except OSError:
            self.c["tx_errors"] += 1

    def _set_estop(self, pressed: bool) -> None:
        if pressed and not self.estop:
            self._brake(P.Fault.ESTOP, self.now())
            if not self.enabled:
                self.latched = True
        self.estop = pressed

    def close(self) -> None:
        self.sock.close()
        self.ctl.close()


def _parse_q0(text: str | None) -> list[float] | None:
    if not text:
        return None
    vals = [float(x) for x in text.split(",")]
    if len(vals) != P.N_JOINTS:
        raise argparse.ArgumentTypeError(f"--q0 needs {P.N_JOINTS} comma-separated radians")
    return vals


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", type=int, required=True, help="UDP port for the link (0: any)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--control-port", type=int, default=0, help="fault-injection port (0: any)")
    p.add_argument("--drop", type=float, default=0.0, help="packet drop probability")
    p.add_argument("--delay-ms", type=float, default=0.0, help="one-way delay [ms]")
    p.add_argument("--jitter-ms", type=float, default=0.0, help="± uniform jitter [ms]")
    p.add_argument("--duplicate", type=float, default=0.0, help="duplicate probability")
    p.add_argument("--reorder", type=float, default=0.0, help="reorder probability")
    p.add_argument("--patient-height", type=float, default=1.75, help="[m]")
    p.add_argument("--patient-mass", type=float, default=75.0, help="[kg]")
    p.add_argument("--no-patient", action="store_true", help="the robot without an arm in it")
    p.add_argument("--q0", default=None, help="initial joint angles, 7 comma-separated rad")
    p.add_argument("--watchdog-ms", type=float, default=WATCHDOG_S * 1e3)
    p.add_argument("--seed", type=int, default=0, help="seed of the fault injection")
    p.add_argument("--duration", type=float, default=None, help="stop after [s]")
    p.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="stop when the process that started the emulator exits",
    )
    p.add_argument(
        "--realtime",
        action="store_true",
        help="ask for SCHED_FIFO (needs privileges; falls back silently, see the ready line)",
    )
    p.add_argument(
        "--cpus",
        type=parse_cpus,
        default=None,
        help="run only on these CPUs, e.g. 0 or 0,2-3 (the robot is another computer: on "
        "one host, keep it off the CPU the control loop is pinned to)",
    )


def parse_cpus(text: str) -> set[int]:
    """``"0,2-3"`` → ``{0, 2, 3}``; ``argparse.ArgumentTypeError`` in words otherwise."""
    cpus: set[int] = set()
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            cpus.update(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"CPUs as 0 or 0,2-3, not {text!r}") from None
    if not cpus or min(cpus) < 0:
        raise argparse.ArgumentTypeError(f"CPUs as 0 or 0,2-3, not {text!r}")
    return cpus


def run_from_args(args: argparse.Namespace) -> int:
    imp = Impairments(args.drop, args.delay_ms, args.jitter_ms, args.duplicate, args.reorder)
    emu = Emulator(
        args.host,
        args.port,
        args.control_port,
        patient=None if args.no_patient else (args.patient_height, args.patient_mass),
        q0=_parse_q0(args.q0),
        impairments=imp,
        watchdog_s=args.watchdog_ms * 1e-3,
        seed=args.seed,
    )
    if args.exit_with_parent:
        emu.parent_pid = os.getppid()
    if args.cpus is not None and hasattr(os, "sched_setaffinity"):
        # before the loop starts (and before the ready line): on a shared host a target
        # at SCHED_FIFO 50 on the control loop's CPU preempts that loop (40) every period;
        # measured here, loaded, both real-time sessions over the link then faulted
        try:
            os.sched_setaffinity(0, args.cpus)
        except OSError as e:
            print(f"emulator: cannot run on CPUs {sorted(args.cpus)}: {e}", file=sys.stderr)
            return 2
    rt = False
    if args.realtime and hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
            rt = True
        except OSError:
            rt = False
    ready = {
        "ready": True,
        "port": emu.port,
        "control_port": emu.control_port,
        "pid": os.getpid(),
        "t0": emu.t0,
        "realtime": rt,
        "cpus": sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
    }
    print(json.dumps(ready), flush=True)
    try:
        emu.run(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        emu.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m plant.link.emulator", description="Emulated ETS-MARSE robot target"
    )
    add_arguments(p)
    return run_from_args(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
