"""Teach and replay through the API on the fast clock: a simulated therapist's hand
demonstrates elbow flexion on the simulated arm in a teach run (every joint
transparent), the run's recording is trimmed to the demonstration, smoothed and saved
as a custom exercise, which follows the demonstration within a stated tolerance and
validates for the patient; bad trims are 422s in words. Waits are bounded."""

from __future__ import annotations

import time

import numpy as np
import pytest

from app.server import Settings
from control.trajectories import make_exercise
from plant import load_robot

from .conftest import patient_body, tolerant_settings

TEACH = "/api/v1/patients/{pid}/teach"
RECORDING = "/api/v1/sessions/{sid}/recording"
ENDED = ("completed", "stopped", "faulted", "aborted")
PATH_TOLERANCE_DEG = 3.0
"""The saved exercise against the demonstrated path, at every time [deg]: the hand's
lag behind its path (a 200 N·m/rad grip on a transparent arm), the smoothing (0.5° RMS)
and rest at the ends."""


@pytest.fixture
def settings(tmp_path, database_url: str) -> Settings:
    return tolerant_settings(tmp_path, database_url)


def _teach_run(client, headers, pid: int, **body) -> int:
    r = client.post(TEACH.format(pid=pid), json={"clock": "fast", **body}, headers=headers)
    assert r.status_code == 201, r.text
    sid = int(r.json()["session_id"])
    deadline = time.monotonic() + 240.0
    while True:
        s = client.get(f"/api/v1/sessions/{sid}", headers=headers).json()
        if s["state"] in ENDED:
            assert s["state"] == "completed", s
            return sid
        assert time.monotonic() < deadline, f"the teach run never ended: {s}"
        time.sleep(0.2)


def _recording(client, headers, sid: int) -> dict:
    deadline = time.monotonic() + 30.0
    while True:  # the last samples reach the file within half a second of the end
        r = client.get(RECORDING.format(sid=sid), headers=headers)
        if r.status_code == 200 and r.json()["demonstration"] is not None:
            rec = r.json()
            if rec["end_s"] >= rec["demonstration"]["end_s"]:
                return rec
        assert time.monotonic() < deadline, r.text
        time.sleep(0.2)


def test_a_demonstrated_elbow_flexion_is_recorded_trimmed_smoothed_and_saved(client, team) -> None:
    alice = team.alice
    patient = client.post("/api/v1/patients", json=patient_body("P-TEACH"), headers=alice.headers)
    pid = patient.json()["id"]
    sid = _teach_run(client, alice.headers, pid, demonstration="elbow-flexion")
    rec = _recording(client, alice.headers, sid)
    demo = rec["demonstration"]
    body = {
        "name": "Elbow, as shown",
        "start_s": demo["start_s"],
        "end_s": demo["end_s"],
        "smoothing": 0.5,
    }
    r = client.post(RECORDING.format(sid=sid), json=body, headers=alice.headers)
    assert r.status_code == 201, r.text
    out = r.json()
    x = out["exercise"]
    assert x["kind"] == "custom" and x["name"] == "Elbow, as shown"
    assert out["validation"]["ok"], out["validation"]
    assert all(r <= 0.5 + 1e-6 for r in out["rms_deg"])
    # the saved path against the demonstrated one, time for time (slowed by time_scale)
    robot = load_robot("ets-marse")
    shown = make_exercise("elbow-flexion", robot)
    k = out["time_scale"]
    t = np.asarray(x["preview"]["t"]) / k
    q = np.asarray(x["preview"]["q"])
    assert x["duration_s"] / k == pytest.approx(shown.duration, abs=0.02)
    want = shown.evaluate(np.clip(t, 0.0, shown.duration))[0]
    worst = np.degrees(np.abs(q - want).max(axis=0))
    assert worst.max() <= PATH_TOLERANCE_DEG, worst
    # the elbow really moved: 10° to 100° or so
    assert np.degrees(q[:, 3].max() - q[:, 3].min()) > 60.0
    # the exercise is a plan like any other: a session of it validates
    r = client.post(f"/api/v1/exercises/{x['id']}/validate?patient_id={pid}", headers=alice.headers)
    assert r.status_code == 200 and r.json()["ok"], r.text
    audit = client.get("/api/v1/audit?limit=200", headers=team.admin.headers).json()
    items = audit["items"] if isinstance(audit, dict) else audit
    made = next(e for e in items if e["action"] == "exercise.create")
    assert made["detail"]["recorded_from"] == sid
    assert any(e["action"] == "teach.start" for e in items)

    # bad trims: 422 next to the field, in words
    def refused(start: float, end: float) -> dict:
        bad = {**body, "start_s": start, "end_s": end}
        r = client.post(RECORDING.format(sid=sid), json=bad, headers=alice.headers)
        assert r.status_code == 422, r.text
        return {tuple(e["loc"]): e["msg"] for e in r.json()["detail"]}

    msgs = refused(demo["end_s"], demo["start_s"])
    assert "must come after the start" in msgs[("body", "end_s")]
    msgs = refused(demo["start_s"], demo["start_s"] + 0.1)
    assert "at least 0.5 s" in msgs[("body", "end_s")]
    msgs = refused(demo["start_s"], rec["end_s"] + 5.0)
    assert "after the recording ends" in msgs[("body", "end_s")]
    msgs = refused(rec["start_s"] - 5.0, demo["end_s"])
    assert "before the recording" in msgs[("body", "start_s")]
