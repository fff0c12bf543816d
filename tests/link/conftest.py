"""Fixtures for the link tests: the emulator as a separate process on 127.0.0.1.

Each emulator binds port 0 (a free port) and reports the ports it got on its first
stdout line; teardown kills every started process by its PID. Every wait is bounded.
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

ROOT = Path(__file__).resolve().parents[2]


class Emu:
    """One emulator process and its control channel."""

    def __init__(self, *args: str, port: int = 0) -> None:
        cmd = [sys.executable, "-m", "plant.link.emulator", "--port", str(port), "--realtime"]
        cmd += ["--exit-with-parent"]
        cmd += args
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT, env=dict(os.environ)
        )
        self.pid = self.proc.pid
        assert self.proc.stdout is not None
        r, _, _ = select.select([self.proc.stdout], [], [], 20.0)
        line = self.proc.stdout.readline() if r else b""
        if not line:
            self.kill()
            err = self.proc.stderr.read().decode() if self.proc.stderr else ""
            raise RuntimeError(f"emulator did not start: {err[-2000:]}")
        info = json.loads(line)
        self.port: int = info["port"]
        self.control_port: int = info["control_port"]
        self.t0: float = info["t0"]
        self._ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._ctl.settimeout(0.5)

    def ctl(self, **msg: Any) -> dict[str, Any]:
        """Send one control request; return the reply (bounded retries)."""
        msg.setdefault("op", "set" if len(msg) else "status")
        data = json.dumps(msg).encode()
        for _ in range(4):
            self._ctl.sendto(data, ("127.0.0.1", self.control_port))
            try:
                reply: dict[str, Any] = json.loads(self._ctl.recv(65536))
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
