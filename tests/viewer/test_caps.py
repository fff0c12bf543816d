"""The caps on 3D views, through the public API: per user and in all, with reasons."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from contextlib import ExitStack
from typing import Any

import httpx
import pytest
import uvicorn
import websockets.sync.client as wsc
from websockets.exceptions import ConnectionClosed

from app.server import Settings, create_app
from app.server.limits import TOO_MANY
from app.viewer.client import subprotocol


@pytest.fixture
def settings(tmp_path, database_url: str) -> Settings:
    return Settings(
        data_dir=tmp_path / "data", database_url=database_url, max_views_per_user=2, max_views=3
    )


@pytest.fixture
def served(settings, client) -> Iterator[tuple[str, Any]]:
    """A second app (previews only: no control runtime) on the same database, under
    uvicorn on 127.0.0.1; yields its address and its app."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = create_app(settings, runtime=None)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started and time.monotonic() < deadline and thread.is_alive():
        time.sleep(0.05)
    assert server.started, "uvicorn did not start"
    yield f"127.0.0.1:{port}", app
    server.should_exit = True
    thread.join(30)


def _token(actor) -> str:
    return actor.headers["Authorization"].split()[1]


def _open(stack: ExitStack, host: str, exercise: str, actor) -> None:
    """Open the exercise's view and keep it open (a first frame came through)."""
    url = f"ws://{host}/api/v1/exercises/{exercise}/viser?token={_token(actor)}"
    ws = stack.enter_context(wsc.connect(url, subprotocols=[subprotocol()], open_timeout=60))
    assert isinstance(ws.recv(timeout=60), bytes)


def _refused(host: str, exercise: str, actor) -> tuple[int, str]:
    url = f"ws://{host}/api/v1/exercises/{exercise}/viser?token={_token(actor)}"
    with (
        wsc.connect(url, subprotocols=[subprotocol()], open_timeout=60) as ws,
        pytest.raises(ConnectionClosed) as info,
    ):
        ws.recv(timeout=20)
    assert info.value.rcvd is not None
    return info.value.rcvd.code, info.value.rcvd.reason


def _wait(cond: Any) -> None:
    deadline = time.monotonic() + 10
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert cond()


def test_one_user_cannot_use_up_everyones_views(served, team) -> None:
    dashboard, app = served
    hub = app.state.viewer
    http = httpx.Client(base_url=f"http://{dashboard}", timeout=30)
    host = f"127.0.0.1:{app.state.viewer_listener.port}"  # the 3D view's own origin
    ids = [
        e["id"] for e in http.get("/api/v1/exercises", headers=team.alice.headers).json()["items"]
    ]
    assert len(ids) >= 4
    a, b, c, d = ids[:4]
    alice, bob = str(team.alice.id), str(team.bob.id)
    with ExitStack() as stack:
        _open(stack, host, a, team.alice)
        _open(stack, host, b, team.alice)
        code, reason = _refused(host, c, team.alice)
        assert code == TOO_MANY and "for this user (at most 2)" in reason
        r = http.post(f"/api/v1/exercises/{c}/view-token", headers=team.alice.headers)
        assert r.status_code == 429 and "for this user" in r.json()["detail"]
        _open(stack, host, c, team.bob)  # bob still has his own views
        code, reason = _refused(host, d, team.admin)
        assert code == TOO_MANY and "on this server (at most 3)" in reason
        _open(stack, host, a, team.bob)  # joining a view that exists is never refused
        assert len(hub.views()) == 3 and hub.held_by(alice) == 2 and hub.held_by(bob) == 2
    # everyone left: the views idle (not yet reaped), each counted for its last watcher;
    # alice paging on to another preview stops her own unwatched one to make room
    _wait(lambda: all(not v["watchers"] for v in hub.views().values()))
    with ExitStack() as stack:
        _open(stack, host, d, team.alice)
        assert len(hub.views()) == 3 and hub.held_by(alice) <= 2
        assert f"exercise-{d}" in hub.views()
    http.close()
