"""The runtime supervisor's logic on injected clocks: watchdogs, the web watch, leases,
the journal, the state machine's journal events, e-stop authorisation, the protocol.

No control process and no wall-clock window: what the real processes do is tested
through the API (tests/server/test_runtime_api.py, tests/runtime/test_processes.py).
"""

from __future__ import annotations

import math
import socket
import threading
from datetime import timedelta
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import jwt
import pytest

from app.reasons import Reason
from app.runtime import estop, protocol
from app.runtime.cpu import realtime_capacity
from app.runtime.journal import Journal, JournalBusy
from app.runtime.lease import LeaseHeld, Leases, normalise_target
from app.runtime.spec import PlanItem, SessionSpec, spec_from_dict, spec_to_dict
from app.runtime.states import ACTIONS, EXPECT, transition_event
from app.runtime.supervisor import RuntimeConfig, RuntimeError_, Supervisor, _took_effect
from app.runtime.watch import Watchdog


class FakeClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


# ------------------------------------------------------------------------- watchdog
def test_a_watchdog_expires_only_after_its_timeout() -> None:
    clock = FakeClock()
    w = Watchdog(0.5, clock)
    clock.t += 0.5
    assert not w.expired  # exactly the timeout: not yet
    clock.t += 0.001
    assert w.expired
    w.feed()
    assert not w.expired and w.silent_for() == 0.0


def test_a_closed_watchdog_is_expired_at_once() -> None:
    w = Watchdog(10.0, FakeClock())
    w.close()
    assert w.expired


def test_a_watchdog_needs_a_positive_timeout() -> None:
    with pytest.raises(ValueError, match="> 0"):
        Watchdog(0.0)


# ------------------------------------------------------------------------- web watch
class StubProc:
    def __init__(self, state: str) -> None:
        self.state, self.alive, self.sent, self.pending = state, True, [], {}

    def send(self, cmd: str, **kw: Any) -> None:
        self.sent.append((cmd, kw))


class StubClient:
    def push(self, msg: dict[str, Any], must: bool = False) -> None:
        pass


@pytest.fixture
def sup(tmp_path: Path):
    clock = FakeClock()
    s = Supervisor(RuntimeConfig(address="unix:/x", key="k", data_dir=str(tmp_path)), now=clock)
    s.clock = clock  # type: ignore[attr-defined]
    yield s
    s.journal.close()


def test_a_web_stall_shorter_than_the_timeout_stops_nothing(sup) -> None:
    moving, armed = StubProc("running"), StubProc("armed")
    sup.sessions = {1: moving, 2: armed}
    web = sup.web_connected(StubClient())
    sup.clock.t += 1.99  # the default timeout is 2 s
    assert sup.check_web() is None and moving.sent == []
    web.feed()
    sup.clock.t += 1.99
    assert sup.check_web() is None and moving.sent == []


def test_a_silent_web_side_gets_one_protective_stop_of_the_moving_sessions(sup) -> None:
    moving, paused, armed = StubProc("running"), StubProc("paused"), StubProc("armed")
    sup.sessions = {1: moving, 2: paused, 3: armed}
    sup.web_connected(StubClient())
    sup.clock.t += 2.5
    why = sup.check_web()
    assert why is not None and "did not answer for 2.5 s" in why
    for p in (moving, paused):
        assert [c for c, _ in p.sent] == ["protective_stop"]
        # the reason as a template and its values, for the dashboard's language
        reason = Reason.from_dict(p.sent[0][1]["reason"])
        assert reason is not None and reason.english() == why
        assert why.endswith(": protective stop") and reason.params == {"s": 2.5}
    assert armed.sent == []  # nothing moves there: nothing to stop
    sup.clock.t += 5
    assert sup.check_web() is None and len(moving.sent) == 1  # once, not every tick


def test_a_web_side_that_hangs_up_is_a_protective_stop_at_once(sup) -> None:
    moving = StubProc("running")
    sup.sessions = {1: moving}
    web = sup.web_connected(StubClient())
    web.close()
    why = sup.check_web()
    assert why is not None and "disconnected" in why
    assert moving.sent[0][0] == "protective_stop"


