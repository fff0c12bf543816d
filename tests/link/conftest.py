"""Fixtures for the link tests: the emulator as a separate process on 127.0.0.1, and
a fake clock for the watchdog and staleness logic.

Each emulator binds port 0 (a free port) and reports the ports it got on its first
stdout line; teardown kills every started process by its PID. Every wait is bounded,
and generously (:data:`WAIT_S`): these waits are for events on a possibly loaded
machine, never timing windows.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.runtime.cpu import allowed_cpus, resolve_rt_cpu

ROOT = Path(__file__).resolve().parents[2]
WAIT_S = 30.0  # the bound on every wait for an event (a reply, a brake, a fault)
# an emulator's start (imports, robot model, compiled kernels: ~4 s idle) on a machine
# loaded by a CI hog and other engineers' suites; a bound, not a timing window
STARTUP_S = 120.0


class FakeClock:
    """A clock (a ``now()`` callable) that moves only when told: :meth:`advance`, or
    by ``step`` on every call (``step=0``: frozen).

    Hang guard: after ``guard_s`` of real time it raises, so code that would wait
    for ever on a frozen clock fails the test instead of hanging it (a guard, not a
    timing window: nothing is asserted about real time).
    """

    def __init__(self, t: float = 0.0, step: float = 0.0, guard_s: float = WAIT_S) -> None:
        self.t = t
        self.step = step
        self._guard = time.monotonic() + guard_s

    def __call__(self) -> float:
        if time.monotonic() > self._guard:
            raise RuntimeError("fake clock: the code under test waited too long (hang guard)")
        t = self.t
        self.t += self.step
        return t

    def advance(self, s: float) -> None:
        self.t += s


def wait_for(pred: Any, what: str, timeout: float = WAIT_S, poll: float = 0.005) -> Any:
    """Poll ``pred()`` until it returns something truthy (returned); bounded."""
    end = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > end:
            raise AssertionError(f"never happened within {timeout:.0f} s: {what}")
        time.sleep(poll)


def robot_cpus() -> set[int] | None:
    """The CPUs the emulated robot runs on: every allowed one but the control loops'
    (``EXOREHAB_RT_CPU=auto``), as a robot's own computer would be; None on one CPU.

    On a shared 2-core host the emulator (SCHED_FIFO 50) on the loop's CPU preempts the
    loop (40) every period: measured here with a CPU hog beside, both real-time
    sessions of ``test_a_whole_session_completes_over_the_link`` then faulted (356 and
    392 missed periods a second), where off it they completed (22-38 a second)."""
    rt = resolve_rt_cpu("auto")
    return None if rt is None else allowed_cpus() - {rt}


class Emu:
    """One emulator process and its control channel (off the control loops' CPU)."""

    def __init__(self, *args: str, port: int = 0) -> None:
        cmd = [sys.executable, "-m", "plant.link.emulator", "--port", str(port), "--realtime"]
        cmd += ["--exit-with-parent"]
        if (cpus := robot_cpus()) is not None:
            cmd += ["--cpus", ",".join(map(str, sorted(cpus)))]
        cmd += args
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT, env=dict(os.environ)
        )
        self.pid = self.proc.pid
        self._ctl: socket.socket | None = None
        assert self.proc.stdout is not None
        r, _, _ = select.select([self.proc.stdout], [], [], STARTUP_S)
        line = self.proc.stdout.readline() if r else b""
        if not line:
            rc = self.proc.poll()
            self.kill()
            err = self.proc.stderr.read().decode() if self.proc.stderr else ""
            why = f"exited with {rc}" if rc is not None else f"no ready line in {STARTUP_S:.0f} s"
            raise RuntimeError(f"emulator did not start ({why}): {err[-2000:]}")
        info = json.loads(line)
        self.port: int = info["port"]
        self.control_port: int = info["control_port"]
        self.t0: float = info["t0"]
        self.cpus: list[int] | None = info.get("cpus")
        self._ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._ctl.settimeout(0.5)
        self._id = 0

    def ctl(self, **msg: Any) -> dict[str, Any]:
        """Send one control request; return its reply. Retried every 0.5 s (every op
        is idempotent) for up to :data:`WAIT_S`; the request id tells a late reply to
        an earlier request from this one."""
        msg.setdefault("op", "set" if len(msg) else "status")
        self._id += 1
        msg["id"] = self._id
        data = json.dumps(msg).encode()
        sock = self._ctl
        assert sock is not None
        end = time.monotonic() + WAIT_S
        while time.monotonic() < end:
            sock.sendto(data, ("127.0.0.1", self.control_port))
            try:
                while True:
                    reply: dict[str, Any] = json.loads(sock.recv(65536))
                    if reply.get("id") == self._id:
                        return reply
            except TimeoutError:
                continue
        raise TimeoutError("emulator control channel did not answer")

    def status(self) -> dict[str, Any]:
        return self.ctl(op="status")

    def alive(self) -> bool:
        return self.proc.poll() is None

    def kill(self, wait: bool = True) -> float:
        """SIGKILL by PID; return ``time.perf_counter()`` at the kill. ``wait=False``
        returns at once (reaped at teardown), so a loop timing the kill keeps running."""
        t = time.perf_counter()
        if self.proc.poll() is None:
            os.kill(self.pid, signal.SIGKILL)
        if not wait:
            return t
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5)
        if self._ctl is not None:
            self._ctl.close()
        return t


@pytest.fixture
def emulator() -> Iterator[Any]:
    """``emulator(*args, port=0) -> Emu``; every process is killed at teardown."""
    started: list[Emu] = []

    def start(*args: str, port: int = 0) -> Emu:
        e = Emu(*args, port=port)
        started.append(e)
        return e

    yield start
    for e in started:
        e.kill()


@pytest.fixture
def procs() -> Iterator[list[subprocess.Popen[bytes]]]:
    """Other child processes (a host); killed by PID at teardown."""
    out: list[subprocess.Popen[bytes]] = []
    yield out
    for p in out:
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=5)
