"""Overload guards through the real app: the body limit (413 before parsing and before
authentication), the waypoint cap, the caps on live streams, and the worker pool."""

from __future__ import annotations

import asyncio
import contextlib
import select
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import anyio.to_thread
import httpx
import pytest
import uvicorn
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.server import Settings, create_app, workers
from app.server import db as db_module
from app.server import exercises as service
from app.server.limits import TOO_MANY, BodyLimitMiddleware, InflightLimit
from app.server.schemas_exercises import MAX_WAYPOINTS

from .conftest import add_user, patient_body, token_headers

MiB = 1 << 20
PATIENTS = "/api/v1/patients"
UPLOAD = "/api/v1/exercises/upload"
CSV_HEADER = "t,q1,q2,q3,q4,q5,q6,q7"
GOOD_CSV = CSV_HEADER + "\n0,0,0,0,90,0,0,0\n3,30,40,0,60,0,0,0\n6,0,0,0,90,0,0,0\n"


@pytest.fixture
def settings(tmp_path, database_url: str) -> Settings:
    return Settings(
        data_dir=tmp_path / "data",
        database_url=database_url,
        max_streams_per_user=2,
        max_streams=3,
    )


# ------------------------------------------------------------------ body limit


def test_an_unauthenticated_10_mb_body_is_413_with_a_json_message(client) -> None:
    r = client.post(PATIENTS, content=b"[" + b"1," * (5 * MiB) + b"1]")
    assert r.status_code == 413
    assert r.headers["content-type"] == "application/json"
    assert "larger than 1048576 bytes" in r.json()["detail"]
    assert "x-request-id" in r.headers  # an answer like any other (request id, headers)
    # a normal request passes: without a token it reaches the login check
    assert client.post(PATIENTS, json=patient_body()).status_code == 401


def test_a_body_at_the_limit_is_not_refused(client, team) -> None:
    exact = b" " * (MiB - 2) + b"{}"  # JSON of exactly the limit: parsed, then validated
    r = client.post(PATIENTS, content=exact, headers=team.alice.headers)
    assert r.status_code == 422
    r = client.post(PATIENTS, content=exact + b" ", headers=team.alice.headers)
    assert r.status_code == 413
    r = client.post(PATIENTS, json=patient_body(), headers=team.alice.headers)
    assert r.status_code == 201, r.text


def test_the_csv_upload_has_its_own_larger_limit(client, team, app) -> None:
    """A file of the upload's 1 MiB (plus the multipart framing) passes the body limit
    and is stored; more than the upload's own limit is a 413 before authentication."""
    pad = "# padding\n" * ((service.MAX_CSV_BYTES - len(GOOD_CSV)) // 10)
    text = GOOD_CSV + pad
    assert MiB - 1000 < len(text) <= service.MAX_CSV_BYTES
    form = {"name": "padded", "units": "deg"}
    files = {"file": ("w.csv", text.encode())}
    r = client.post(UPLOAD, files=files, data=form, headers=team.alice.headers)
    assert r.status_code == 201, r.text  # the whole request is over 1 MiB
    assert client.post(UPLOAD, files=files, data=form).status_code == 401  # not a 413
    huge = {"file": ("w.csv", b"#" * (2 * MiB))}
    r = client.post(UPLOAD, files=huge, data=form)  # no token: refused before the login
    assert r.status_code == 413 and "larger than" in r.json()["detail"]


async def _drive(middleware, chunks: list[bytes]) -> tuple[list[dict], int]:
    """``chunks`` through ``middleware`` around an app that reads the whole body;
    returns what was sent and how many bytes the app was given."""
    given = 0
    sent: list[dict] = []

    async def app(scope, receive, send) -> None:
        nonlocal given
        while True:
            message = await receive()
            given += len(message.get("body", b""))
            if not message.get("more_body"):
                break
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"ok"})

    queue = [
        {"type": "http.request", "body": c, "more_body": i < len(chunks) - 1}
        for i, c in enumerate(chunks)
    ]

    async def receive() -> dict:
        return queue.pop(0)

    async def send(message: dict) -> None:
        sent.append(message)

    scope = {"type": "http", "method": "POST", "path": "/x", "headers": []}
    await middleware(app)(scope, receive, send)
    return sent, given


