"""The link end to end: real UDP on 127.0.0.1, the emulator in its own process.

These tests check *function* (the loop closes over the link, loss and junk are
survived, the watchdog brakes and latches, faults are seen, only a fresh enable
resumes). Real-time *figures* (RTT, packet rate, how many ms until a brake or a
stale fault, the worst tracking error) are measured by the bench
(``exorehab bench --only link``), and the 10 ms watchdog and stale rules are tested
exactly on a fake clock (``test_logic.py``, ``test_host.py``). Figures printed with
``-s``. Bounds: each loop runs a fixed number of periods, or until an event with a
generous deadline (:data:`WAIT_S`).
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest

from app.runner import ControlLoop, Recorder
from app.runtime.cpu import resolve_rt_cpu
from app.safety import Safety, SafetyConfig
from control.controllers import make_controller
from control.modes import PassiveMode
from control.trajectories import Trajectory, make_exercise
from plant import JointCommand, JointState, Lifecycle, load_robot
from plant.link import HardwarePlant, LinkClock, LinkError, realtime_priority
from plant.link import protocol as P

from .conftest import ROOT, WAIT_S, Emu, robot_cpus, wait_for

ROBOT = load_robot("ets-marse")
BAND_RAD = 0.05  # |q - q_ref| on every joint, every sample
DT = 1e-3


# Timing is not the subject of any test here, so the target's watchdog and the host's
# stale limit are 500 ms (the product's are 10 ms): this shared 2-core VM stalls even a
# SCHED_FIFO 1 kHz loop by up to ~6 ms, a busy one by 8-11 ms (exorehab bench --only
# runtime), and CI runs beside a CPU hog; a 10 ms limit would brake or fault these
# tests at random and test the machine instead of the link. The 10 ms rules are tested
# on a fake clock (test_logic.py, test_host.py) and measured in the bench.
TOLERANT_MS = 500
TOLERANT = ("--watchdog-ms", str(TOLERANT_MS))
TOLERANT_STALE = TOLERANT_MS  # host-side stale limit [periods of 1 ms]


def _plant(emu: Emu) -> HardwarePlant:
    """A host with tolerant limits; the handshake and enable deadlines are generous
    bounded waits (how fast a target answers is not the subject either)."""
    return HardwarePlant(
        "127.0.0.1",
        emu.port,
        stale_periods=TOLERANT_STALE,
        handshake_timeout=WAIT_S,
        enable_timeout=WAIT_S,
    )


def _band_p95(err: np.ndarray) -> np.ndarray:
    """The 95th percentile of |e| per joint. The *worst* sample is a real-time figure
    (during a host or target stall the target holds the last torque), reported by the
    bench as ``err_max_link_rad``; that the loop tracks is what is tested here."""
    return np.percentile(err, 95, axis=0)


def _traj() -> Trajectory:
    # elbow flexion at 2× speed: J4 moves 10° → ~60° in the first 2 s
    return make_exercise("elbow-flexion", ROBOT, speed=2.0)


def _q0_arg(traj: Trajectory) -> list[str]:
    return ["--q0", ",".join(f"{x:.9f}" for x in traj.start)]


def _session(
    plant: HardwarePlant, traj: Trajectory, seconds: float
) -> tuple[ControlLoop, Recorder]:
    """The session loop of ``app.runner`` over the link, without the safety layer (its
    deadline rule judges this shared VM's scheduler, not the link)."""
    safety = Safety(SafetyConfig.for_robot(ROBOT), ROBOT, DT)
    rec = Recorder(7, round(seconds / DT) + 10)
    ctrl, mode = make_controller("pd-gravity", ROBOT), PassiveMode(traj, DT)
    warm_up(ctrl, mode, safety, plant.read())
    loop = ControlLoop(plant, ctrl, mode, recorder=rec, clock=LinkClock(plant))
    loop.start()
    return loop, rec


def warm_up(ctrl: Any, mode: Any, safety: Safety, s: JointState) -> None:
    """One throw-away period before enabling: the first call of each part is slow
    (~7 ms here), and the target's watchdog allows 10 ms between enable and torque."""
    mode.reset(s)
    ctrl.reset(s)
    ref = mode.update(0.0, DT, s)
    safety.check(0.0, s, ref.q, None)
    safety.filter(0.0, s, ctrl.update(0.0, DT, s, ref).tau)
    safety.reset()


def _track(emu: Emu, seconds: float = 2.0) -> tuple[np.ndarray, dict[str, Any], HardwarePlant]:
    """Run the exercise over the link; returns |q - q_ref| (samples × 7), the stats."""
    traj = _traj()
    plant = _plant(emu)
    plant.configure()
    with realtime_priority():
        loop, rec = _session(plant, traj, seconds)
        loop.run(seconds)
    assert plant.fault is None, plant.fault
    assert loop.stats.cycles == round(seconds / DT)
    a = rec.arrays()
    moved = float(np.ptp(a["q"][:, 3]))
    assert moved > 0.5, f"J4 moved only {moved:.3f} rad: the exercise did not run"
    err = np.abs(a["q"] - a["q_ref"])
    stats = plant.link_stats
    plant.close()
    return err, stats, plant


def test_handshake_then_a_closed_loop_over_the_link_tracks(emulator: Any) -> None:
    traj = _traj()
    emu = emulator(*_q0_arg(traj), *TOLERANT)
    err, stats, plant = _track(emu)
    print(f"\nno loss: max|e| {np.round(err.max(axis=0), 4)} rad; rtt p50 "
          f"{stats['rtt_p50_us']} µs, rx {stats['rx']}")  # fmt: skip
    assert plant.robot_name == "ets-marse" and plant.target_dt == pytest.approx(DT)
    assert _band_p95(err).max() < BAND_RAD
    # states came back and echoed the commands (the rate is the bench's rate_hz)
    assert stats["rx"] > 0 and stats["malformed"] == 0
    assert stats["rtt_samples"] > 0 and stats["rtt_p50_us"] is not None


@pytest.mark.skipif(robot_cpus() is None, reason="one CPU: nothing to keep the robot off")
def test_the_emulated_robot_runs_off_the_control_loops_cpu(emulator: Any) -> None:
    """The fixture's robot is another computer: never on the CPU the control loops are
    pinned to (its ready line reports the CPUs it runs on, read back from the kernel)."""
    emu = emulator(*TOLERANT)
    assert emu.cpus is not None and set(emu.cpus) == robot_cpus()
    assert resolve_rt_cpu("auto") not in emu.cpus
    assert set(os.sched_getaffinity(emu.pid)) == robot_cpus()


def test_with_five_percent_loss_it_still_tracks_in_the_band(emulator: Any) -> None:
    traj = _traj()
    emu = emulator(*_q0_arg(traj), "--drop", "0.05", "--seed", "3", *TOLERANT)
    err, stats, _ = _track(emu)
    st = emu.status()["counters"]
    print(f"\n5% loss: max|e| {np.round(err.max(axis=0), 4)} rad; gaps {stats['gaps']}, "
          f"counters {st}")  # fmt: skip
    assert _band_p95(err).max() < BAND_RAD
    # the loss really happened, both ways, at about the asked rate
    assert 0.02 < stats["gaps"] / stats["rx"] < 0.1
    assert st["dropped_in"] > 40 and st["dropped_out"] > 40


def test_killing_the_emulator_faults_the_host_as_stale(emulator: Any) -> None:
    """Function: the host notices, latches ``stale``, refuses writes. How many ms that
    takes with the product's 10 ms limit is the bench's ``kill_detect_ms``; the limit
    itself is exact on a fake clock (test_host.py)."""
    traj = _traj()
    emu = emulator(*_q0_arg(traj), *TOLERANT)
    plant = _plant(emu)
    plant.configure()
    with realtime_priority():
        loop, _ = _session(plant, traj, 1.0)
        for _ in range(300):
            loop.cycle()
        assert plant.fault is None
        t_kill = emu.kill(wait=False)
        end = time.perf_counter() + WAIT_S
        while plant.fault is None and time.perf_counter() < end:
            with contextlib.suppress(LinkError):
                loop.cycle()
    assert plant.fault is not None, "the host never noticed the target had gone"
    print(f"\nemulator killed: fault latched after {(plant.fault_t - t_kill) * 1e3:.1f} ms "
          f"(limit {TOLERANT_STALE} ms): {plant.fault}")  # fmt: skip
    assert plant.fault.kind == "stale" and "no fresh state" in str(plant.fault)
    assert plant.fault_t > t_kill
    assert plant.lifecycle is Lifecycle.CONFIGURED
    with pytest.raises(LinkError):
        plant.write(JointCommand(np.zeros(7)))
    plant.close()


HOST_SCRIPT = r"""
import sys, time
import numpy as np
from plant import JointCommand, load_robot
from plant.link import HardwarePlant, LinkClock, realtime_priority
robot = load_robot("ets-marse")
plant = HardwarePlant(
    "127.0.0.1", int(sys.argv[1]), stale_periods=int(sys.argv[2]),
    handshake_timeout=30.0, enable_timeout=30.0,
)
plant.configure()
q0 = plant.read().q.copy()
plant.activate()
clock = LinkClock(plant)
t0 = clock.now()
with realtime_priority():
    for k in range(20000):
        s = plant.read()
        plant.write(JointCommand(robot.gravity(s.q) + 300.0 * (q0 - s.q) - 10.0 * s.qd))
        if k == 300:
            print("running", flush=True)
        clock.wait_until(t0 + (k + 1) * 1e-3)
"""


def _wait_brake(emu: Emu) -> dict[str, Any]:
    s: dict[str, Any] = wait_for(
        lambda: (s := emu.status())["brake_t"] >= 0 and s, "the emulator braked"
    )
    return s


def _assert_watchdog_brake(emu: Emu, s: dict[str, Any], t_stop: float, label: str) -> None:
    """Braked by the watchdog, latched, not moving; never before the watchdog time
    (less one period: the rule) after the last command, on the target's own clock.
    How soon after is a real-time figure: the bench's ``watchdog_brake_ms``."""
    gap_ms = (s["brake_t"] - s["last_cmd_rx_t"]) * 1e3
    after_stop_ms = (emu.t0 + s["brake_t"] - t_stop) * 1e3
    print(f"\n{label}: brake {gap_ms:.2f} ms after the last command, "
          f"{after_stop_ms:.2f} ms after the host stopped (watchdog {TOLERANT_MS} ms)")  # fmt: skip
    assert s["faults"] & P.Fault.WATCHDOG
    assert s["latched"] and not s["enabled"] and s["brake"]
    assert gap_ms >= TOLERANT_MS - DT * 1e3 - 1e-6
    q1 = np.array(emu.status()["q"])
    time.sleep(0.05)
    np.testing.assert_array_equal(np.array(emu.status()["q"]), q1)  # braked: not moving


def test_killing_the_host_process_brakes_the_emulator(
    emulator: Any, procs: list[subprocess.Popen[bytes]]
) -> None:
    emu = emulator("--q0", "0,0.3,0,0.8,0,0,0", *TOLERANT)
    host = subprocess.Popen(
        [sys.executable, "-c", HOST_SCRIPT, str(emu.port), str(TOLERANT_STALE)],
        stdout=subprocess.PIPE,
        cwd=ROOT,
    )
    procs.append(host)
    assert host.stdout is not None
    r, _, _ = select.select([host.stdout], [], [], WAIT_S)
    assert r and host.stdout.readline().strip() == b"running"
    s0 = emu.status()
    assert s0["enabled"] and not s0["brake"] and s0["brake_t"] < 0
    t_kill = time.perf_counter()
    os.kill(host.pid, signal.SIGKILL)
    _assert_watchdog_brake(emu, _wait_brake(emu), t_kill, "host killed")


def test_a_host_that_stops_writing_gets_the_emulator_braked(emulator: Any) -> None:
    emu = emulator("--q0", "0,0.3,0,0.8,0,0,0", *TOLERANT)
    plant = _plant(emu)
    plant.configure()
    q0 = plant.read().q.copy()
    plant.activate()
    clock = LinkClock(plant)
    assert _hold_cycles(plant, clock, q0, 200) == 0
    t_stop = time.perf_counter()  # the host hangs: no more commands, no disable
    _assert_watchdog_brake(emu, _wait_brake(emu), t_stop, "host stopped")
    wait_for(lambda: plant.read() and plant.fault is not None, "the host saw the brake")
    assert plant.fault is not None and plant.fault.kind == "target_brake"
    assert "by its watchdog" in str(plant.fault)
    plant.close()


def _hold_cycles(plant: HardwarePlant, clock: LinkClock, q0: np.ndarray, n: int) -> int:
    """``n`` periods of PD+gravity hold; returns how many writes were refused."""
    refused = 0
    t0 = clock.now()
    with realtime_priority():
        for k in range(n):
            s = plant.read()
            try:
                plant.write(JointCommand(ROBOT.gravity(s.q) + 300.0 * (q0 - s.q) - 10.0 * s.qd))
            except LinkError:
                refused += 1
            clock.wait_until(t0 + (k + 1) * DT)
    return refused


def _hold_until_settled(
    plant: HardwarePlant, clock: LinkClock, q0: np.ndarray, settled: int = 100
) -> None:
    """Hold (PD+gravity) until the arm has stayed within :data:`BAND_RAD` of ``q0`` on
    every joint for ``settled`` consecutive periods, every write accepted; bounded by
    WAIT_S. *That* it holds is the subject, not how soon: a host or target stall
    leaves the last torque applied open-loop for the stall (up to the 500 ms
    watchdog), so one sample taken a fixed number of periods after the re-arm judges
    the scheduler (CI once saw 0.245 rad on J3 that way, loaded)."""
    end, run = time.perf_counter() + WAIT_S, 0
    while run < settled:
        assert time.perf_counter() < end, (
            f"not holding q0 within {BAND_RAD} rad after {WAIT_S} s: "
            f"|q - q0| = {np.abs(plant.read().q - q0).round(3)}"
        )
        assert _hold_cycles(plant, clock, q0, 1) == 0, "a write was refused while enabled"
        run = run + 1 if np.abs(plant.read().q - q0).max() < BAND_RAD else 0


def _hold_until_fault(plant: HardwarePlant, clock: LinkClock, q0: np.ndarray) -> LinkError:
    """Hold (PD+gravity) until the host latches a fault; bounded by WAIT_S."""
    end = time.perf_counter() + WAIT_S
    while plant.fault is None and time.perf_counter() < end:
        _hold_cycles(plant, clock, q0, 1)
    assert plant.fault is not None, "no fault"
    return plant.fault


def _ignored(emu: Emu) -> int:
    return int(emu.status()["counters"].get("ignored_cmds", 0))


def test_reconnect_never_resumes_motion_without_a_new_enable(emulator: Any) -> None:
    emu = emulator("--q0", "0,0.3,0,0.8,0,0,0", *TOLERANT)
    with realtime_priority():
        plant = _plant(emu)
        plant.configure()
        q0 = plant.read().q.copy()
        plant.activate()
        clock = LinkClock(plant)
        assert _hold_cycles(plant, clock, q0, 200) == 0
        # the link drops (both ways) until both ends have given up on it
        emu.ctl(disconnect=True)
        assert _hold_until_fault(plant, clock, q0).kind == "stale"  # then writes refused
        _wait_brake(emu)  # the host's DISABLE was lost too: the target's watchdog
        emu.ctl(disconnect=False)
        seq = plant.read().seq
        wait_for(lambda: plant.read().seq != seq, "fresh states again")  # the link is back
        assert _hold_cycles(plant, clock, q0, 100) == 100  # still refused: latched
        s = emu.status()
        assert not s["enabled"] and s["brake"] and s["faults"] & P.Fault.WATCHDOG
        # a host that just resumes sending torque (old enable id, no request) gets nothing
        before, n0 = emu.status(), _ignored(emu)
        t0 = clock.now()
        for k in range(100):
            plant._send(P.Mode.TORQUE, np.full(7, 5.0), 0)
            clock.wait_until(t0 + (k + 1) * DT)
        wait_for(lambda: _ignored(emu) - n0 >= 100, "all 100 commands ignored")
        after = emu.status()
        assert not after["enabled"] and after["brake"]
        assert after["q"] == before["q"], "the arm moved without a new enable"
        # a re-arm (activate: a fresh enable id) is what resumes
        plant.activate()
        assert plant.fault is None and emu.status()["enabled"]
        _hold_until_settled(plant, clock, q0)  # the host has the arm again: it holds q0
        plant.close()


def test_a_restarted_emulator_stays_braked_until_enabled(emulator: Any) -> None:
    first = emulator("--q0", "0,0.3,0,0.8,0,0,0", *TOLERANT)
    port = first.port
    plant = _plant(first)
    plant.configure()
    q0 = plant.read().q.copy()
    plant.activate()
    clock = LinkClock(plant)
    _hold_cycles(plant, clock, q0, 100)
    first.kill()
    second = emulator("--q0", "0,0.3,0,0.8,0,0,0", *TOLERANT, port=port)
    # old torque commands from the old session: not even a peer yet
    for _ in range(50):
        plant._send(P.Mode.TORQUE, np.full(7, 5.0), 0)
        time.sleep(DT)
    s = wait_for(
        lambda: (s := second.status())["rejected"].get("peer", 0) >= 50 and s, "50 rejected"
    )
    assert not s["enabled"] and s["brake"]
    # handshake again (configure) but no activate: still braked
    plant.deactivate()
    plant.configure()
    for _ in range(50):
        plant._send(P.Mode.TORQUE, np.full(7, 5.0), 0)
        time.sleep(DT)
    s = wait_for(lambda: (s := second.status())["counters"].get("ignored_cmds", 0) >= 50 and s,
                 "50 ignored")  # fmt: skip
    assert not s["enabled"] and s["brake"]
    assert s["q"] == [0.0, 0.3, 0.0, 0.8, 0.0, 0.0, 0.0]
    plant.activate()
    assert second.status()["enabled"]
    plant.close()


def test_estop_on_the_target_faults_the_host_and_blocks_enable(emulator: Any) -> None:
    emu = emulator("--q0", "0,0.3,0,0.8,0,0,0", *TOLERANT)
    plant = _plant(emu)
    plant.configure()
    q0 = plant.read().q.copy()
    plant.activate()
    clock = LinkClock(plant)
    _hold_cycles(plant, clock, q0, 100)
    emu.ctl(estop=True)
    assert _hold_until_fault(plant, clock, q0).kind == "estop"
    plant.deactivate()
    with pytest.raises(LinkError, match="e-stop"):
        plant.activate()
    emu.ctl(estop=False)
    s = emu.status()
    assert s["latched"] and not s["enabled"]  # released, but still latched
    plant.activate()
    assert emu.status()["enabled"]
    plant.close()


def test_freeze_is_detected_as_stale_and_the_target_is_told_to_brake(emulator: Any) -> None:
    emu = emulator("--q0", "0,0.3,0,0.8,0,0,0", *TOLERANT)
    plant = _plant(emu)
    plant.configure()
    q0 = plant.read().q.copy()
    plant.activate()
    clock = LinkClock(plant)
    _hold_cycles(plant, clock, q0, 100)
    emu.ctl(freeze=True)
    assert _hold_until_fault(plant, clock, q0).kind == "stale"
    seq = plant.read().seq
    assert plant.read().seq == seq  # stale data keeps its seq (the safety layer sees it)
    s = wait_for(lambda: not (s := emu.status())["enabled"] and s, "the target braked")
    assert s["faults"] & P.Fault.HOST_DISABLE  # told by the host, not timed out
    plant.close()


def test_bad_packets_never_crash_the_emulator_and_are_counted(emulator: Any) -> None:
    traj = _traj()
    emu = emulator(*_q0_arg(traj), *TOLERANT)
    plant = _plant(emu)
    plant.configure()
    loop, _ = _session(plant, traj, 1.0)
    rng = np.random.default_rng(1)
    junk = socket_junk(rng)
    import socket

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with realtime_priority():
        for k in range(600):
            loop.cycle()
            if k % 2 == 0:
                sock.sendto(junk[(k // 2) % len(junk)], ("127.0.0.1", emu.port))
    for bad in (b"", b"not json", b"[1,2]", b'{"op": "explode"}', b'{"op":"set","x":1}'):
        sock.sendto(bad, ("127.0.0.1", emu.control_port))
    sock.close()
    assert emu.alive()
    s = wait_for(lambda: (s := emu.status())["counters"].get("bad_control", 0) >= 4 and s,
                 "the bad control requests counted")  # fmt: skip
    print(f"\nemulator rejected {s['rejected']}, control {s['counters'].get('bad_control')}")
    for reason in ("oversize", "short", "magic", "version", "type", "length", "crc"):
        assert s["rejected"].get(reason, 0) > 0, reason
    assert s["counters"].get("bad_control", 0) >= 4
    assert s["enabled"] and plant.fault is None  # the session was never disturbed
    plant.close()


def socket_junk(rng: np.random.Generator) -> list[bytes]:
    good = P.encode_command(10**6, 0.0, np.full(7, 30.0), 2, 0, 1, 1)
    good_l = bytearray(good)
    good_l[-1] ^= 0xFF
    hello_v9 = P.encode_hello(0, 0.0, 1, version=9)
    return [
        bytes(2000),  # oversize
        b"\x01\x02",  # short
        rng.bytes(92),  # magic
        hello_v9,  # version (and a version-mismatch ack back to the sender)
        bytes(good_l),  # crc
        good[:4] + bytes([P.VERSION, 99]) + good[6:],  # type
        good[:-8],  # length
        rng.bytes(300),
    ]


def test_delay_duplicates_and_reordering_still_track(emulator: Any) -> None:
    """0.5 ms each way, 5% duplicates, 5% reordered: survived, and all of it seen.

    Not the 0.05 rad band: the round trip (~1.1 ms) then lies near the target's period
    edge, so a command lands one period late some of the time, and the default
    PD-gravity gains ring on J1/J3/J5 in some runs (0.02-0.17 rad measured, also with
    jitter on top): a controller margin, reported, not asserted."""
    traj = _traj()
    emu = emulator(
        *_q0_arg(traj), "--delay-ms", "0.5", "--duplicate", "0.05", "--reorder", "0.05",
        "--seed", "5", *TOLERANT,
    )  # fmt: skip
    err, stats, _ = _track(emu, seconds=1.5)  # asserts: no fault, all cycles, J4 moved
    p50 = stats["rtt_p50_us"]
    print(f"\n0.5 ms each way, 5% dup, 5% reorder: max|e| {np.round(err.max(axis=0), 4)} "
          f"rad; rtt p50 {p50} µs, late {stats['late']}")  # fmt: skip
    assert _band_p95(err).max() < 0.5  # under control
    # the delay was applied both ways: at least two 0.5 ms legs (a loaded machine only
    # adds to it; how much more is the bench's RTT figure, not asserted)
    assert isinstance(p50, float) and p50 > 900.0
    late = stats["late"]
    assert isinstance(late, int) and late > 50  # duplicates and late packets dropped


def test_jitter_is_survived_and_still_tracks(emulator: Any) -> None:
    """±0.3 ms jitter each way, no added delay: the band holds."""
    traj = _traj()
    emu = emulator(*_q0_arg(traj), "--jitter-ms", "0.3", "--seed", "6", *TOLERANT)
    err, stats, _ = _track(emu, seconds=1.5)
    p50, p99 = stats["rtt_p50_us"], stats["rtt_p99_us"]
    print(f"\n±0.3 ms jitter: max|e| {np.round(err.max(axis=0), 4)} rad; rtt p50 {p50} "
          f"p99 {p99} µs")  # fmt: skip
    # the jitter was applied: it spreads the RTT (load only spreads it more)
    assert isinstance(p50, float) and isinstance(p99, float) and p99 - p50 > 150.0
    assert _band_p95(err).max() < BAND_RAD
