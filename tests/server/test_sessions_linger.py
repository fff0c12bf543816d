"""A stopped session's control process ends after ``EXOREHAB_BRAKED_LINGER_S``."""

from __future__ import annotations

import pytest

from app.server import Settings

from .test_sessions import LONG, _act, _patient, _session


@pytest.fixture
def settings(tmp_path, database_url: str) -> Settings:
    return Settings(data_dir=tmp_path / "data", database_url=database_url, braked_linger_s=1.0)


def test_a_stopped_session_releases_its_process_and_can_still_be_rearmed(client, team) -> None:
    alice = team.alice
    sid = _session(client, alice, _patient(client, alice), exercises=LONG)
    assert _act(client, alice, sid, "start")["state"] == "running"
    stopped = _act(client, alice, sid, "estop")
    assert stopped["state"] == "stopped" and stopped["latched"]
    rt = client.app.state.runtime
    proc = rt.get(sid)
    assert proc is not None
    first_pid = proc.pid
    assert proc.ended.wait(10.0)  # braked for 1 s (the setting), then the process ends
    assert not proc.alive and proc.status.get("exit_code", 0) == 0
    s = client.get(f"/api/v1/sessions/{sid}", headers=alice.headers).json()
    assert s["state"] == "stopped" and s["latched"] and not s["live"]  # the latch outlives it
    assert s["started_at"] <= s["ended_at"]  # ISO 8601 UTC: ordered as text
    _act(client, alice, sid, "start", code=409)
    rearmed = _act(client, alice, sid, "rearm")  # a new process
    assert rearmed["state"] == "armed" and not rearmed["latched"]
    assert rt.get(sid).pid != first_pid
    assert _act(client, alice, sid, "start")["state"] == "running"
    _act(client, alice, sid, "stop")
