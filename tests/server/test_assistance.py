"""``POST /sessions/{id}/assistance``: an assistive session's assistance level changed
live — bounded, the owner's only, audited, relayed to the control process (its status
says the level it uses), and an ``assistance`` event of the timeline.

Real runtime and control processes, the fast clock; waits are bounded."""

from __future__ import annotations

import time

from .test_runtime_api import _events
from .test_sessions import LONG, _act, _patient, _session, _wait


def _in_use(client, sid: int, level: float, timeout: float = 30.0) -> float | None:
    """The level the control process reports using, once it is ``level`` (its status
    events reach the web side ~10 times a second), or the last one seen."""
    deadline = time.monotonic() + timeout
    while True:
        seen = (client.app.state.runtime.get(sid).status.get("assistance") or {}).get("level")
        if seen == level or time.monotonic() > deadline:
            return seen
        time.sleep(0.05)


def _assist(client, actor, sid, level, code=200):
    r = client.post(
        f"/api/v1/sessions/{sid}/assistance", json={"level": level}, headers=actor.headers
    )
    assert r.status_code == code, (level, r.status_code, r.text)
    return r.json()


def test_a_live_change_reaches_the_control_process_the_audit_and_the_timeline(client, team) -> None:
    alice = team.alice
    pid = _patient(client, alice)
    sid = _session(client, alice, pid, mode="assistive", assistance=0.5, exercises=LONG)
    _assist(client, alice, sid, 0.8, code=409)  # not live yet (idle): nothing to change
    _act(client, alice, sid, "start")
    assert _wait(client, alice, sid, ("running",))["assistance"] == 0.5
    out = _assist(client, alice, sid, 0.8)
    assert out["assistance"] == 0.8 and out["state"] == "running"
    assert _in_use(client, sid, 0.8) == 0.8  # the control process's own status says it
    events = _events(client, alice, sid, "assistance")
    change = [e for e in events if e["kind"] == "assistance"]
    assert len(change) == 1, events
    assert change[0]["who"] == "alice" and change[0]["reason"] == "50 % → 80 %"
    assert change[0]["state"] == "running" and change[0]["session_t"] > 0
    audit = client.get("/api/v1/audit?action=session.assistance", headers=team.admin.headers)
    rows = audit.json()["items"]
    assert [(a["user_id"], a["detail"]) for a in rows] == [(alice.id, {"from": 0.5, "to": 0.8})]
    _assist(client, alice, sid, 0)  # an integer is a number too
    assert _in_use(client, sid, 0.0) == 0.0
    _act(client, alice, sid, "stop")
    _wait(client, alice, sid, ("stopped",))
    s = client.get(f"/api/v1/sessions/{sid}", headers=alice.headers).json()
    assert s["assistance"] == 0.0  # what a re-arm would go on with


def test_out_of_range_not_assistive_and_not_the_owner_are_refused(client, team) -> None:
    alice, bob = team.alice, team.bob
    pid = _patient(client, alice)
    sid = _session(client, alice, pid, mode="assistive", exercises=LONG)
    passive = _session(client, alice, pid, exercises=LONG)
    _act(client, alice, sid, "start")
    _act(client, alice, passive, "start")
    for bad in (1.01, -0.5, "0.5", True, None, float("nan")):
        body = {"level": bad} if bad == bad else None
        r = client.post(
            f"/api/v1/sessions/{sid}/assistance",
            json=body if body is not None else None,
            content=None if body is not None else '{"level": NaN}',
            headers={**alice.headers, "Content-Type": "application/json"},
        )
        assert r.status_code == 422, (bad, r.text)
    assert "passive" in _assist(client, alice, passive, 0.5, code=409)["detail"]
    _assist(client, bob, sid, 0.5, code=404)  # another therapist's session: not found
    _assist(client, team.admin, sid, 0.5, code=403)  # the owner's alone
    for s in (sid, passive):
        _act(client, alice, s, "stop")
    audit = client.get("/api/v1/audit?action=session.assistance", headers=team.admin.headers)
    assert audit.json()["items"] == []  # nothing refused was recorded as done