def test_a_body_of_unknown_length_is_counted_and_never_handed_on_past_the_limit() -> None:
    def limited(app):
        return BodyLimitMiddleware(app, max_bytes=100, routes={})

    sent, given = asyncio.run(_drive(limited, [b"x" * 60, b"x" * 60, b"x" * 60]))
    assert sent[0]["status"] == 413 and given == 60  # the chunk that passed it went no further
    assert b"larger than 100 bytes" in sent[1]["body"]
    assert len([m for m in sent if m["type"] == "http.response.start"]) == 1
    sent, given = asyncio.run(_drive(limited, [b"x" * 50, b"x" * 50]))
    assert sent[0]["status"] == 200 and given == 100


@pytest.fixture
def served(settings) -> Iterator[int]:
    """The app (no control runtime: these requests never reach one) under a real
    uvicorn on 127.0.0.1; yields the port."""
    with _uvicorn(create_app(settings, runtime=None)) as port:
        yield port


@contextlib.contextmanager
def _uvicorn(app: Any) -> Iterator[int]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started and time.monotonic() < deadline and thread.is_alive():
        time.sleep(0.05)
    try:
        assert server.started, "uvicorn did not start"
        yield port
    finally:
        server.should_exit = True
        thread.join(30)


def _status(data: bytes) -> int:
    return int(data.split(b" ", 2)[1])


def _read_answer(sock: socket.socket, timeout: float = 10.0) -> bytes:
    sock.settimeout(timeout)
    data = b""
    with contextlib.suppress(ConnectionResetError, TimeoutError):
        while b"\r\n\r\n" not in data:
            more = sock.recv(65536)
            if not more:
                break
            data += more
    return data


def test_a_declared_10_mb_body_is_refused_before_a_byte_of_it_is_sent(served) -> None:
    with socket.create_connection(("127.0.0.1", served), timeout=10) as sock:
        sock.sendall(
            b"POST /api/v1/patients HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            b"Content-Type: application/json\r\nContent-Length: 10485760\r\n\r\n"
        )
        answer = _read_answer(sock)  # no body was sent: the answer cannot have read it
    assert _status(answer) == 413, answer[:200]


