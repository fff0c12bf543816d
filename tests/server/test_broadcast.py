"""The live stream's broadcaster (``app.server.broadcast``): one read and one encode per
tick for all of a session's watchers, bounded queues, and a lifetime tied to its
subscribers. The ticks are driven by the tests (an injected sleep): no wall clock."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from typing import Any

import pytest

from app.server.broadcast import Broadcaster, Broadcasts, Subscriber, encode_json, pump

from .test_limits import _session, _url

HEAD_KEYS = ["state", "fault", "progress", "latched", "loop", "frames"]
# the app's head (sessions._frame_reader) also says where the plan is
APP_KEYS = [*HEAD_KEYS[:-1], "exercise_index", "repetition", "frames"]


class Source:
    """A fake runtime: frames numbered from 0, one head for all, each read counted."""

    def __init__(self) -> None:
        self.rows: list[list[float | None]] = []
        self.reads = 0
        self.fail = False

    def push(self, n: int) -> None:
        self.rows += [[float(len(self.rows) + i), 0.5] for i in range(n)]

    def __call__(self, session_id: int, after: int) -> tuple[int, dict[str, Any], list[Any]]:
        self.reads += 1
        if self.fail:
            raise OSError("the runtime is gone")
        new = list(enumerate(self.rows))[after + 1 :]
        head = {"state": "running", "fault": None, "progress": 0.5, "latched": False, "loop": {}}
        return (new[-1][0] if new else after), head, [r for _, r in new]


class Counted:
    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, message: Any) -> str:
        self.calls += 1
        return encode_json(message)


def _drain(sub: Subscriber) -> list[str]:
    out = []
    while sub.pending():
        out.append(sub._q.get_nowait())
    return out


@pytest.mark.parametrize("n", [1, 5, 200])
def test_n_subscribers_get_the_same_string_encoded_once_per_tick(n: int) -> None:
    async def main() -> None:
        src, enc = Source(), Counted()
        b = Broadcaster(1, src, enc)
        subs = [Subscriber(size=64) for _ in range(n)]
        b.subscribers += subs
        for tick in range(10):
            src.push(3)
            b.tick()
            assert enc.calls == tick + 1  # one encode per tick, whatever n
        assert src.reads == 10
        got = [_drain(s) for s in subs]
        assert all(g == got[0] for g in got) and len(got[0]) == 10
        assert all(g[0] is got[0][0] for g in got)  # the very same string object
        msgs = [json.loads(t) for t in got[0]]
        assert list(msgs[0]) == HEAD_KEYS
        frames = [f for m in msgs for f in m["frames"]]
        assert [f[0] for f in frames] == [float(k) for k in range(30)]  # each frame once

    asyncio.run(main())


def test_a_late_joiner_gets_the_frames_sent_so_far_then_the_common_messages() -> None:
    async def main() -> None:
        src, enc = Source(), Counted()
        b = Broadcaster(1, src, enc, history=5)
        early, late = Subscriber(64), Subscriber(64)
        b.subscribers.append(early)
        src.push(4)
        b.tick()
        b.subscribers.append(late)
        src.push(2)
        b.tick()  # the joiner's message and the others': two encodes this tick only
        assert enc.calls == 3
        src.push(1)
        b.tick()
        assert enc.calls == 4
        e, la = _drain(early), _drain(late)
        assert [len(json.loads(t)["frames"]) for t in e] == [4, 2, 1]
        first = json.loads(la[0])["frames"]
        assert [f[0] for f in first] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]  # 4 sent + 2 new
        assert la[1] is e[2]

    asyncio.run(main())


def test_a_slow_subscriber_drops_its_oldest_messages_and_delays_no_one() -> None:
    async def main() -> None:
        src = Source()
        b = Broadcaster(1, src)
        slow, quick = Subscriber(size=4), Subscriber(size=4)
        b.subscribers += [slow, quick]
        received = []
        for _ in range(20):
            src.push(1)
            b.tick()  # never waits on a subscriber
            received += _drain(quick)  # the quick one reads after every tick
        assert len(received) == 20 and quick.dropped == 0
        assert slow.pending() == 4 and slow.dropped == 16  # bounded: the newest 4 kept
        kept = [json.loads(t)["frames"][0][0] for t in _drain(slow)]
        assert kept == [16.0, 17.0, 18.0, 19.0]

    asyncio.run(main())


def test_a_stalled_socket_does_not_hold_up_the_other_sockets() -> None:
    """:func:`pump` through a hub: one socket's send never returns, the other gets all."""

    async def main() -> None:
        src, steps = Source(), asyncio.Queue[None]()

        async def sleep(_s: float) -> None:
            await steps.get()

        hub = Broadcasts(src, queue=4, sleep=sleep)
        stuck, got = asyncio.Event(), []

        async def stalled_send(text: str) -> None:
            await stuck.wait()  # a client that never reads (never released)

        async def quick_send(text: str) -> None:
            got.append(text)

        async def watcher(send: Any) -> Subscriber:
            async with hub.subscribe(1) as sub:
                with contextlib.suppress(asyncio.CancelledError):
                    await pump(sub, send)
            return sub

        tasks = [asyncio.create_task(watcher(s)) for s in (stalled_send, quick_send)]
        for _ in range(50):  # the broadcaster's first tick, both subscribed
            await asyncio.sleep(0)
        for _ in range(30):
            src.push(1)
            steps.put_nowait(None)
            for _ in range(5):
                await asyncio.sleep(0)
        assert len(got) == 31  # the first tick and 30 more, none dropped
        subs = hub.active()[1].subscribers
        assert subs[0].dropped > 0 and subs[0].pending() == 4 and subs[1].dropped == 0
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        assert hub.active() == {}

    asyncio.run(main())


