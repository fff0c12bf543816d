"""The closed loop: plant + controller + reference (+ safety), on an injected clock.

One cycle is ``read → safety check → controller → safety filter → write``, every
period. The same :class:`ControlLoop` serves the studies (``exorehab simulate`` /
``compare``, free-running :class:`FastClock`) and the session runtime (paced by
:class:`RealtimeClock`): there is one loop, not two.

The hot path allocates only what the controller and plant return; recording writes
into preallocated arrays (:class:`Recorder`), and metrics are computed after the run
(or streamed by the runtime).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from control.base import Controller, RefSample
from plant import JointCommand, JointState, Lifecycle, Plant, PlantError

from .safety import FaultCode, Safety, SafetyState

__all__ = ["ControlLoop", "FastClock", "LoopStats", "RealtimeClock", "Recorder", "RefSource"]

Vec = npt.NDArray[np.float64]


class RefSource(Protocol):
    """A therapy mode (``control.modes``): ``reset(state)``, then ``update`` per period."""

    def reset(self, state: JointState) -> None: ...
    def update(self, t: float, dt: float, state: JointState) -> RefSample: ...
    @property
    def done(self) -> bool: ...


PhiFn = Callable[[float], Vec]
"""``phi(t) -> (n,)``: the prescribed-performance envelope (eq 4), for the safety band."""


class Clock(Protocol):
    def now(self) -> float: ...
    def wait_until(self, deadline: float) -> float:
        """Block until ``deadline`` [s on this clock]; return the wake-up time."""
        ...


class FastClock:
    """Simulated time: never waits, never late (studies and tests)."""

    def __init__(self) -> None:
        self._t = 0.0

    def now(self) -> float:
        return self._t

    def wait_until(self, deadline: float) -> float:
        self._t = max(self._t, deadline)
        return self._t


class RealtimeClock:
    """Wall-clock pacing: sleep until ``spin_s`` before the deadline, then spin.

    Measured on a machine like this one (``architecture.md``): plain ``time.sleep``
    pacing gives p99 lateness ~0.23 ms with 10–27 ms outliers; sleep-then-spin gives
    p99 ~22 µs. The spin costs CPU only for ``spin_s`` per period.
    """

    def __init__(self, spin_s: float = 2e-4) -> None:
        self.spin_s = spin_s
        self._t0 = time.perf_counter()

    def now(self) -> float:
        return time.perf_counter() - self._t0

    def wait_until(self, deadline: float) -> float:
        remaining = deadline - self.now()
        if remaining > self.spin_s:
            time.sleep(remaining - self.spin_s)
        while (now := self.now()) < deadline:
            pass
        return now


@dataclass
class LoopStats:
    """Loop health: lateness of each wake-up past its deadline, and misses.

    ``recent`` is a preallocated ring of the last ``len(recent)`` lateness values [s]
    (no growth on the 1 kHz path); ``lateness`` keeps every value only if asked.
    """

    cycles: int = 0
    missed: int = 0  # cycles whose work ended after the next deadline
    lateness_max_s: float = 0.0
    lateness: list[float] = field(default_factory=list)  # filled only if requested
    recent: Vec = field(default_factory=lambda: np.zeros(2000))
    #: lateness histogram over the whole run, 1 µs bins, the last bin ≥ 50 ms
    hist: npt.NDArray[np.int64] = field(default_factory=lambda: np.zeros(50001, np.int64))

    def record(self, late: float) -> None:
        """One wake-up's lateness [s] (O(1), no allocation)."""
        self.lateness_max_s = max(self.lateness_max_s, late)
        self.recent[self.cycles % self.recent.size] = late
        self.hist[min(max(int(late * 1e6), 0), 50000)] += 1

    def percentile_us(self, p: float) -> float:
        """The ``p``-th percentile of the whole run's lateness [µs], from the histogram."""
        total = int(self.hist.sum())
        if total == 0:
            return 0.0
        return float(np.searchsorted(np.cumsum(self.hist), p / 100.0 * total))

    def health(self, dt: float) -> dict[str, float]:
        """Lateness p50/p99/max [µs] over the whole run, misses, cycles, and the rate."""
        return {
            "cycles": self.cycles,
            "missed_deadlines": self.missed,
            "lateness_p50_us": self.percentile_us(50),
            "lateness_p99_us": self.percentile_us(99),
            "lateness_max_us": round(self.lateness_max_s * 1e6, 1),
            "period_ms": dt * 1e3,
        }