def test_a_reconnected_web_side_is_watched_afresh(sup) -> None:
    sup.web_connected(StubClient()).close()
    assert sup.check_web() is not None
    moving = StubProc("running")
    sup.sessions = {1: moving}
    sup.web_connected(StubClient())
    assert sup.check_web() is None and moving.sent == []


# ------------------------------------------------------------------------- leases
@pytest.mark.parametrize(
    ("a", "b"),
    [
        ("localhost", "127.0.0.1"),
        ("LOCALHOST.", "127.0.0.1"),
        ("::ffff:127.0.0.1", "127.0.0.1"),
        ("[::1]", "::1"),
    ],
)
def test_one_robot_has_one_target_however_it_is_written(a: str, b: str) -> None:
    ta = normalise_target(1, {"kind": "hardware", "host": a, "port": 9000})
    tb = normalise_target(2, {"kind": "hardware", "host": b, "port": 9000})
    assert ta == tb and ta.startswith("udp:")


def test_different_ports_and_simulated_arms_are_different_targets() -> None:
    hw = {"kind": "hardware", "host": "127.0.0.1"}
    assert normalise_target(1, {**hw, "port": 9000}) != normalise_target(1, {**hw, "port": 9001})
    assert normalise_target(1, {"kind": "sim"}) != normalise_target(2, {"kind": "sim"})


def test_a_leased_target_refuses_another_session_and_names_the_holder() -> None:
    leases = Leases()
    leases.take("udp:127.0.0.1:9000", 7)
    leases.take("udp:127.0.0.1:9000", 7)  # the same session again: idempotent
    with pytest.raises(LeaseHeld) as err:
        leases.take("udp:127.0.0.1:9000", 8)
    assert err.value.holder == 7 and "session 7" in str(err.value)
    leases.release("udp:127.0.0.1:9000", 8)  # not the holder: no effect
    assert leases.holder("udp:127.0.0.1:9000") == 7
    leases.release("udp:127.0.0.1:9000", 7)
    leases.take("udp:127.0.0.1:9000", 8)
    assert leases.snapshot() == {"udp:127.0.0.1:9000": 8}


# ------------------------------------------------------------------------- journal
def test_the_journal_numbers_entries_and_a_new_runtime_continues(tmp_path: Path) -> None:
    path = tmp_path / "journal.jsonl"
    j = Journal(path, now=lambda: 1000.0)
    a = j.append(3, "start", "running", "armed", who="alice", user_id=2, via="dashboard")
    b = j.append(3, "fault", "faulted", "running", reason="J4 too fast", session_t=1.23456)
    assert (a["seq"], b["seq"]) == (1, 2) and b["session_t"] == 1.2346
    assert [e["seq"] for e in j.since(1)] == [2]
    j.close()
    with open(path, "a") as f:
        f.write('{"v": 1, "seq": 3, "ses')  # a crash mid-write: a torn last line
    j2 = Journal(path)
    assert j2.seq == 2  # the torn line is not an entry
    c = j2.append(3, "rearm", "armed", "faulted")
    assert c["seq"] == 3 and [e["event"] for e in j2.since(0)] == ["start", "fault", "rearm"]
    j2.close()


def test_one_runtime_per_journal(tmp_path: Path) -> None:
    j = Journal(tmp_path / "journal.jsonl")
    try:
        with pytest.raises(JournalBusy, match="one runtime per data directory"):
            Journal(tmp_path / "journal.jsonl", lock_timeout_s=0.05)
    finally:
        j.close()


def test_the_journal_refuses_unknown_events(tmp_path: Path) -> None:
    j = Journal(tmp_path / "journal.jsonl")
    try:
        with pytest.raises(ValueError, match="unknown journal event"):
            j.append(1, "teleport", "running")
    finally:
        j.close()