def test_a_chunked_10_mb_body_is_refused_once_past_the_limit(served) -> None:
    """Chunked, no Content-Length: the 413 comes while the client is still sending, long
    before the 10 MB are out (the sender stops at the first sign of an answer)."""
    chunk = b"x" * 65536
    frame = b"%x\r\n" % len(chunk) + chunk + b"\r\n"
    sent = 0
    with socket.socket() as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 65536)  # no deep send queue
        sock.settimeout(10)
        sock.connect(("127.0.0.1", served))
        sock.sendall(
            b"POST /api/v1/patients HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            b"Content-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n"
        )
        answered = False
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            for _ in range(10 * MiB // len(chunk)):  # at most the 10 MB
                readable, _w, _x = select.select([sock], [], [], 0)
                if readable:
                    answered = True
                    break
                sock.sendall(frame)
                sent += len(chunk)
        answer = _read_answer(sock)
    assert answered or answer, "no answer"
    assert _status(answer) == 413, answer[:200]
    assert sent < 10 * MiB


# ------------------------------------------------------------------ waypoints


def test_more_waypoints_than_the_cap_is_a_422_naming_it(client, team) -> None:
    wps = [{"t": 0.1 * i, "q": [0, 0, 0, 90, 0, 0, 0]} for i in range(MAX_WAYPOINTS + 1)]
    body = {"name": "long", "units": "deg", "waypoints": wps}
    r = client.post("/api/v1/exercises", json=body, headers=team.alice.headers)
    assert r.status_code == 422, r.text
    (error,) = r.json()["detail"]
    assert error["loc"] == ["body", "waypoints"] and str(MAX_WAYPOINTS) in error["msg"]
    rows = "\n".join(f"{0.1 * i:g},0,0,0,90,0,0,0" for i in range(MAX_WAYPOINTS + 1))
    r = client.post(
        UPLOAD,
        files={"file": ("w.csv", (CSV_HEADER + "\n" + rows + "\n").encode())},
        data={"name": "long", "units": "deg"},
        headers=team.alice.headers,
    )
    assert r.status_code == 422 and f"more than {MAX_WAYPOINTS} waypoints" in r.text


# ------------------------------------------------------------------ worker pool


def test_heavy_checks_run_in_a_worker_process(client, team, monkeypatch) -> None:
    """The lifespan started the pool; a check's function runs in another process (its
    pid is not ours), and the answers are the same as inline."""
    assert workers.active()
    import os

    assert workers.run(os.getpid) != os.getpid()
    body = {
        "name": "reach",
        "units": "deg",
        "waypoints": [
            {"t": 0.0, "q": [0, 0, 0, 90, 0, 0, 0]},
            {"t": 3.0, "q": [30, 40, 0, 60, 0, 0, 0]},
            {"t": 6.0, "q": [0, 0, 0, 90, 0, 0, 0]},
        ],
    }
    pooled = client.post("/api/v1/exercises", json=body, headers=team.alice.headers)
    assert pooled.status_code == 201, pooled.text
    monkeypatch.setattr(workers, "run", lambda fn, *args: fn(*args))
    inline = client.post("/api/v1/exercises", json=body, headers=team.alice.headers)
    assert inline.status_code == 201
    for key in ("duration_s", "peak_speed_rad_s", "peak_acceleration_rad_s2", "peak_torque_nm"):
        assert pooled.json()[key] == inline.json()[key]


# ------------------------------------------------------------------ stream caps


def _session(client, actor) -> int:
    r = client.post(PATIENTS, json=patient_body(f"P-{actor.username}"), headers=actor.headers)
    assert r.status_code == 201, r.text
    plan = [{"exercise_id": "elbow-flexion", "repetitions": 1, "speed": 1.0}]
    body = {"patient_id": r.json()["id"], "exercises": plan, "clock": "fast"}
    r = client.post("/api/v1/sessions", json=body, headers=actor.headers)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _url(sid: int, actor) -> str:
    return f"/api/v1/sessions/{sid}/stream?token={actor.headers['Authorization'].split()[1]}"


def _refusal(client: TestClient, url: str) -> tuple[int, str]:
    with pytest.raises(WebSocketDisconnect) as info, client.websocket_connect(url) as ws:
        ws.receive_json()
    return info.value.code, info.value.reason


def _wait_held(app, user: str, n: int) -> None:
    deadline = time.monotonic() + 10
    while app.state.streams.held(user) != n and time.monotonic() < deadline:
        time.sleep(0.02)
    assert app.state.streams.held(user) == n


def test_streams_are_capped_per_user_and_in_all_with_a_reason(client, team, app) -> None:
    mine, theirs = _session(client, team.alice), _session(client, team.bob)
    alice, bob = str(team.alice.id), str(team.bob.id)
    with contextlib.ExitStack() as open_:
        for _ in range(2):  # alice's cap
            ws = open_.enter_context(client.websocket_connect(_url(mine, team.alice)))
            assert "columns" in ws.receive_json()
        code, reason = _refusal(client, _url(mine, team.alice))
        assert code == TOO_MANY and "for this user (at most 2)" in reason
        ws = open_.enter_context(client.websocket_connect(_url(theirs, team.bob)))
        assert "columns" in ws.receive_json()  # bob is not held up by alice's streams
        code, reason = _refusal(client, _url(theirs, team.bob))
        assert code == TOO_MANY and "on this server (at most 3)" in reason
        assert app.state.streams.held() == 3
        # refused before any data, and without a token no slot is even looked at
        assert _refusal(client, f"/api/v1/sessions/{mine}/stream")[0] == 4401
    _wait_held(app, alice, 0)
    _wait_held(app, bob, 0)
    with client.websocket_connect(_url(mine, team.alice)) as ws:  # closing gave them back
        assert "columns" in ws.receive_json()


# ------------------------------------------------------------- requests in flight
def test_requests_over_the_inflight_limit_wait_and_stop_never_does() -> None:
    """Logic on an event loop: the application below is held until released, so what
    waits, what passes and what is refused does not depend on timing."""
    release = asyncio.Event()
    entered: list[str] = []

    async def held(scope, receive, send) -> None:
        entered.append(scope["path"])
        if scope["path"].startswith("/api/") and scope["method"] == "GET":
            await release.wait()
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b""})

    limited = InflightLimit(held, limit=2, wait_s=3600)

    async def scenario() -> dict:
        tasks = [asyncio.create_task(_one(limited, f"/api/v1/a{i}")) for i in range(3)]
        for _ in range(50):
            await asyncio.sleep(0)
        inside_while_full = limited.inside
        # a session's actions, a health probe and a static file pass a full limit at once
        passing = [("POST", f"/api/v1/sessions/7/{a}") for a in ("estop", "stop", "pause")]
        passing += [("GET", "/healthz"), ("GET", "/static/a.js")]
        others = [await _one(limited, p, method=m) for m, p in passing]
        # … a GET of the same path, or another POST, waits like any request
        late = asyncio.create_task(_one(limited, "/api/v1/sessions/7/stop"))
        for _ in range(50):
            await asyncio.sleep(0)
        waited = not late.done()
        release.set()
        statuses = [await t for t in tasks]
        return {
            "inside": inside_while_full,
            "others": others,
            "statuses": statuses,
            "waited": waited and await late == 200,
        }

    got = asyncio.run(scenario())
    assert got["inside"] == 2  # the third waited outside the application
    assert got["others"] == [200] * 5 and got["waited"]
    assert got["statuses"] == [200, 200, 200]  # the one that waited got in once a place freed
    assert entered[:2] == ["/api/v1/a0", "/api/v1/a1"] and "/api/v1/a2" in entered
    assert limited.inside == 0 and limited.refused == 0