class Recorder:
    """Preallocated telemetry of one run, every ``decimate``-th cycle.

    Arrays (rows = samples): ``t`` (N,), and (N, n): ``q``, ``qd``, ``q_ref``,
    ``qd_ref``, ``tau`` (after the safety filter), ``phi``, ``s``; ``safety`` (N,)
    holds the :class:`SafetyState` index.
    """

    FIELDS = ("q", "qd", "q_ref", "qd_ref", "tau", "phi", "s")

    def __init__(self, n: int, capacity: int, decimate: int = 1) -> None:
        self.n, self.capacity, self.decimate = n, capacity, max(1, decimate)
        self.t = np.full(capacity, np.nan)
        self.safety = np.zeros(capacity, dtype=np.int8)
        for f in self.FIELDS:
            setattr(self, f, np.full((capacity, n), np.nan))
        self.size = 0
        self._k = 0

    def record(
        self, t: float, s: JointState, ref: RefSample, tau: Vec, phi: Vec, sv: Vec, safety: int
    ) -> None:
        k = self._k
        self._k += 1
        if k % self.decimate or self.size >= self.capacity:
            return
        i = self.size
        self.t[i] = t
        self.q[i] = s.q  # type: ignore[attr-defined]
        self.qd[i] = s.qd  # type: ignore[attr-defined]
        self.q_ref[i] = ref.q  # type: ignore[attr-defined]
        self.qd_ref[i] = ref.qd  # type: ignore[attr-defined]
        self.tau[i] = tau  # type: ignore[attr-defined]
        self.phi[i] = phi  # type: ignore[attr-defined]
        self.s[i] = sv  # type: ignore[attr-defined]
        self.safety[i] = safety
        self.size += 1

    def arrays(self) -> dict[str, npt.NDArray[np.float64]]:
        """The recorded part of every array (views)."""
        out = {"t": self.t[: self.size]}
        for f in self.FIELDS:
            out[f] = getattr(self, f)[: self.size]
        return out


_SAFETY_INDEX = {s: i for i, s in enumerate(SafetyState)}