# ------------------------------------------------------------------------- states
@pytest.mark.parametrize(
    ("old", "new", "latched", "event"),
    [
        ("armed", "running", False, "start"),
        ("paused", "running", False, "resume"),
        ("running", "paused", False, "pause"),
        ("running", "faulted", False, "fault"),
        ("running", "stopped", True, "estop"),
        ("paused", "stopped", False, "stop"),
        ("running", "completed", False, "complete"),
        ("faulted", "armed", False, "rearm"),
        ("stopped", "armed", False, "rearm"),
        ("idle", "armed", False, None),  # arming a new process is part of start
    ],
)
def test_each_transition_is_one_journal_event(old, new, latched, event) -> None:
    assert transition_event(old, new, latched, None) == event


def test_every_action_ends_in_states_it_may_be_asked_from_again_or_not() -> None:
    assert set(EXPECT) == set(ACTIONS)
    assert "running" in EXPECT["start"] and "running" not in ACTIONS["start"]


# ------------------------------------------------------------------------- e-stop tokens
@pytest.fixture
def tokens(tmp_path: Path):
    from app.server import Settings
    from app.server.models import User
    from app.server.security import create_access_token, create_view_token

    settings = Settings(data_dir=tmp_path / "d")
    user = User(id=4, username="carol", role="therapist", password_hash="x")
    return (
        settings,
        create_access_token(user, settings),
        create_view_token(user, settings, "sessions/12"),
    )


def test_any_clinicians_login_token_may_stop_any_session(tokens) -> None:
    settings, login, _ = tokens
    assert estop.authorise(login, settings.secret, 12) == (4, "carol")
    assert estop.authorise(login, settings.secret, 99) == (4, "carol")


def test_a_view_token_stops_its_own_session_only(tokens) -> None:
    settings, _, view = tokens
    assert estop.authorise(view, settings.secret, 12) == (4, "carol")
    with pytest.raises(estop.Refused) as err:
        estop.authorise(view, settings.secret, 13)
    assert err.value.status == 403


@pytest.mark.parametrize("kind", ["empty", "wrong key", "none alg", "expired", "garbage"])
def test_anything_else_is_refused(tokens, kind: str) -> None:
    settings, login, _ = tokens
    claims = jwt.decode(login, settings.secret, algorithms=["HS256"])
    token = {
        "empty": "",
        "wrong key": jwt.encode(claims, "another key of enough length 0123456789", "HS256"),
        "none alg": jwt.encode(claims, None, algorithm="none"),
        "expired": jwt.encode(
            {**claims, "exp": claims["iat"] - timedelta(minutes=1).total_seconds()},
            settings.secret,
            "HS256",
        ),
        "garbage": "a.b.c",
    }[kind]
    with pytest.raises(estop.Refused) as err:
        estop.authorise(token, settings.secret, 12)
    assert err.value.status == 401


def test_the_listener_checks_tokens_as_the_server_signs_them() -> None:
    from app.server.security import ALGORITHM

    assert estop.ALGORITHM == ALGORITHM


# ------------------------------------------------------------------------- protocol
def test_protocol_lines_round_trip_with_non_finite_numbers() -> None:
    a, b = socket.socketpair()
    try:
        a.sendall(protocol.encode({"x": math.nan, "y": [1.5, math.inf]}) + protocol.encode({}))
        r = protocol.LineReader(b)
        first = r.read()
        assert first is not None and math.isnan(first["x"]) and first["y"][1] == math.inf
        assert r.read() == {}
        a.close()
        assert r.read() is None  # end of stream
    finally:
        b.close()


@pytest.mark.parametrize("line", [b"[1, 2]\n", b"{not json\n"])
def test_protocol_refuses_what_is_not_a_json_object(line: bytes) -> None:
    a, b = socket.socketpair()
    try:
        a.sendall(line)
        with pytest.raises(protocol.ProtocolError):
            protocol.LineReader(b).read()
    finally:
        a.close()
        b.close()


def test_protocol_refuses_an_oversized_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(protocol, "MAX_LINE", 1000)
    a, b = socket.socketpair()
    try:
        a.sendall(b"x" * 70000)
        with pytest.raises(protocol.ProtocolError, match="longer than"):
            protocol.LineReader(b).read()
    finally:
        a.close()
        b.close()


