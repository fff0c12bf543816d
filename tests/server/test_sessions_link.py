"""Sessions over the hardware link: the emulator is a separate process on 127.0.0.1.

The same API, runtime, safety layer, telemetry and metrics as with the simulated
plant; only ``{"kind": "hardware", "host", "port"}`` differs.

Timing is not the subject here (the session path is): the target's watchdog, the
link's stale limit and the deadline policy are set tolerant (below), and every wait
for an outcome is bounded generously. The link's 10 ms rules are tested on a fake
clock in ``tests/link``; the real-time figures are the bench's
(``exorehab bench --only link``).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.runtime.cpu import resolve_rt_cpu
from app.server import Settings
from tests.link.conftest import Emu, wait_for

from .conftest import tolerant_settings
from .test_sessions import _act, _patient, _telemetry, _wait

ELBOW = [{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": 1.0}]
STALE_MS = 100  # the link's stale limit for these sessions: the API's maximum
WATCHDOG_MS = 500  # the target's (the emulator's flag; the product's is 10)


@pytest.fixture
def settings(tmp_path, database_url: str) -> Settings:
    # The deadline policy too is the VM's, not the link's subject here: on this shared
    # 2-core machine the suite runs the server, the control process and the emulator's
    # 1 kHz loop side by side (and CI a CPU hog beside them), and a CI run saw 51-52
    # missed periods in one second (the clinical limit is 50) while the link itself was
    # fine. Both limits are at the settings' maximum. The policy is tested where it is
    # the subject (tests/app/test_safety.py, tests/runtime/test_worker_policy.py).
    return tolerant_settings(
        tmp_path,
        database_url,
        deadline_max_gap_ms=float(STALE_MS),  # = the link's stale limit below
        rt_cpu="auto",  # checked below: the loop is pinned to the last CPU
    )


@pytest.fixture
def emulator():
    # The robot rests inside the patient's range of motion (a start outside it is a
    # position fault at once: the therapist must place the arm first). The target's
    # watchdog is 500 ms here: the 10 ms watchdog itself is tested on a fake clock in
    # tests/link; this test is about the session path, and this shared 2-core VM stalls
    # even SCHED_FIFO processes for 8-11 ms now and then (exorehab bench --only
    # runtime), which would brake a 10 ms target at random and test the VM instead. For
    # the same reason the sessions below declare the link stale after STALE_MS, not 10.
    emu = Emu("--q0", "0,0.35,0,1.05,0,0,0", "--watchdog-ms", str(WATCHDOG_MS))
    try:
        yield emu
    finally:
        emu.kill()


def _hardware_session(client, actor, pid, port, host="127.0.0.1", exercises=ELBOW) -> int:
    body = {
        "patient_id": pid,
        "exercises": exercises,
        "controller": "rbf-ftsmc-pp",
        "clock": "realtime",
        "plant": {"kind": "hardware", "host": host, "port": port, "stale_ms": STALE_MS},
    }
    r = client.post("/api/v1/sessions", json=body, headers=actor.headers)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_a_session_runs_over_the_link_and_stops_when_the_robot_vanishes(
    client, team, emulator
) -> None:
    alice = team.alice
    sid = _hardware_session(client, alice, _patient(client, alice), emulator.port)
    started = _act(client, alice, sid, "start")
    assert started["state"] == "running", started["fault"]
    time.sleep(3.0)  # let it run: approach + the start of the exercise, over UDP
    live = client.get(f"/api/v1/sessions/{sid}", headers=alice.headers).json()
    assert live["state"] == "running", live["fault"]
    emulator.kill()
    done = _wait(client, alice, sid, ("faulted",), timeout=30)
    assert "robot link" in done["fault"] or "sensor" in done["fault"], done["fault"]

    # the file is flushed twice a second: wait (bounded) for > 2 s of it at 100 Hz
    def running() -> list[dict]:
        return [r for r in _telemetry(client, alice, sid) if r["state"] == "running"]

    rows = wait_for(lambda: len(r := running()) > 200 and r, "> 200 running rows")
    # the last stale_ms + margin ran on the vanished robot's last state
    rows = rows[: -(STALE_MS // 10 + 5)]
    e = np.array([[float(r[f"e_J{j}_rad"]) for j in range(1, 8)] for r in rows])
    phi = np.array([[float(r[f"phi_J{j}_rad"]) for j in range(1, 8)] for r in rows])
    assert np.all(np.abs(e) < phi)  # tracked inside the band over the link
    m = client.get(f"/api/v1/sessions/{sid}/metrics", headers=alice.headers).json()
    assert len(m["control"]["iae"]) == 7


def test_a_wrong_robot_address_fails_the_start_with_a_reason(client, team) -> None:
    alice = team.alice
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing answers here
    sid = _hardware_session(client, alice, _patient(client, alice), port)
    r = client.post(f"/api/v1/sessions/{sid}/start", headers=alice.headers)
    assert r.status_code == 503 and "handshake" in r.json()["detail"], r.text


def test_a_whole_session_completes_over_the_link(client, team, emulator) -> None:
    alice = team.alice
    pid = _patient(client, alice)
    body = {
        "patient_id": pid,
        "controller": "rbf-ftsmc-pp",
        "clock": "realtime",
        # speed 1: at speed 2 the elbow's measured speed reached 88-96°/s in four runs
        # over the link (100 Hz telemetry), at the device's 90°/s limit: a CI run faulted
        # on it. This test is about completing over the link, not the velocity limit.
        "exercises": [{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": 1.0}],
        "plant": {
            "kind": "hardware",
            "host": "127.0.0.1",
            "port": emulator.port,
            "stale_ms": STALE_MS,
        },
    }
    r = client.post("/api/v1/sessions", json=body, headers=alice.headers)
    assert r.status_code == 201, r.text
    sid = r.json()["id"]
    assert _act(client, alice, sid, "start")["state"] == "running"
    # a bound, not a window: the session takes ~15 s of real time
    done = _wait(client, alice, sid, ("completed", "faulted", "stopped"), timeout=120)
    # the loop's figures with the fault: on whether it ran at SCHED_FIFO, its misses
    assert done["state"] == "completed", (done["fault"], done["loop_health"])
    # a real-time loop: pinned to the CPU the deployment setting names (auto: the last)
    assert done["loop_health"]["cpu"] == resolve_rt_cpu("auto")
    m = client.get(f"/api/v1/sessions/{sid}/metrics", headers=alice.headers).json()
    assert m["range_of_motion_deg"]["max"][3] > 95.0  # the real (emulated) elbow got there
    assert sum(m["control"]["band_violations"]) == 0
    wait_for(lambda: emulator.status()["brake"], "torque off at the end: the target braked")
