"""Fixtures of the 3D view tests: the server fixtures, the 3D view's own listener (a
real uvicorn on 127.0.0.1, for bounded WebSocket reads) and its app in-process, and a
decoder of viser's wire format."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import msgspec
import pytest
import zstandard
from fastapi.testclient import TestClient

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
def live(client) -> str:  # noqa: F811  (the fixtures above)
    """The 3D view's own listener of ``client``'s app (``app.viewer.listener``: a real
    uvicorn on 127.0.0.1, started by the app's lifespan, sharing its runtime, users and
    database); ``127.0.0.1:<port>``. It serves viser's page and the relays only: the
    REST calls go to ``client``."""
    listener = client.app.state.viewer_listener
    assert listener.running and listener.port > 0
    return f"127.0.0.1:{listener.port}"


@pytest.fixture
def viewer(client) -> Iterator[TestClient]:  # noqa: F811
    """The viewer app (the 3D view's origin) in-process, without a lifespan of its own
    (it shares ``client``'s app state)."""
    with TestClient(client.app.state.viewer_app) as c:
        yield c