def test_a_request_that_finds_no_place_in_time_is_a_503_busy() -> None:
    async def never(scope, receive, send) -> None:
        await asyncio.Event().wait()

    limited = InflightLimit(never, limit=1, wait_s=0.01)

    async def scenario() -> tuple[int, bytes, dict]:
        first = asyncio.create_task(_one(limited, "/api/v1/a"))
        await asyncio.sleep(0)
        sent = await _sent(limited, "/api/v1/b")
        first.cancel()
        return sent[0]["status"], sent[1]["body"], dict(sent[0]["headers"])

    status, body, headers = asyncio.run(scenario())
    assert status == 503 and b"the server is busy" in body
    assert headers[b"retry-after"] == b"1"
    assert limited.refused == 1


async def _sent(app, path: str, method: str = "GET") -> list[dict]:
    sent: list[dict] = []

    async def receive() -> dict:
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message: dict) -> None:
        sent.append(message)

    await app({"type": "http", "method": method, "path": path, "headers": []}, receive, send)
    return sent


async def _one(app, path: str, method: str = "GET") -> int:
    return int((await _sent(app, path, method))[0]["status"])


def test_a_flood_larger_than_the_database_pool_never_waits_for_a_connection(
    tmp_path, database_url: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The soak bench's jam, scaled down: 4 connections, 4 threads, 400 authenticated
    requests from 100 clients (the login check, the ownership check and the endpoint
    are separate thread hops, the connection held between them). Without the limit
    the threads end up waiting for connections held by requests waiting for a thread,
    and the pool's 30 s timeout answers 500s (this test with ``limit = 40`` sees them);
    with fewer requests inside than connections, every request gets one: all 200."""
    limit = 3
    monkeypatch.setattr(db_module, "POOL_SIZE", 4)
    monkeypatch.setattr(db_module, "POOL_OVERFLOW", 0)
    settings = Settings(
        data_dir=tmp_path / "data",
        database_url=database_url,
        max_inflight_requests=limit,
        busy_wait_s=120,
    )
    app = create_app(settings, runtime=None)

    async def four_threads(scope, receive, send) -> None:  # anyio's 40, scaled like the pool
        anyio.to_thread.current_default_thread_limiter().total_tokens = 4
        await app(scope, receive, send)

    with _uvicorn(four_threads) as port:
        headers = token_headers(app, add_user(app, "flood", "therapist"))
        base = f"http://127.0.0.1:{port}"
        r = httpx.post(base + PATIENTS, headers=headers, json=patient_body(), timeout=60)
        assert r.status_code == 201, r.text
        one = f"{PATIENTS}/{r.json()['id']}"  # three hops: login check, ownership, endpoint

        async def flood() -> list[int]:
            async with httpx.AsyncClient(
                base_url=base, headers=headers, timeout=httpx.Timeout(300)
            ) as c:
                sem = asyncio.Semaphore(100)  # 100 clients at once, 400 requests

                async def get() -> int:
                    async with sem:
                        return (await c.get(one)).status_code

                return list(await asyncio.gather(*(get() for _ in range(400))))

        statuses = asyncio.run(flood())
    assert statuses == [200] * 400, sorted(set(statuses))


def test_a_too_large_body_is_refused_before_it_waits_for_a_place(settings) -> None:
    """The body limit is outside the in-flight limit: a 10 MB body is a 413 at once,
    never a 503 after waiting (the soak bench saw 503s while the order was reversed)."""
    order = [m.cls for m in create_app(settings, runtime=None).user_middleware]  # outer first
    assert order.index(BodyLimitMiddleware) < order.index(InflightLimit)  # type: ignore[arg-type]
