"""Exercises fitted to a patient: ``POST /exercises/{id}/fit?patient_id=`` and the
mathematics behind it (``app.server.exercises.fit_waypoints``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.runtime.plan import reference_speed_limit, spline_of
from app.server import exercises as service
from control.references import DEFAULT_PATIENT_ACCELERATION
from control.trajectories import CubicSpline, TrajectoryError
from plant import load_robot

from .conftest import patient_body

ELBOW_95 = patient_body(
    "P-FIT",
    rom_lower_deg=[-30.0, -20.0, -60.0, 5.0, -70.0, -20.0, -40.0],
    rom_upper_deg=[100.0, 120.0, 60.0, 95.0, 70.0, 15.0, 50.0],
)


def _limits():
    robot = load_robot("ets-marse")
    lo = np.radians(ELBOW_95["rom_lower_deg"])
    hi = np.radians(ELBOW_95["rom_upper_deg"])
    v = reference_speed_limit(robot)
    a = np.full(7, DEFAULT_PATIENT_ACCELERATION)
    return lo, hi, v, a


def _wave(amp_deg: float, centre_deg: float, period: float = 4.0) -> tuple[np.ndarray, ...]:
    t = np.linspace(0.0, period, 21)
    q = np.zeros((t.size, 7))
    q[:, 3] = np.radians(centre_deg - amp_deg * np.cos(2 * np.pi * t / period))
    q[:, 1] = np.radians(30.0)  # a joint that does not move, inside the range
    return t, q


def test_the_fitted_movement_stays_inside_the_range_with_the_margin() -> None:
    lo, hi, v, a = _limits()
    t, q = _wave(50.0, 60.0)  # 10°..110° on the elbow: past 95°
    f = service.fit_waypoints(t, q, "clamped", lo, hi, v, a)
    s = CubicSpline(f.t, f.q, bc="clamped")
    qs = s.evaluate(s.grid(0.001))[0]
    margin = math.radians(service.FIT_MARGIN_DEG)
    assert qs.min(axis=0)[3] >= lo[3] + margin - 1e-9
    assert qs.max(axis=0)[3] <= hi[3] - margin + 1e-9
    elbow = f.joints[3]
    assert 0.0 < elbow.scale < 1.0
    # it uses the room it has: the fitted range is the patient's less the margins
    assert elbow.to_deg[1] - elbow.to_deg[0] == pytest.approx(90.0 - 2 * service.FIT_MARGIN_DEG)


def test_the_fitted_movement_keeps_its_shape() -> None:
    """Each joint is the affine image of the original, at every time, not only at the
    waypoints: ``(q' − c') / s + c == q`` along the whole spline."""
    lo, hi, v, a = _limits()
    t, q = _wave(50.0, 60.0)
    f = service.fit_waypoints(t, q, "clamped", lo, hi, v, a)
    orig = CubicSpline(t, q, bc="clamped")
    fit = CubicSpline(f.t, f.q, bc="clamped")
    ts = np.linspace(0.0, t[-1], 997)
    q0 = orig.evaluate(ts)[0]
    q1 = fit.evaluate(ts * f.time_scale)[0]
    for j, jf in enumerate(f.joints):
        c0 = math.radians(sum(jf.from_deg) / 2)
        c1 = math.radians(sum(jf.to_deg) / 2)
        assert np.allclose((q1[:, j] - c1) / jf.scale + c0, q0[:, j], atol=1e-6), j
    assert f.joints[1].scale == 1.0 and np.allclose(f.q[:, 1], q[:, 1])  # inside: unchanged


def test_an_offset_movement_is_shifted_not_shrunk() -> None:
    lo, hi, v, a = _limits()
    t, q = _wave(20.0, 90.0)  # 70°..110°: 40° wide, fits once shifted down
    f = service.fit_waypoints(t, q, "clamped", lo, hi, v, a)
    assert f.joints[3].scale == 1.0
    assert f.joints[3].to_deg[1] == pytest.approx(95.0 - service.FIT_MARGIN_DEG)


def test_a_fast_movement_is_slowed_to_the_speed_limit() -> None:
    lo, hi, v, a = _limits()
    t, q = _wave(40.0, 50.0, period=1.0)  # ~250°/s on the elbow
    f = service.fit_waypoints(t, q, "clamped", lo, hi, v, a)
    assert f.time_scale > 1.0
    s = CubicSpline(f.t, f.q, bc="clamped")
    _, qd, qdd = s.evaluate(s.grid(0.001))
    assert np.all(np.abs(qd).max(axis=0) <= v + 1e-9)
    assert np.all(np.abs(qdd).max(axis=0) <= a + 1e-9)
    # one of the two limits is reached: it is not slowed more than it must be
    assert max(np.max(np.abs(qd).max(axis=0) / v), np.max(np.abs(qdd).max(axis=0) / a)) > 0.98


def test_no_room_is_refused() -> None:
    lo, hi, v, a = _limits()
    hi = hi.copy()
    hi[3] = lo[3] + math.radians(1.0)
    t, q = _wave(50.0, 60.0)
    with pytest.raises(TrajectoryError, match="J4"):
        service.fit_waypoints(t, q, "clamped", lo, hi, v, a)


def test_elbow_flexion_does_not_fit_then_fits_once_fitted(client, team) -> None:
    alice = team.alice
    r = client.post("/api/v1/patients", json=ELBOW_95, headers=alice.headers)
    assert r.status_code == 201, r.text
    pid = r.json()["id"]
    before = client.get("/api/v1/exercises/elbow-flexion", headers=alice.headers).json()
    r = client.post(
        f"/api/v1/exercises/elbow-flexion/validate?patient_id={pid}", headers=alice.headers
    )
    assert r.status_code == 200 and r.json()["ok"] is False  # 100° > 95°
    r = client.post(f"/api/v1/exercises/elbow-flexion/fit?patient_id={pid}", headers=alice.headers)
    assert r.status_code == 201, r.text
    out = r.json()
    assert out["validation"]["ok"] is True, out["validation"]["violations"]
    new_id = out["exercise"]["id"]
    assert new_id.startswith("custom-") and out["validation"]["exercise_id"] == new_id
    # and it validates on its own, through the existing endpoint
    r = client.post(f"/api/v1/exercises/{new_id}/validate?patient_id={pid}", headers=alice.headers)
    assert r.status_code == 200 and r.json()["ok"] is True
    # inside 5..95° with the margin, on the stored definition
    row = client.get(f"/api/v1/exercises/{new_id}", headers=alice.headers).json()
    q4 = np.array(row["preview"]["q"])[:, 3]
    assert math.degrees(q4.max()) <= 95.0 - service.FIT_MARGIN_DEG + 1e-6
    assert math.degrees(q4.min()) >= 5.0 + service.FIT_MARGIN_DEG - 1e-6
    # the original is untouched
    after = client.get("/api/v1/exercises/elbow-flexion", headers=alice.headers).json()
    assert after == before
    # a session can now use it
    body = {"patient_id": pid, "mode": "passive", "exercises": [{"exercise_id": new_id}]}
    r = client.post("/api/v1/sessions", json=body, headers=alice.headers)
    assert r.status_code == 201, r.text
    # audited, naming the original
    audit = client.get("/api/v1/audit", headers=team.admin.headers).json()
    items = audit["items"] if isinstance(audit, dict) else audit
    fits = [e for e in items if e["action"] == "exercise.create" and e["target"].endswith(new_id)]
    assert fits and fits[0]["detail"]["fitted_from"] == "elbow-flexion"


def test_fit_refuses_other_therapists_patients_and_unknown_exercises(client, team) -> None:
    r = client.post("/api/v1/patients", json=ELBOW_95, headers=team.alice.headers)
    pid = r.json()["id"]
    r = client.post(
        f"/api/v1/exercises/elbow-flexion/fit?patient_id={pid}", headers=team.bob.headers
    )
    assert r.status_code == 404
    r = client.post(f"/api/v1/exercises/nope/fit?patient_id={pid}", headers=team.alice.headers)
    assert r.status_code == 404


def test_a_fitted_custom_exercise_is_the_affine_image_of_its_waypoints(client, team) -> None:
    alice = team.alice
    pid = client.post("/api/v1/patients", json=ELBOW_95, headers=alice.headers).json()["id"]
    wps = [
        {"t": 0.0, "q": [0, 30, 0, 20, 0, 0, 0]},
        {"t": 3.0, "q": [0, 30, 0, 110, 0, 0, 0]},
        {"t": 6.0, "q": [0, 30, 0, 20, 0, 0, 0]},
    ]
    body = {"name": "Elbow big", "units": "deg", "waypoints": wps}
    r = client.post("/api/v1/exercises", json=body, headers=alice.headers)
    assert r.status_code == 201, r.text
    cid = r.json()["id"]
    r = client.post(f"/api/v1/exercises/{cid}/fit?patient_id={pid}", headers=alice.headers)
    assert r.status_code == 201, r.text
    out = r.json()
    assert out["validation"]["ok"] is True
    fitted = np.array([w["q"] for w in out["exercise"]["waypoints"]])
    assert np.allclose(
        fitted[:, [0, 1, 2, 4, 5, 6]], np.array([w["q"] for w in wps])[:, [0, 1, 2, 4, 5, 6]]
    )
    spline = spline_of(
        {
            "t": [w["t"] for w in out["exercise"]["waypoints"]],
            "q": fitted,
            "units": "deg",
            "bc": "clamped",
        }
    )
    qs = np.degrees(spline.evaluate(spline.grid(0.001))[0][:, 3])
    assert qs.max() <= 95.0 - service.FIT_MARGIN_DEG + 1e-6