def test_a_session_spec_survives_the_protocol() -> None:
    spec = SessionSpec(
        session_id=5,
        mode="assistive",
        plan=(PlanItem("elbow-flexion", 2, 1.5), PlanItem("custom-x", 1, 1.0, {"t": [0, 1]})),
        controller="rbf-ftsmc-pp",
        gains={"k": 2.0},
        plant={"kind": "hardware", "host": "127.0.0.1", "port": 9000},
        rom_lower_deg=(-10.0,) * 7,
        q0=(0.0, 0.3, 0, 1.0, 0, 0, 0),
    )
    import json

    assert spec_from_dict(json.loads(json.dumps(spec_to_dict(spec)))) == spec


def test_the_runtime_processes_load_no_web_framework_database_or_viewer() -> None:
    """What the supervisor and a control process import (``plant.link`` too: a hardware
    session's worker imports it) leaves out everything of the web side."""
    import subprocess
    import sys

    code = (
        "import sys, app.runtime.supervisor, app.runtime.worker, app.runtime.estop, plant.link\n"
        "web = {'fastapi', 'starlette', 'uvicorn', 'sqlalchemy', 'alembic', 'psycopg',"
        " 'viser', 'pydantic', 'pydantic_settings', 'websockets'}\n"
        "mods = {m.split('.')[0] for m in sys.modules}\n"
        "print(sorted(mods & web), sorted(m for m in sys.modules if m.startswith"
        "(('app.server', 'app.viewer'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[] []"


def test_the_journal_never_reuses_a_seq_the_database_holds(tmp_path: Path) -> None:
    """A data directory restored without its journal (or a fresh one beside an old
    database): numbering starts above the database's highest seq, which the web side's
    idempotent ingest would otherwise take for entries it already has."""
    path = tmp_path / "journal.jsonl"
    j = Journal(path, floor=100)
    assert j.append(1, "start", "running", "armed")["seq"] == 101
    j.close()
    j = Journal(path, floor=50)  # the file is ahead of the database: the file wins
    assert j.append(1, "stop", "stopped", "running")["seq"] == 102
    j.close()


# ------------------------------------------------------------------ real-time capacity
class RtProc(StubProc):
    def __init__(self, state: str, clock: str = "realtime", sid: int = 1) -> None:
        super().__init__(state)
        self.ended = False
        self.spec = SessionSpec(
            session_id=sid, mode="passive", plan=(), controller="pd", clock=clock
        )


def _spec(sid: int, clock: str = "realtime") -> SessionSpec:
    return SessionSpec(
        session_id=sid,
        mode="passive",
        plan=(PlanItem("elbow-flexion"),),
        controller="pd",
        clock=clock,
    )


@pytest.fixture
def capped(tmp_path: Path):
    s = Supervisor(
        RuntimeConfig(address="unix:/x", key="k", data_dir=str(tmp_path), max_realtime=2)
    )
    yield s
    s.journal.close()


def test_a_realtime_session_past_the_cap_is_refused_naming_the_running_ones(capped) -> None:
    capped.sessions = {1: RtProc("running", sid=1), 2: RtProc("paused", sid=2)}
    with pytest.raises(RuntimeError_) as err:
        capped.launch(_spec(3), "start", "created")
    assert err.value.code == "unavailable"
    assert "already runs 2 real-time sessions (sessions 1, 2)" in str(err.value)
    assert "EXOREHAB_MAX_REALTIME_SESSIONS=2" in str(err.value)
    assert 3 not in capped.sessions and capped.leases.snapshot() == {}  # nothing started


def test_braked_ended_and_fast_sessions_leave_room(capped) -> None:
    gone = RtProc("running", sid=3)
    gone.ended = True
    capped.sessions = {
        1: RtProc("stopped", sid=1),  # braked linger: its loop sleeps
        2: RtProc("running", clock="fast", sid=2),  # faster than real time: not paced
        3: gone,
        4: RtProc("faulted", sid=4),
    }
    capped._admit(_spec(5))
    capped._admit(_spec(6))  # two admitted (their processes starting) fill the cap
    with pytest.raises(RuntimeError_, match="sessions 5, 6"):
        capped._admit(_spec(7))
    capped._admit(_spec(8, clock="fast"))  # never counted
    capped._admitting.discard(5)
    capped._admit(_spec(7))


def test_a_session_is_not_counted_against_itself(capped) -> None:
    capped.sessions = {1: RtProc("armed", sid=1), 2: RtProc("running", sid=2)}
    capped._admit(_spec(2))  # e.g. its own re-arm or a concurrent start of it


def test_rearming_a_braked_session_needs_room(capped) -> None:
    braked = RtProc("stopped", sid=3)
    capped.sessions = {1: RtProc("running", sid=1), 2: RtProc("running", sid=2), 3: braked}
    with pytest.raises(RuntimeError_, match="already runs 2 real-time sessions"):
        capped.command(3, "rearm")
    assert braked.sent == []  # the control process was never asked


@pytest.mark.parametrize(
    ("setting", "cpus", "cap"),
    [
        ("auto", {0}, 1),
        ("auto", {0, 1}, 2),
        ("auto", {0, 1, 2, 3}, 6),
        ("auto", set(range(8)), 14),
        ("3", {0, 1}, 3),
        (" 1 ", {0}, 1),
    ],
)
def test_the_realtime_capacity_setting(setting: str, cpus: set[int], cap: int) -> None:
    assert realtime_capacity(setting, cpus) == cap


@pytest.mark.parametrize("setting", ["0", "-1", "two", "1.5", "٣", ""])
def test_a_bad_realtime_capacity_is_refused_in_words(setting: str) -> None:
    with pytest.raises(ValueError, match="EXOREHAB_MAX_REALTIME_SESSIONS must be auto"):
        realtime_capacity(setting, {0, 1})


# ------------------------------------------------- web watch: busy is not gone
class FakeCpu:
    """The dashboard server's CPU time [s], as ``process_cpu_seconds`` reads it."""

    def __init__(self) -> None:
        self.s = 1.0

    def __call__(self) -> float:
        return self.s


@pytest.fixture
def watched(tmp_path: Path):
    clock, cpu = FakeClock(), FakeCpu()
    s = Supervisor(
        RuntimeConfig(address="unix:/x", key="k", data_dir=str(tmp_path)), now=clock, web_cpu=cpu
    )
    s.clock, s.cpu = clock, cpu  # type: ignore[attr-defined]
    yield s
    s.journal.close()


def _tick(sup, seconds: float, cpu_per_s: float) -> list[str]:
    """The watch thread's ticks (every 50 ms) for ``seconds``; the reasons it acted on."""
    acted = []
    for _ in range(round(seconds / 0.05)):
        sup.clock.t += 0.05
        sup.cpu.s += cpu_per_s * 0.05
        why = sup.check_web()
        if why is not None:
            acted.append(why)
    return acted


def test_a_silent_web_side_that_still_computes_gets_the_grace_then_a_stop(watched) -> None:
    moving = StubProc("running")
    watched.sessions = {1: moving}
    watched.web_connected(StubClient())
    assert _tick(watched, 9.9, cpu_per_s=0.8) == []  # silent 9.9 s, but busy: no stop
    assert moving.sent == []
    acted = _tick(watched, 0.3, cpu_per_s=0.8)  # past 5 × 2 s
    assert len(acted) == 1 and "did not answer for 10 s (busy)" in acted[0]
    assert [c for c, _ in moving.sent] == ["protective_stop"]


def test_a_silent_web_side_that_uses_no_cpu_is_stopped_after_the_timeout(watched) -> None:
    moving = StubProc("running")
    watched.sessions = {1: moving}
    web = watched.web_connected(StubClient())
    assert _tick(watched, 1.0, cpu_per_s=0.5) == []
    web.feed()  # its last line; then it stops (SIGSTOP, a deadlock): no line, no CPU
    acted = _tick(watched, 1.9, cpu_per_s=0.0)
    assert acted == [] and moving.sent == []
    acted = _tick(watched, 0.3, cpu_per_s=0.0)
    assert len(acted) == 1 and acted[0].endswith(" s: protective stop") and "busy" not in acted[0]
    assert "did not answer for 2 s" in acted[0] or "did not answer for 2.1 s" in acted[0]


def test_a_busy_web_side_that_answers_again_is_watched_afresh(watched) -> None:
    moving = StubProc("running")
    watched.sessions = {1: moving}
    web = watched.web_connected(StubClient())
    assert _tick(watched, 6.0, cpu_per_s=0.9) == []
    web.feed()
    assert _tick(watched, 1.9, cpu_per_s=0.0) == []  # then it hangs: 2 s from its CPU
    assert len(_tick(watched, 0.3, cpu_per_s=0.0)) == 1


def test_the_cpu_time_of_a_process_is_read_from_proc() -> None:
    import os

    from app.runtime.supervisor import process_cpu_seconds

    t0 = process_cpu_seconds(os.getpid())
    assert t0 is not None and t0 > 0
    x = 0
    for i in range(3_000_000):  # some CPU work: the reading grows (ticks of 10 ms)
        x += i
    t1 = process_cpu_seconds(os.getpid())
    assert t1 is not None and t1 > t0 and x > 0
    assert process_cpu_seconds(None) is None and process_cpu_seconds(2**22 + 12345) is None


# ------------------------------------------------------------- a process ending
def test_a_command_or_an_edit_that_meets_an_ended_process_is_answered_ended(capped) -> None:
    """The braked linger ran out between the web side's look and the runtime's: a
    re-arm is told ``ended`` (the web side then launches a new process), a stop of
    what has completed is illegal for that state, a range edit has nothing to narrow."""
    gone = RtProc("stopped", sid=3)
    gone.ended, gone.alive = True, False
    gone.end_recorded = threading.Event()
    gone.end_recorded.set()  # its supervising thread has recorded the end
    capped.sessions = {3: gone}
    with pytest.raises(RuntimeError_) as err:
        capped.command(3, "rearm")
    assert err.value.code == "ended"
    with pytest.raises(RuntimeError_) as err:
        capped.command(3, "pause")
    assert err.value.code == "illegal"  # a stopped session is not paused
    assert err.value.facts == {"action": "pause", "state": "stopped", "allowed": ["running"]}
    with pytest.raises(RuntimeError_) as err:
        capped.limits(3, [-10.0] * 7, [10.0] * 7)
    assert err.value.code == "ended"
    assert gone.sent == []


class _Recording:
    """An ``end_recorded`` whose wait is when the supervising thread records the end."""

    def __init__(self, proc: RtProc, state: str) -> None:
        self.proc, self.state, self.waited = proc, state, 0

    def wait(self, timeout: float) -> bool:
        assert 0 < timeout <= 1.0  # bounded
        self.waited += 1
        self.proc.state, self.proc.ended = self.state, True
        return True


def test_a_command_waits_for_a_process_recording_its_end_then_answers_for_that_end(capped):
    """The process has just exited; its supervising thread has not yet recorded the
    last status. A stop waits for that record (bounded), then answers for the state
    the session really ended in: illegal for a completed one, not "unavailable"."""
    ending = RtProc("running", sid=4)
    ending.alive = False
    ending.end_recorded = _Recording(ending, "completed")
    capped.sessions = {4: ending}
    with pytest.raises(RuntimeError_) as err:
        capped.command(4, "pause")
    assert err.value.code == "illegal" and ending.end_recorded.waited == 1


def test_an_actions_answer_carries_the_latch_and_fault_of_its_status() -> None:
    """The web side's copy of the status can lag the answer: the answer itself says
    where the action took effect, latched or not, and with what fault (and reason)."""
    reason = {"msgid": "emergency stop pressed by {who}", "params": {"who": "alice"}}
    proc = SimpleNamespace(
        state="stopped",
        status={
            "latched": True,
            "fault": "emergency stop pressed by alice",
            "fault_reason": reason,
        },
    )
    assert _took_effect(proc) == {
        "state": "stopped",
        "latched": True,
        "fault": "emergency stop pressed by alice",
        "fault_reason": reason,
    }
    proc.status = {}
    assert _took_effect(proc, "running") == {
        "state": "running",
        "latched": False,
        "fault": None,
        "fault_reason": None,
    }