def test_the_broadcaster_ends_with_its_last_subscriber() -> None:
    async def main() -> None:
        src, steps = Source(), asyncio.Queue[None]()

        async def sleep(_s: float) -> None:
            await steps.get()

        hub = Broadcasts(src, sleep=sleep)
        async with hub.subscribe(7) as a:
            async with hub.subscribe(7) as b:
                assert list(hub.active()) == [7] and len(hub.active()[7].subscribers) == 2
                await a.get()
                await b.get()
            assert list(hub.active()) == [7]  # one left: it goes on
            steps.put_nowait(None)
            await a.get()
        assert hub.active() == {}  # the last one left: cancelled at once
        reads = src.reads
        for _ in range(5):
            steps.put_nowait(None)
            await asyncio.sleep(0)
        assert src.reads == reads  # it reads no more
        while not steps.empty():
            steps.get_nowait()
        async with hub.subscribe(7) as c:  # a new watcher starts a new one
            await c.get()
            assert src.reads == reads + 1

    asyncio.run(main())


def test_a_failing_read_ends_the_streams() -> None:
    async def main() -> None:
        src = Source()
        src.fail = True
        hub = Broadcasts(src)
        async with hub.subscribe(1) as sub:
            await asyncio.wait_for(pump(sub, _never), timeout=60)  # returns: it ended
        assert hub.active() == {}

    async def _never(text: str) -> None:
        raise AssertionError("nothing to send")

    asyncio.run(main())


def test_the_streams_of_a_session_share_one_broadcaster_in_the_app(client, team, app) -> None:
    sid = _session(client, team.alice)
    url = _url(sid, team.alice)
    with contextlib.ExitStack() as open_:
        sockets = [open_.enter_context(client.websocket_connect(url)) for _ in range(3)]
        for ws in sockets:
            assert "columns" in ws.receive_json()
            msg = ws.receive_json()
            assert list(msg) == APP_KEYS and msg["state"] is None  # not started
        assert list(app.state.broadcasts.active()) == [sid]
        assert len(app.state.broadcasts.active()[sid].subscribers) == 3
    deadline = time.monotonic() + 30  # bounded: the server notices the closed sockets
    while app.state.broadcasts.active() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert app.state.broadcasts.active() == {}


def test_a_late_tick_sends_only_the_newest_frames() -> None:
    """A busy server's late tick does not make a message bigger (and costlier to send
    to every socket) than ``max_rows``: the newest go, the rest are counted."""

    async def main() -> None:
        src = Source()
        b = Broadcaster(1, src, max_rows=5)
        sub = Subscriber(64)
        b.subscribers.append(sub)
        src.push(3)
        b.tick()
        src.push(12)  # a tick late by 12 frames' worth
        b.tick()
        first, late = (json.loads(t)["frames"] for t in _drain(sub))
        assert [f[0] for f in first] == [0.0, 1.0, 2.0]
        assert [f[0] for f in late] == [10.0, 11.0, 12.0, 13.0, 14.0]
        assert b.skipped == 7 and b.last == 14  # nothing is sent twice later

    asyncio.run(main())
