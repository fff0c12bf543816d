"""A session's record covers the exercise and its stop, not the braked linger; the
loop's figures in the worker's status are the loop's own (paused included).

A fast-clock Worker driven tick by tick: simulated time, no wall-clock sleeps."""

from __future__ import annotations

from collections.abc import Iterator
from multiprocessing import Pipe
from typing import Any

import numpy as np
import pytest

from app.runtime.spec import PlanItem, SessionSpec
from app.runtime.telemetry import FrameRing
from app.runtime.worker import BRAKED_RECORD_S, CODE, Worker

DT = 1e-3


class Rig:
    """A fast-clock Worker driven tick by tick (also used by ``test_live_limits_active``)."""

    def __init__(
        self,
        controller: str = "pd-gravity",
        mode: str = "passive",
        plan: tuple[PlanItem, ...] = (PlanItem("elbow-flexion"),),
        **spec_fields: Any,
    ) -> None:
        spec = SessionSpec(
            session_id=1,
            mode=mode,
            plan=plan,
            controller=controller,
            clock="fast",
            **spec_fields,
        )
        self.ring = FrameRing(7, capacity=4096)
        self.a, self.b = Pipe()
        self.w = w = Worker(self.a, spec, self.ring)
        # a braked tick waits one period: on the simulated clock here, not the wall's
        w.idle = lambda s: w.clock.wait_until(w.clock.now() + s)
        self.statuses: list[dict[str, Any]] = []

    def drain(self) -> None:
        while self.b.poll():
            self.statuses.append(self.b.recv())

    def cmd(self, cmd: str) -> None:
        self.w.handle({"cmd": cmd})
        self.drain()

    def ticks(self, n: int) -> None:
        for _ in range(n):
            self.w.tick()
            if self.b.poll():
                self.drain()

    def close(self) -> None:
        self.ring.close()
        self.a.close()
        self.b.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


def test_braked_frames_stop_a_second_after_torque_off(rig: Rig) -> None:
    rig.cmd("start")
    rig.ticks(300)
    assert rig.w.state == "running" and rig.ring.written == 300
    rig.cmd("estop")  # torque off within the period
    assert rig.w.state == "stopped"
    t_off = rig.w.session_t
    rig.ticks(5000)  # 5 s braked: the process lingers (120 s by default), braked
    assert rig.w.state == "stopped" and not rig.w._exit
    braked = rig.ring.written - 300
    assert braked == round(BRAKED_RECORD_S / DT)  # the stop is visible, the linger is not
    last = rig.ring.frames[(rig.ring.written - 1) % rig.ring.capacity]
    assert last[1] == CODE["stopped"]
    assert last[0] == pytest.approx(t_off + BRAKED_RECORD_S - DT, abs=1e-6)
    assert rig.w.session_t == pytest.approx(t_off + 5.0, abs=1e-6)  # its clock runs on


def test_a_rearm_while_braked_is_recorded_for_a_second_too(rig: Rig) -> None:
    """The record shows that a re-arm moved nothing: a second of armed frames."""
    rig.cmd("start")
    rig.ticks(200)
    rig.cmd("estop")
    rig.ticks(3000)  # long past the stop's own second
    before = rig.ring.written
    rig.cmd("rearm")
    assert rig.w.state == "armed"
    rig.ticks(3000)
    n = round(BRAKED_RECORD_S / DT)
    assert rig.ring.written - before == n
    states = {rig.ring.frames[k % rig.ring.capacity][1] for k in range(before, before + n)}
    assert states == {CODE["armed"]}


def test_recording_resumes_when_the_session_runs_again(rig: Rig) -> None:
    rig.cmd("start")
    rig.ticks(200)
    rig.cmd("estop")
    rig.ticks(3000)
    before = rig.ring.written
    rig.cmd("rearm")
    rig.ticks(2000)  # armed, braked: its first second recorded (nothing moved), no more
    before += round(BRAKED_RECORD_S / DT)
    assert rig.w.state == "armed" and rig.ring.written == before
    rig.cmd("start")
    rig.ticks(100)
    assert rig.w.state == "running" and rig.ring.written == before + 100
    rig.cmd("stop")  # holds the reference 0.5 s, then torque off
    rig.ticks(600 + 3000)
    assert rig.w.state == "stopped"
    new = rig.ring.written - before - 100
    assert new == pytest.approx(500 + round(BRAKED_RECORD_S / DT), abs=2)
    # frame times only go forward
    n = min(rig.ring.written, rig.ring.capacity)
    idx = np.arange(rig.ring.written - n, rig.ring.written) % rig.ring.capacity
    assert np.all(np.diff(rig.ring.frames[idx, 0]) > 0)


def test_the_loop_rate_while_paused_is_the_loops() -> None:
    rig = Rig("rbf-ftsmc-pp")  # the clinical default: pd-gravity leaves the band when paused
    try:
        _paused(rig)
    finally:
        rig.close()


def _paused(rig: Rig) -> None:
    rig.cmd("start")
    rig.ticks(1500)
    rig.cmd("pause")
    rig.ticks(2500)
    assert rig.w.state == "paused"
    loop = rig.w.status()["loop"]
    assert loop["rate_hz"] == pytest.approx(1000.0, abs=1.0)  # paused, the loop still runs
    assert loop["missed_per_s"] == 0 and loop["missed_deadlines"] == 0
    assert loop["cycles"] == 4000
    for key in (
        "lateness_p50_us",
        "lateness_p99_us",
        "lateness_max_us",
        "own_cost_p50_us",
        "own_cost_p99_us",
        "own_cost_max_us",
        "period_ms",
    ):
        assert isinstance(loop[key], float), key
    rig.cmd("estop")
    rig.ticks(3000)  # braked 3 s: the loop is not running, and says so
    assert rig.w.status()["loop"]["rate_hz"] == 0.0


def test_a_shutdown_closes_the_plant_and_reads_it_no_more(rig: Rig) -> None:
    """A shutdown arriving while braked frames are recorded closes the plant; the loop
    then leaves at once, without reading the closed plant (a hardware plant raises
    ``LifecycleError`` there: a CI run's control process ended on that traceback)."""
    from plant.errors import LifecycleError

    plant = rig.w.plant
    closed: list[bool] = []

    class Closing:
        """The simulated plant, but closed like a hardware one: read() raises."""

        def __getattr__(self, name: str) -> Any:
            return getattr(plant, name)

        def close(self) -> None:
            closed.append(True)

        def read(self) -> Any:
            if closed:
                raise LifecycleError("read() needs configure() first")
            return plant.read()

    rig.w.plant = Closing()  # type: ignore[assignment]
    rig.cmd("start")
    rig.ticks(100)
    rig.cmd("estop")  # braked frames for a second from here
    rig.ticks(10)
    rig.b.send({"cmd": "shutdown"})
    rig.w.run()  # returns: no read after the close
    assert closed == [True] and rig.w._exit