class ControlLoop:
    """One session's (or one study run's) loop; see the module docstring.

    ``phi`` gives the band the safety layer checks (``None``: no band check).
    ``on_torque_off`` is called once when the protective stop turns torque off (the
    runtime deactivates the plant there).
    """

    def __init__(
        self,
        plant: Plant,
        controller: Controller,
        ref: RefSource,
        *,
        safety: Safety | None = None,
        phi: PhiFn | None = None,
        recorder: Recorder | None = None,
        clock: Clock | None = None,
        keep_lateness: bool = False,
    ) -> None:
        self.plant, self.controller, self.ref = plant, controller, ref
        self.safety, self.phi, self.recorder = safety, phi, recorder
        self.clock: Clock = clock or FastClock()
        self.dt = plant.dt
        self.stats = LoopStats()
        self._keep_lateness = keep_lateness
        self.t = 0.0  # loop time [s] since start
        self._t0 = self._next = 0.0
        self.last_state: JointState | None = None
        self.last_tau = np.zeros(plant.n)
        self.last_phi: Vec | None = None

    def start(self) -> JointState:
        """Configure and activate the plant; reset the controller from the first sample."""
        if self.plant.lifecycle is Lifecycle.UNCONFIGURED:
            self.plant.configure()
        s = self.plant.read()
        self.ref.reset(s)
        # one throw-away period before torque is enabled: first calls compile and
        # allocate (~7 ms), and a hardware target allows 10 ms from enable to torque
        self.controller.reset(s)
        self.controller.update(0.0, self.dt, s, self.ref.update(0.0, self.dt, s))
        if self.plant.lifecycle is not Lifecycle.ACTIVE:
            self.plant.activate()
        s = self.plant.read()
        self.controller.reset(s)
        self._t0 = self._next = self.clock.now()
        self.t = 0.0
        self.last_state = s
        return s

    def cycle(self) -> None:
        """One period: read → check → control → filter → write, then wait for the next."""
        t = self.t
        s = self.plant.read()
        ref = self.ref.update(t, self.dt, s)
        sf = self.safety
        phi = self.phi(t) if self.phi is not None else None
        self.last_phi = phi  # the band this period, for whoever records it
        if sf is not None:
            link_fault = getattr(self.plant, "fault", None)  # a hardware link's latched fault
            if link_fault is not None and sf.ok:
                code = (
                    FaultCode.ESTOP
                    if getattr(link_fault, "kind", "") == "estop"
                    else FaultCode.LINK
                )
                sf.trip(code, f"robot link: {link_fault}", t, hold=False)
            sf.check(t, s, ref.q, phi)
        cmd = self.controller.update(t, self.dt, s, ref)
        tau = cmd.tau
        if sf is not None:
            tau = sf.filter(t, s, tau)
        if sf is not None and sf.torque_off:
            if self.plant.lifecycle is Lifecycle.ACTIVE:
                self.plant.deactivate()
        else:
            try:
                self.plant.write(JointCommand(tau))
            except PlantError as exc:  # e.g. the link dropped between read and write
                if sf is None:
                    raise
                sf.trip(FaultCode.LINK, f"the plant refused the command: {exc}", t, hold=False)
        self.last_state, self.last_tau = s, tau
        if self.recorder is not None:
            diag = self.controller.diag
            self.recorder.record(
                t,
                s,
                ref,
                tau,
                diag.phi if phi is None else phi,
                diag.s,
                _SAFETY_INDEX[sf.state] if sf is not None else 0,
            )
        self._pace()

    def _pace(self) -> None:
        """Wait for the next period's start; after an overrun, skip the missed slots.

        The schedule keeps its phase: a cycle that ends after the next start misses
        the slots it overran (counted in ``missed``) instead of running a burst of
        back-to-back cycles to catch up (which would sample the plant faster than
        the period). The safety layer is told how many slots were missed.
        """
        st = self.stats
        st.cycles += 1
        self.t = st.cycles * self.dt
        self._next += self.dt
        now = self.clock.now()
        missed = 0
        if now > self._next:  # the work (or a pause of this process) overran
            missed = int((now - self._next) / self.dt) + 1
            self._next += missed * self.dt
            st.missed += missed
        if self.safety is not None:
            self.safety.deadline(missed, self.t)
        deadline = self._next
        woke = self.clock.wait_until(deadline)
        late = woke - deadline
        st.record(late)
        if self._keep_lateness:
            st.lateness.append(late)

    def run(
        self,
        duration: float,
        progress: Callable[[float], None] | None = None,
        every_s: float = 0.1,
        stop_on_torque_off: bool = True,
        stop_when_done: bool = False,
    ) -> LoopStats:
        """Run ``duration`` seconds (after :meth:`start`); ``progress(t)`` every ``every_s``.

        Ends early when the protective stop has turned torque off, or (if asked) when
        the reference says the exercise is done.
        """
        if self.last_state is None:
            self.start()
        every = max(1, round(every_s / self.dt))
        for k in range(round(duration / self.dt)):
            self.cycle()
            if progress is not None and (k + 1) % every == 0:
                progress(self.t)
            if stop_on_torque_off and self.safety is not None and self.safety.torque_off:
                break
            if stop_when_done and self.ref.done:
                break
        return self.stats
