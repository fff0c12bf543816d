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

Then, on the same link, the two real-time safety figures:

- ``watchdog_brake_ms``: the host stops writing (keeps reading); the target brakes
  this long after the last command it got, on its own clock (the rule fires between
  ``watchdog_ms - dt`` and ``watchdog_ms`` when its periods come on time: 9-10 ms);
  ``host_stop_to_brake_ms``: the same from the moment the host stopped, on the host's
  clock (the emulator's ``t0`` is the same system-wide monotonic clock on Linux);
- ``kill_detect_ms``: the emulator is killed (SIGKILL) while the host runs; the host
  latches its ``stale`` fault this long after (the limit is ``stale_ms``).

Figures: ``rtt_p50_us``/``rtt_p99_us`` — network round trip (command sent → the state
echoing it received, minus the time the command waited on the target for its next
period); ``rtt_total_p50_us`` includes that wait; ``rate_hz`` — state packets
received per second during the run (``tx_hz``: commands sent); ``iae_link`` and
``iae_inprocess`` — ∫|q − q_ref| dt per joint [rad·s]; ``err_max_link_rad`` /
``err_max_inprocess_rad`` — the worst |q − q_ref| of any joint; ``cycles`` — periods
the exercise ran over the link (all of them unless a fault ended it); ``faults`` —
link faults that were not asked for (e.g. the target's watchdog braking during a host
stall: the figures are then of the part that ran, and a figure that could not be
measured is ``None``). The bench reports such faults; it never fails on them.

These are real-time figures of this machine, measured here and not asserted in the
gating tests (``tests/link`` tests the watchdog and stale logic on a fake clock and
checks that this bench runs and reports every figure, with tolerant limits).
"""

from __future__ import annotations

import contextlib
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

from ..types import JointCommand, Lifecycle, Plant
from .errors import LinkError
from .hardware import HardwarePlant, LinkClock, realtime_priority

__all__ = ["FIGURES", "KD", "KP", "bench_link", "elbow_reference"]

Vec = npt.NDArray[np.float64]

KP = np.array([400.0, 400.0, 200.0, 200.0, 50.0, 50.0, 50.0])  # [N·m/rad]
KD = np.array([20.0, 20.0, 10.0, 10.0, 2.5, 2.5, 2.5])  # [N·m·s/rad]
Q_START = np.radians([0.0, 0.0, 0.0, 10.0, 0.0, 0.0, 0.0])
Q_END = np.radians([0.0, 0.0, 0.0, 100.0, 0.0, 0.0, 0.0])
WAIT_S = 30.0  # bound on every wait for an event (a brake, a fault) on a loaded machine

# every key bench_link() returns, in order
FIGURES = (
    "rtt_p50_us",
    "rtt_p99_us",
    "rtt_total_p50_us",
    "rate_hz",
    "tx_hz",
    "gaps",
    "cycles",
    "host_realtime",
    "target_realtime",
    "iae_link",
    "iae_inprocess",
    "err_max_link_rad",
    "err_max_inprocess_rad",
    "watchdog_ms",
    "stale_ms",
    "watchdog_brake_ms",
    "host_stop_to_brake_ms",
    "kill_detect_ms",
    "faults",
)


def elbow_reference(t: float, duration: float = 5.0) -> tuple[Vec, Vec]:
    """Min-jerk ``Q_START → Q_END`` in ``duration`` s: ``(q, qd)`` at ``t``."""
    tau = min(max(t / duration, 0.0), 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    ds = 30.0 * tau * tau * (1.0 - tau) ** 2 / duration
    d = Q_END - Q_START
    return Q_START + d * s, d * ds


def _run(
    plant: Plant, gravity: Callable[[Vec], Vec], seconds: float, wait: Callable[[float], object]
) -> tuple[Vec, float, int, str | None]:
    """The loop: read → PD+gravity → write, ``seconds`` long, or until a link fault.

    Returns the IAE (7,), the worst |e| [rad], the periods run and the fault (if any).
    """
    dt = plant.dt
    n = round(seconds / dt)
    e = np.zeros((n, 7))
    k, fault = 0, None
    for k in range(n):
        s = plant.read()
        q_ref, qd_ref = elbow_reference(k * dt, seconds)
        err = s.q - q_ref
        e[k] = err
        try:
            plant.write(JointCommand(gravity(s.q) - KP * err - KD * (s.qd - qd_ref)))
        except LinkError as exc:
            fault = str(exc)
            break
        wait((k + 1) * dt)
    else:
        k = n
    a = np.abs(e[: max(k, 1)])
    iae = np.sum(0.5 * (a[1:] + a[:-1]), axis=0) * dt
    return iae, float(a.max()), k, fault


def _hold(plant: HardwarePlant, clock: LinkClock, gravity: Callable[[Vec], Vec], n: int) -> None:
    """``n`` periods of PD+gravity hold where the arm is (raises on a link fault)."""
    q0 = plant.read().q.copy()
    t0 = clock.now()
    for k in range(n):
        s = plant.read()
        plant.write(JointCommand(gravity(s.q) + KP * (q0 - s.q) - KD * s.qd))
        clock.wait_until(t0 + (k + 1) * plant.dt)


def _measure_watchdog(
    plant: HardwarePlant, clock: LinkClock, gravity: Callable[[Vec], Vec], target_t0: float
) -> tuple[float | None, float | None]:
    """The host stops writing: ``(watchdog_brake_ms, host_stop_to_brake_ms)``."""
    plant.activate()
    _hold(plant, clock, gravity, 100)
    t_stop = time.perf_counter()  # no more commands from here; the host keeps reading
    while plant.fault is None and time.perf_counter() - t_stop < WAIT_S:
        clock.wait_until(clock.now() + plant.dt)
        plant.read()
    st = plant.fault_state
    if plant.fault is None or plant.fault.kind != "target_brake" or st is None:
        raise LinkError(f"the target did not brake as expected: {plant.fault}", "bench")
    if st.brake_t < 0:
        return None, None
    gap = (st.brake_t - st.last_cmd_rx_t) * 1e3
    return round(gap, 3), round((target_t0 + st.brake_t - t_stop) * 1e3, 3)


def _measure_kill(
    plant: HardwarePlant,
    clock: LinkClock,
    gravity: Callable[[Vec], Vec],
    proc: subprocess.Popen[bytes],
) -> float:
    """Kill the target while the host runs: ms until the host's ``stale`` fault."""
    plant.activate()
    _hold(plant, clock, gravity, 100)
    t_kill = time.perf_counter()
    os.kill(proc.pid, signal.SIGKILL)
    while plant.fault is None and time.perf_counter() - t_kill < WAIT_S:
        s = plant.read()
        with contextlib.suppress(LinkError):
            plant.write(JointCommand(gravity(s.q)))
        clock.wait_until(clock.now() + plant.dt)
    if plant.fault is None or plant.fault.kind != "stale":
        raise LinkError(f"the host did not see the target go: {plant.fault}", "bench")
    return round((plant.fault_t - t_kill) * 1e3, 3)


def bench_link(
    seconds: float = 5.0,
    host: str = "127.0.0.1",
    watchdog_ms: float = 10.0,
    stale_ms: float = 10.0,
) -> dict[str, object]:
    """RTT, packet rate and IAE over the link vs in process, then the watchdog and
    kill-detection times (see the module doc). ``watchdog_ms`` (the target's) and
    ``stale_ms`` (the host's) are the product's 10 ms by default."""
    from .. import PatientProfile, SimConfig, SimulatedPlant, load_robot

    robot = load_robot("ets-marse")
    dt = 1e-3
    cmd = [sys.executable, "-m", "plant.link.emulator", "--port", "0", "--host", host]
    cmd += ["--realtime", "--exit-with-parent", "--watchdog-ms", f"{watchdog_ms:g}"]
    cmd += ["--q0", ",".join(f"{x:.12f}" for x in Q_START)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    faults: list[str] = []
    brake_ms = stop_brake_ms = kill_ms = None
    try:
        assert proc.stdout is not None
        r, _, _ = select.select([proc.stdout], [], [], WAIT_S)
        line = proc.stdout.readline() if r else b""
        if not line:
            raise RuntimeError("the link emulator did not start")
        info = json.loads(line)
        # the handshake and enable timeouts are not figures here: generous, so a loaded
        # machine gives figures (or reported faults) rather than a failed bench
        plant = HardwarePlant(
            host,
            int(info["port"]),
            dt,
            stale_periods=max(1, round(stale_ms * 1e-3 / dt)),
            handshake_timeout=WAIT_S,
            enable_timeout=5.0,
        )
        plant.configure()
        gravity = robot.gravity
        gravity(Q_START)  # first calls are slow: not inside the enable → torque window
        rx0, tx0 = plant.link_stats["rx"], plant.link_stats["tx"]
        with realtime_priority() as rt:
            plant.activate()
            clock = LinkClock(plant)
            t0 = clock.now()
            w0 = time.perf_counter()
            iae_link, err_link, cycles, fault = _run(
                plant, gravity, seconds, lambda t: clock.wait_until(t0 + t)
            )
            wall = time.perf_counter() - w0
            stats = plant.link_stats
            if fault is not None:
                faults.append(f"exercise: {fault}")
            try:
                brake_ms, stop_brake_ms = _measure_watchdog(
                    plant, clock, gravity, float(info["t0"])
                )
            except LinkError as exc:
                faults.append(f"watchdog: {exc}")
            try:
                kill_ms = _measure_kill(plant, clock, gravity, proc)
            except LinkError as exc:
                faults.append(f"kill: {exc}")
        if plant.lifecycle is not Lifecycle.UNCONFIGURED:
            plant.close()
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)
    sim = SimulatedPlant(robot, SimConfig(), PatientProfile(1.75, 75.0), q0=Q_START)
    sim.configure()
    sim.activate()
    iae_in, err_in, _, _ = _run(sim, gravity, seconds, lambda t: None)
    rx, tx = stats["rx"], stats["tx"]
    assert isinstance(rx, int) and isinstance(tx, int) and isinstance(rx0, int)
    assert isinstance(tx0, int)
    out: dict[str, object] = {
        "rtt_p50_us": stats["rtt_p50_us"],
        "rtt_p99_us": stats["rtt_p99_us"],
        "rtt_total_p50_us": stats["rtt_total_p50_us"],
        "rate_hz": round((rx - rx0) / wall, 1),
        "tx_hz": round((tx - tx0) / wall, 1),
        "gaps": stats["gaps"],
        "cycles": cycles,
        "host_realtime": rt,
        "target_realtime": bool(info.get("realtime")),
        "iae_link": [round(float(x), 6) for x in iae_link],
        "iae_inprocess": [round(float(x), 6) for x in iae_in],
        "err_max_link_rad": round(err_link, 6),
        "err_max_inprocess_rad": round(err_in, 6),
        "watchdog_ms": float(watchdog_ms),
        "stale_ms": float(stale_ms),
        "watchdog_brake_ms": brake_ms,
        "host_stop_to_brake_ms": stop_brake_ms,
        "kill_detect_ms": kill_ms,
        "faults": faults,
    }
    assert tuple(out) == FIGURES
    return out


if __name__ == "__main__":
    print(json.dumps({"link": bench_link()}))
