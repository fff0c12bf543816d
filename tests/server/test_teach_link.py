"""Teach and replay on the robot: a teach run over the hardware link, the emulator a
separate process on 127.0.0.1 (the tolerant timing of ``test_sessions_link``: the
subject is the path, not the VM's real-time behaviour). Nobody's hands guide the arm:

- the robot alone (``--no-patient``): transparent means its own dynamics compensated,
  so it stays where it rests;
- with a patient's limp arm in it (the emulator's default, 1.75 m, 75 kg): the robot
  does not carry the arm's weight (that is not its own dynamics), so the arm sinks,
  shoulder and elbow down, until the walls inside the patient's range stop it. On the
  robot the therapist holds the arm while teaching (the simulated therapist's hand
  does, ``plant.human.TherapistHand``); weight support is not part of teach mode."""

from __future__ import annotations

import time

import numpy as np
import pytest

from tests.link.conftest import Emu

from .test_sessions import _patient
from .test_sessions_link import STALE_MS, WATCHDOG_MS, settings
from .test_teach import ENDED, RECORDING, TEACH

__all__ = ["settings"]  # a fixture, used by name

Q0 = (0.0, 0.35, 0.0, 1.05, 0.0, 0.0, 0.0)  # [rad] where the emulator's arm rests


def _hardware(port: int) -> dict:
    return {"kind": "hardware", "host": "127.0.0.1", "port": port, "stale_ms": STALE_MS}


def _teach_on(client, actor, pid: int, port: int) -> np.ndarray:
    """A 3 s teach run on the emulator at ``port``; its recorded q (k, 7) [rad]."""
    body = {"clock": "realtime", "duration_s": 3.0, "plant": _hardware(port)}
    r = client.post(TEACH.format(pid=pid), json=body, headers=actor.headers)
    assert r.status_code == 201, r.text
    sid = int(r.json()["session_id"])
    deadline = time.monotonic() + 120.0
    while True:
        s = client.get(f"/api/v1/sessions/{sid}", headers=actor.headers).json()
        if s["state"] in ENDED:
            break
        assert time.monotonic() < deadline, f"the teach run never ended: {s}"
        time.sleep(0.2)
    assert s["state"] == "completed", s["fault"]
    assert s["plant"]["kind"] == "hardware" and s["plant"]["port"] == port
    deadline = time.monotonic() + 30.0
    while True:  # the last samples reach the file within half a second of the end
        rec = client.get(RECORDING.format(sid=sid), headers=actor.headers)
        if rec.status_code == 200 and rec.json()["end_s"] - rec.json()["start_s"] >= 2.5:
            break
        assert time.monotonic() < deadline, rec.text
        time.sleep(0.2)
    assert rec.json()["demonstration"] is None
    q = np.array(rec.json()["q"])
    assert q.shape[1] == 7 and len(q) >= 100 and np.isfinite(q).all()
    np.testing.assert_allclose(q[0], Q0, atol=np.radians(1.0))  # where the robot rested
    return q


@pytest.fixture
def robot_alone():
    emu = Emu("--q0", ",".join(map(str, Q0)), "--watchdog-ms", str(WATCHDOG_MS), "--no-patient")
    try:
        yield emu
    finally:
        emu.kill()


@pytest.fixture
def limp_arm():
    emu = Emu("--q0", ",".join(map(str, Q0)), "--watchdog-ms", str(WATCHDOG_MS))
    try:
        yield emu
    finally:
        emu.kill()


def test_the_robot_alone_stays_where_it_rests_while_teaching(client, team, robot_alone) -> None:
    q = _teach_on(client, team.alice, _patient(client, team.alice), robot_alone.port)
    np.testing.assert_allclose(q, np.broadcast_to(Q0, q.shape), atol=np.radians(1.0))


def test_a_limp_arm_sinks_under_its_weight_inside_the_range(client, team, limp_arm) -> None:
    alice = team.alice
    pid = _patient(client, alice)
    q = _teach_on(client, alice, pid, limp_arm.port)
    sunk = np.degrees(q[-1] - np.asarray(Q0))
    assert sunk[1] < -5.0 and sunk[3] < -5.0, sunk  # shoulder flexion and elbow go down
    rom = client.get(f"/api/v1/patients/{pid}", headers=alice.headers).json()
    lo, hi = np.radians(rom["rom_lower_deg"]), np.radians(rom["rom_upper_deg"])
    assert (q >= lo - 1e-6).all() and (q <= hi + 1e-6).all()  # the walls hold it


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ({"demonstration": "elbow-flexion"}, "demonstration"),
        ({"clock": "fast"}, None),
    ],
)
def test_a_teach_run_on_the_robot_refuses_what_only_the_simulation_has(
    client, team, extra: dict, field: str | None
) -> None:
    alice = team.alice
    pid = _patient(client, alice)
    body = {"clock": "realtime", "plant": _hardware(9), **extra}
    r = client.post(TEACH.format(pid=pid), json=body, headers=alice.headers)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    if field is None:
        assert "real time" in detail
    else:
        assert detail[0]["loc"] == ["body", field]
        assert "simulated arm" in detail[0]["msg"]
    assert client.get("/api/v1/sessions", headers=alice.headers).json()["total"] == 0
