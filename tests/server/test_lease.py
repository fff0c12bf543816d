"""One owner per robot: a second session on a leased robot is refused, the first untouched.

The robot is the link's emulator, a separate process on 127.0.0.1 (fixtures shared with
``test_sessions_link``: the same tolerant timing, since the subject here is ownership).
"""

from __future__ import annotations

import pytest

from app.server import Settings

from .conftest import tolerant_settings
from .test_sessions import LONG, _act, _patient
from .test_sessions_link import _hardware_session, emulator

__all__ = ["emulator"]  # a fixture, used by name


@pytest.fixture
def settings(tmp_path, database_url: str) -> Settings:
    # a stopped session's process ends after 1 s: the robot's lease is freed in the test
    return tolerant_settings(tmp_path, database_url, braked_linger_s=1.0)


def _on_robot(client, actor, pid: int, host: str, port: int) -> int:
    return _hardware_session(client, actor, pid, port, host=host, exercises=LONG)


def test_a_second_session_on_a_leased_robot_is_409_naming_the_holder(
    client, team, emulator
) -> None:
    alice, bob = team.alice, team.bob
    first = _on_robot(client, alice, _patient(client, alice), "127.0.0.1", emulator.port)
    started = _act(client, alice, first, "start")
    assert started["state"] == "running", started["fault"]
    pid = started["control_pid"]
    # another therapist, the same robot written another way
    second = _on_robot(client, bob, _patient(client, bob, code="P-B"), "localhost", emulator.port)
    r = client.post(f"/api/v1/sessions/{second}/start", headers=bob.headers)
    assert r.status_code == 409, r.text
    assert f"session {first}" in r.json()["detail"] and "in use" in r.json()["detail"]
    # the same refusal for a therapist reading French: the runtime's facts, in words
    fr = {**bob.headers, "Accept-Language": "fr"}
    r = client.post(f"/api/v1/sessions/{second}/start", headers=fr)
    assert r.status_code == 409, r.text
    assert r.json()["detail"] == (
        f"le robot à udp:127.0.0.1:{emulator.port} est utilisé par la séance {first} (en cours) ; "
        "arrêtez d'abord cette séance"
    )
    s = client.get(f"/api/v1/sessions/{second}", headers=bob.headers).json()
    assert s["state"] == "idle" and not s["live"]
    live = client.get(f"/api/v1/sessions/{first}", headers=alice.headers).json()
    assert live["state"] == "running" and live["control_pid"] == pid, live["fault"]
    # a stopped holder keeps the robot while its process still talks to it; once the
    # process has ended, the robot is free for the next session
    rt = client.app.state.runtime
    _act(client, alice, first, "stop")
    assert list(rt.request("leases")["leases"].values()) == [first]
    known = rt.get(first)
    assert known is not None and known.ended.wait(30)
    assert rt.request("leases")["leases"] == {}
    again = _act(client, bob, second, "start")
    assert again["state"] == "running", again["fault"]
    _act(client, bob, second, "estop")
