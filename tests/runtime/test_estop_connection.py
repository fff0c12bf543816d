"""The e-stop listener's connections (``app.runtime.estop``): HTTP/1.1 keep-alive, so
the dashboard's pre-opened connection carries every press (no handshake before a
stop), the answer in one piece per request, TCP_NODELAY on the accepted socket. Logic
only: a stand-in supervisor, 127.0.0.1, no timing asserted (the browser bench measures)."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import jwt
import pytest

from app.runtime.estop import EstopListener
from app.runtime.supervisor import RuntimeConfig

SECRET = "a test secret for the e-stop listener, long enough"


class _Supervisor:
    def __init__(self) -> None:
        self.stops: list[tuple[int, str | None]] = []

    def command(self, sid: int, action: str, who: str | None = None, **_: Any) -> dict[str, Any]:
        self.stops.append((sid, who))
        return {"state": "stopped", "latched": True, "live": False}


@pytest.fixture
def listener() -> Iterator[tuple[EstopListener, _Supervisor]]:
    sup = _Supervisor()
    config = RuntimeConfig(address="unix:/nowhere", key="k", data_dir="/nowhere", secret=SECRET)
    srv = EstopListener(sup, config)  # type: ignore[arg-type]
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05})
    thread.start()
    try:
        yield srv, sup
    finally:
        srv.shutdown()
        srv.server_close()
        thread.join(30)


def _read_answer(f: Any) -> tuple[str, dict[str, str], bytes]:
    status = f.readline().decode()
    headers: dict[str, str] = {}
    while (line := f.readline()) not in (b"\r\n", b""):
        k, _, v = line.decode().partition(":")
        headers[k.strip().lower()] = v.strip()
    return status, headers, f.read(int(headers.get("content-length", "0")))


def test_one_connection_carries_every_press(listener: tuple[EstopListener, _Supervisor]) -> None:
    srv, sup = listener
    now = int(time.time())
    claims = {"sub": "7", "name": "carol", "iat": now, "exp": now + 600}
    body = json.dumps({"token": jwt.encode(claims, SECRET, algorithm="HS256")}).encode()
    request = (
        f"POST /estop/12 HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: text/plain\r\n"
        f"Content-Length: {len(body)}\r\n\r\n"
    ).encode() + body
    with socket.create_connection(("127.0.0.1", srv.port), timeout=30) as s:
        f = s.makefile("rb")
        s.sendall(b"GET /estop/healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")  # the warm-up
        status, headers, _ = _read_answer(f)
        assert status.startswith("HTTP/1.1 200") and headers.get("connection") != "close"
        for _ in range(3):  # then the presses, on the same connection
            s.sendall(request)
            status, headers, data = _read_answer(f)
            assert status.startswith("HTTP/1.1 200"), (status, data)
            assert b'"latched": true' in data and headers.get("connection") != "close"
    assert sup.stops == [(12, "carol")] * 3


def test_the_accepted_socket_has_no_nagle(listener: tuple[EstopListener, _Supervisor]) -> None:
    srv, _ = listener
    seen: list[int] = []
    handler: Any = srv.RequestHandlerClass  # estop._Handler, the listener's own subclass
    setup = handler.setup

    def spy(self: Any) -> None:
        setup(self)
        seen.append(self.connection.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))

    handler.setup = spy
    with socket.create_connection(("127.0.0.1", srv.port), timeout=30) as s:
        s.sendall(b"GET /estop/healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        status, _, _ = _read_answer(s.makefile("rb"))
    assert status.startswith("HTTP/1.1 200")
    deadline = time.monotonic() + 30
    while not seen and time.monotonic() < deadline:
        time.sleep(0.01)
    assert seen and seen[0] != 0
    assert handler.timeout and handler.timeout > 20  # longer than the dashboard's warm-up
