"""``bench_link()``: the link's figures on this machine (``exorehab bench --only link``).

Starts the emulator as a separate process on 127.0.0.1 (a free port), then runs the
same short exercise twice with the same loop and the same law:

- over the link: ``HardwarePlant`` paced by :class:`LinkClock` in real time;
- in process: ``SimulatedPlant`` (same robot, same patient, same start), free-running.

The exercise is the first half of the library's elbow flexion (J4 10° → 100°,
min-jerk, 5 s; the other joints at 0 — ``control.trajectories`` "elbow-flexion"
for t ≤ 5 s), and the law is PD + gravity with ``control``'s default ``pd-gravity``
gains (both checked against ``control`` in ``tests/link``). They are written out here
because ``plant`` may not import ``control``.

Figures: ``rtt_p50_us``/``rtt_p99_us`` — network round trip (command sent → the state
echoing it received, minus the time the command waited on the target for its next
period); ``rtt_total_p50_us`` includes that wait; ``rate_hz`` — state packets
received per second during the run (``tx_hz``: commands sent); ``iae_link`` and
``iae_inprocess`` — ∫|q − q_ref| dt per joint [rad·s].
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from ..types import JointCommand, Plant
from .hardware import HardwarePlant, LinkClock, realtime_priority

__all__ = ["KD", "KP", "bench_link", "elbow_reference"]

Vec = npt.NDArray[np.float64]

KP = np.array([400.0, 400.0, 200.0, 200.0, 50.0, 50.0, 50.0])  # [N·m/rad]
KD = np.array([20.0, 20.0, 10.0, 10.0, 2.5, 2.5, 2.5])  # [N·m·s/rad]
Q_START = np.radians([0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
Q_END = np.radians([0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0])


def elbow_reference(t: float, duration: float = 5.0) -> tuple[Vec, Vec]:
    """Min-jerk ``Q_START → Q_END`` in ``duration`` s: ``(q, qd)`` at ``t``."""
    tau = min(max(t / duration, 0.0), 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    ds = 30.0 * tau * tau * (1.0 - tau) ** 2 / duration
    d = Q_END - Q_START
    return Q_START + d * s, d * ds


def _run(
    plant: Plant, gravity: Callable[[Vec], Vec], seconds: float, wait: Callable[[float], object]
) -> Vec:
    """The loop: read → PD+gravity → write, ``seconds`` long; returns the IAE (7,)."""
    dt = plant.dt
    n = round(seconds / dt)
    e = np.zeros((n, 7))
    for k in range(n):
        s = plant.read()
        q_ref, qd_ref = elbow_reference(k * dt, seconds)
        err = s.q - q_ref
        e[k] = err
        plant.write(JointCommand(gravity(s.q) - KP * err - KD * (s.qd - qd_ref)))
        wait((k + 1) * dt)
    a = np.abs(e)
    return np.sum(0.5 * (a[1:] + a[:-1]), axis=0) * dt


def bench_link(seconds: float = 5.0, host: str = "127.0.0.1") -> dict[str, object]:
    """RTT, packet rate and IAE over the link vs in process (see the module doc)."""
    from .. import PatientProfile, SimConfig, SimulatedPlant, load_robot

    robot = load_robot("ets-marse")
    cmd = [sys.executable, "-m", "plant.link.emulator", "--port", "0", "--host", host]
    cmd += ["--realtime", "--exit-with-parent", "--q0", ",".join(f"{x:.12f}" for x in Q_START)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        assert proc.stdout is not None
        r, _, _ = select.select([proc.stdout], [], [], 30.0)
        line = proc.stdout.readline() if r else b""
        if not line:
            raise RuntimeError("the link emulator did not start")
        info = json.loads(line)
        plant = HardwarePlant(host, int(info["port"]))
        plant.configure()
        gravity = robot.gravity
        gravity(Q_START)  # first calls are slow: not inside the enable → torque window
        rx0, tx0 = plant.link_stats["rx"], plant.link_stats["tx"]
        with realtime_priority() as rt:
            plant.activate()
            clock = LinkClock(plant)
            t0 = clock.now()
            w0 = time.perf_counter()
            iae_link = _run(plant, gravity, seconds, lambda t: clock.wait_until(t0 + t))
            wall = time.perf_counter() - w0
        stats = plant.link_stats
        plant.close()
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
    sim = SimulatedPlant(robot, SimConfig(), PatientProfile(1.75, 75.0), q0=Q_START)
    sim.configure()
    sim.activate()
    iae_in = _run(sim, gravity, seconds, lambda t: None)
    rx, tx = stats["rx"], stats["tx"]
    assert isinstance(rx, int) and isinstance(tx, int) and isinstance(rx0, int)
    assert isinstance(tx0, int)
    return {
        "rtt_p50_us": stats["rtt_p50_us"],
        "rtt_p99_us": stats["rtt_p99_us"],
        "rtt_total_p50_us": stats["rtt_total_p50_us"],
        "rate_hz": round((rx - rx0) / wall, 1),
        "tx_hz": round((tx - tx0) / wall, 1),
        "gaps": stats["gaps"],
        "host_realtime": rt,
        "target_realtime": bool(info.get("realtime")),
        "iae_link": [round(float(x), 6) for x in iae_link],
        "iae_inprocess": [round(float(x), 6) for x in iae_in],
    }


if __name__ == "__main__":
    print(json.dumps({"link": bench_link()}))
