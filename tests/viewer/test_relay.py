"""The relays: who may watch, and real viser traffic through the 3D view's own origin."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import pytest
import websockets.exceptions
import websockets.sync.client as wsc
from starlette.websockets import WebSocketDisconnect

from app.server.logs import configure_logging
from app.viewer.client import subprotocol

from ..server.conftest import patient_body
from .conftest import decode

LONG = [{"exercise_id": "elbow-flexion", "repetitions": 10, "speed": 1.0}]
CUSTOM = {
    "name": "reach",
    "units": "deg",
    "waypoints": [
        {"t": 0, "q": [0, 0, 0, 90, 0, 0, 0]},
        {"t": 3, "q": [30, 40, 0, 60, 0, 0, 0]},
    ],
}


def _token(actor) -> str:
    return actor.headers["Authorization"].split()[1]


def _session(http, actor, clock: str = "fast") -> int:
    r = http.post("/api/v1/patients", json=patient_body(), headers=actor.headers)
    assert r.status_code == 201, r.text
    body = {"patient_id": r.json()["id"], "mode": "passive", "exercises": LONG, "clock": clock}
    r = http.post("/api/v1/sessions", json=body, headers=actor.headers)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _refused(client, url: str) -> int:
    with pytest.raises(WebSocketDisconnect) as info, client.websocket_connect(url) as ws:
        ws.receive_bytes()
    return info.value.code


@pytest.mark.parametrize("where", ["viewer", "client"])  # the view's origin; scripts
def test_the_session_relay_refuses_before_any_data(request, where, client, team) -> None:
    ws = request.getfixturevalue(where)
    sid = _session(client, team.alice)
    base = f"/api/v1/sessions/{sid}/viser"
    assert _refused(ws, base) == 4401
    assert _refused(ws, base + "?token=garbage") == 4401
    assert _refused(ws, f"{base}?token={_token(team.bob)}") == 4404  # alice's session
    assert _refused(ws, f"/api/v1/sessions/999/viser?token={_token(team.alice)}") == 4404
    assert client.app.state.viewer.views() == {}  # nothing was started for them


def test_the_exercise_relay_refuses_strangers_and_others_custom_exercises(
    client, viewer, team
) -> None:
    r = client.post("/api/v1/exercises", json=CUSTOM, headers=team.alice.headers)
    assert r.status_code == 201, r.text
    custom = r.json()["id"]
    assert _refused(viewer, "/api/v1/exercises/elbow-flexion/viser") == 4401
    assert _refused(viewer, "/api/v1/exercises/elbow-flexion/viser?token=x.y.z") == 4401
    assert _refused(viewer, f"/api/v1/exercises/{custom}/viser?token={_token(team.bob)}") == 4404
    assert _refused(viewer, f"/api/v1/exercises/no-such/viser?token={_token(team.bob)}") == 4404


def _collect(url: str, want: Any, timeout: float = 60.0, max_frames: int = 400) -> list[dict]:
    """Messages relayed from ``url`` until ``want(messages)`` holds (bounded in frames
    and time)."""
    got: list[dict] = []
    deadline = time.monotonic() + timeout
    with wsc.connect(url, subprotocols=[subprotocol()], max_size=2**26, open_timeout=60) as ws:
        assert ws.subprotocol == subprotocol()  # viser's answer, passed through
        for _ in range(max_frames):
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                frame = ws.recv(timeout=left)
            except TimeoutError:
                break
            assert isinstance(frame, bytes)  # viser's frames are binary, relayed as such
            got += decode(frame)
            if want(got):
                return got
    raise AssertionError(f"never saw what was wanted in {len(got)} messages")


def _names(msgs) -> set[str]:
    return {m.get("name", "") for m in msgs}


def _theme_hides_share(msgs) -> bool:
    return any(
        m["type"] == "ThemeConfigurationMessage" and m["show_share_button"] is False for m in msgs
    )


def test_an_exercise_preview_is_relayed_and_hides_the_share_button(live, team) -> None:
    url = f"ws://{live}/api/v1/exercises/elbow-flexion/viser?token={_token(team.alice)}"
    msgs = _collect(url, lambda ms: "/arm/sphere" in _names(ms) and _theme_hides_share(ms))
    assert _theme_hides_share(msgs)
    theme = next(m for m in msgs if m["type"] == "ThemeConfigurationMessage")
    assert theme["show_share_button"] is False and theme["show_logo"] is False
    assert {"/arm/sphere", "/arm/cylinder", "/trail"} <= _names(msgs)
    assert "/ghost/sphere" not in _names(msgs)  # a preview has no measured arm to shadow
    # viser's own panel (its server field would show the token) starts minimized
    assert any(m["type"] == "GuiSetPanelCollapsedMessage" and m["collapsed"] for m in msgs)


def _pose_updates(msgs) -> list[dict]:
    return [
        m for m in msgs if m.get("name") == "/arm/sphere" and m["type"] != "BatchedMeshesMessage"
    ]


def test_a_live_session_is_relayed_with_arm_ghost_and_trail_moving(client, live, team) -> None:
    http = client
    sid = _session(http, team.alice)
    r = http.post(f"/api/v1/sessions/{sid}/start", headers=team.alice.headers)
    assert r.status_code == 200, r.text
    url = f"ws://{live}/api/v1/sessions/{sid}/viser?token={_token(team.alice)}"
    msgs = _collect(
        url,
        lambda ms: (
            {"/arm/sphere", "/ghost/sphere", "/trail"} <= _names(ms) and len(_pose_updates(ms)) >= 5
        ),
    )
    assert _theme_hides_share(msgs)
    updates = _pose_updates(msgs)
    assert len(updates) >= 5  # the arm is re-posed from the frames as they come
    http.post(f"/api/v1/sessions/{sid}/stop", headers=team.alice.headers)


def test_websocket_handshake_lines_never_log_the_token(capsys) -> None:
    root = logging.getLogger()
    saved = root.handlers[:], root.level
    names = ("uvicorn", "uvicorn.error", "uvicorn.access")
    saved_uv = {
        n: (
            logging.getLogger(n).handlers[:],
            logging.getLogger(n).propagate,
            logging.getLogger(n).level,
        )
        for n in names
    }
    try:
        configure_logging()
        logging.getLogger("uvicorn.error").setLevel(logging.INFO)  # as `uvicorn.run` sets it
        logging.getLogger("uvicorn.error").info(
            '%s - "WebSocket %s" [accepted]',
            "127.0.0.1:5000",
            "/api/v1/sessions/1/viser?token=eyJhbGciOi.SECRET-part_x",
        )
        logging.getLogger("exorehab.x").info(
            "GET /viser/?websocket=ws%3A%2F%2Fh%2Fapi%2Fv1%2Fsessions%2F1%2Fviser%3Ftoken%3DSECRET2"
        )
    finally:
        root.handlers[:], level = saved
        root.setLevel(level)
        for n, (handlers, propagate, lvl) in saved_uv.items():
            logging.getLogger(n).handlers[:] = handlers
            logging.getLogger(n).propagate = propagate
            logging.getLogger(n).setLevel(lvl)
            logging.getLogger(n).disabled = False
    err = capsys.readouterr().err
    assert "WebSocket /api/v1/sessions/1/viser?token=[redacted]" in err
    assert "token%3D[redacted]" in err
    assert "SECRET" not in err


def test_views_are_torn_down_when_nobody_watches() -> None:
    """The hub (in the viewer process; here in-process, with an injected clock)."""
    from app.viewer.hub import ViewerHub

    hub = ViewerHub(None)
    t = np.linspace(0.0, 2.0, 11)
    q = np.zeros((11, 7)) + np.radians([0, 10, 0, 45, 0, 0, 0])
    try:
        view = hub.exercise_view("elbow-flexion", t, q)
        assert hub.exercise_view("elbow-flexion", t, q) is view  # reused, not duplicated
        assert view.port > 0 and view.server.get_host() == "127.0.0.1"
        assert hub.reap(now=time.monotonic()) == []
        assert hub.reap(now=time.monotonic() + hub.idle_s + 1) == ["exercise-elbow-flexion"]
        assert hub.views == {}
    finally:
        hub.stop()


def _view_token(client, actor, what: str) -> str:
    r = client.post(f"/api/v1/{what}/view-token", headers=actor.headers)
    assert r.status_code == 200, r.text
    assert r.json()["expires_in_s"] == 60 * 60  # as long as a login (token_minutes = 60)
    port = client.app.state.viewer_listener.port
    assert r.json()["viewer_url"] == f"http://testserver:{port}"  # the host name it used
    return str(r.json()["token"])


def test_a_view_token_opens_its_own_view_and_nothing_else(client, viewer, team) -> None:
    sid = _session(client, team.alice)
    first = client.get(f"/api/v1/sessions/{sid}", headers=team.alice.headers).json()
    body = {"patient_id": first["patient_id"], "mode": "passive", "exercises": LONG}
    r = client.post("/api/v1/sessions", json={**body, "clock": "fast"}, headers=team.alice.headers)
    other = r.json()["id"]
    view = _view_token(client, team.alice, f"sessions/{sid}")
    # only its owner may get one: someone else's session is 404 as if it did not exist
    assert (
        client.post(f"/api/v1/sessions/{sid}/view-token", headers=team.bob.headers).status_code
        == 404
    )
    assert client.post(f"/api/v1/sessions/{sid}/view-token").status_code == 401
    # it opens no REST call and no other session's live stream (its own: the patient
    # screen, tests/server/test_patient_stream.py) ...
    r = client.get(f"/api/v1/sessions/{sid}", headers={"Authorization": f"Bearer {view}"})
    assert r.status_code == 401
    assert _refused(client, f"/api/v1/sessions/{other}/stream?token={view}") == 4401
    # ... and no other view: another session's, or an exercise's
    assert _refused(viewer, f"/api/v1/sessions/{other}/viser?token={view}") == 4401
    assert _refused(viewer, f"/api/v1/exercises/elbow-flexion/viser?token={view}") == 4401
    ex_view = _view_token(client, team.alice, "exercises/elbow-flexion")
    assert _refused(viewer, f"/api/v1/sessions/{sid}/viser?token={ex_view}") == 4401
    assert client.app.state.viewer.views() == {}  # nothing was started for them


def test_a_view_token_is_relayed_to_its_view(client, live, team) -> None:
    view = _view_token(client, team.alice, "exercises/elbow-flexion")
    url = f"ws://{live}/api/v1/exercises/elbow-flexion/viser?token={view}"
    msgs = _collect(url, lambda ms: "/arm/sphere" in _names(ms))
    assert "/arm/sphere" in _names(msgs)


def test_an_open_relay_closes_once_its_token_is_revoked(client, live, team, monkeypatch) -> None:
    """Signing out closes the 3D view at its next token check (security.guard_socket,
    shortened here) with 4401; until then the view is relayed."""
    from app.server import security

    monkeypatch.setattr(security, "SOCKET_RECHECK_S", 0.1)
    url = f"ws://{live}/api/v1/exercises/elbow-flexion/viser?token={_token(team.alice)}"
    with wsc.connect(url, subprotocols=[subprotocol()], max_size=2**26, open_timeout=60) as ws:
        assert isinstance(ws.recv(timeout=60), bytes)  # relayed
        r = client.post("/api/v1/auth/logout", headers=team.alice.headers)
        assert r.status_code == 204
        deadline = time.monotonic() + 60  # a bound for a failing run, not a window
        with pytest.raises(websockets.exceptions.ConnectionClosed) as info:
            while time.monotonic() < deadline:
                ws.recv(timeout=max(0.1, deadline - time.monotonic()))
    assert info.value.rcvd is not None and info.value.rcvd.code == 4401
