"""Fixtures of the 3D view tests: the server fixtures, a real uvicorn on 127.0.0.1 (for
bounded WebSocket reads), and a decoder of viser's wire format."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import msgspec
import pytest
import uvicorn
import zstandard

from ..server.conftest import (  # noqa: F401  (fixtures)
    _no_exorehab_environment,
    app,
    client,
    database_url,
    settings,
    team,
)


def decode(frame: bytes) -> list[dict[str, Any]]:
    """The messages of one viser server→client frame (zstd msgpack head + buffers)."""
    inner_len = int.from_bytes(frame[:8], "little")
    comp_len = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        frame[16 : 16 + comp_len], max_output_size=inner_len
    )
    return list(msgspec.msgpack.decode(inner)["messages"])


@pytest.fixture
def live(client) -> Iterator[str]:  # noqa: F811  (the fixtures above)
    """``client``'s app (its runtime, users, database) also served by uvicorn on a free
    127.0.0.1 port, without a second lifespan: a second app on the same data directory
    would start a second runtime, which the journal's lock refuses (one runtime per data
    directory); yields ``127.0.0.1:<port>``."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(client.app, host="127.0.0.1", port=port, log_level="warning", lifespan="off")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started and time.monotonic() < deadline and thread.is_alive():
        time.sleep(0.05)
    assert server.started, "uvicorn did not start"
    yield f"127.0.0.1:{port}"
    server.should_exit = True
    thread.join(30)
