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

__all__ = [
    "ControlLoop",
    "FastClock",
    "LogHistogram",
    "LoopStats",
    "RealtimeClock",
    "Recorder",
    "RefSource",
]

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


class LogHistogram:
    """Counts of non-negative durations [µs] in ~3 %-wide bins: O(1) ``add``, O(bins)
    percentile, 513 bins.

    Bins are exact (1 µs) below 64 µs, then 32 per octave (width ≤ 1/32 of the value,
    the HdrHistogram layout) up to 2**20 µs ≈ 1.05 s; the last bin holds everything
    longer. The percentile is the bin's middle (its value for the 1 µs bins): within
    1.6 % of the exact figure, never above the largest value seen. ``counts`` may be
    a caller's buffer (e.g. shared memory) of :attr:`BINS` int64.
    """

    SUB = 32  # bins per octave
    EXACT = 2 * SUB  # values below are counted in 1 µs bins
    OCTAVES = 14  # 64 µs · 2**14 = 2**20 µs
    BINS = EXACT + OCTAVES * SUB + 1

    def __init__(self, counts: npt.NDArray[np.int64] | None = None) -> None:
        self.counts = np.zeros(self.BINS, np.int64) if counts is None else counts
        self.max_us = 0.0

    @classmethod
    def index(cls, us: float) -> int:
        v = int(us)
        if v < cls.EXACT:
            return v if v > 0 else 0
        s = v.bit_length() - 6  # ≥ 1; v >> s is in [32, 64)
        return min(cls.SUB * s + (v >> s), cls.BINS - 1)

    @classmethod
    def value(cls, i: int) -> float:
        """The value a bin stands for [µs]: its middle (its lower edge for 1 µs bins)."""
        if i < cls.EXACT:
            return float(i)
        s = i // cls.SUB - 1
        lo = (i % cls.SUB + cls.SUB) << s
        return lo + ((1 << s) - 1) / 2.0

    def add(self, us: float) -> None:
        """One value [µs] (O(1), no allocation)."""
        if us > self.max_us:
            self.max_us = us
        self.counts[self.index(us)] += 1

    @property
    def total(self) -> int:
        return int(self.counts.sum())

    def percentile(self, p: float) -> float:
        """The ``p``-th percentile [µs] (0 if empty): O(:attr:`BINS`)."""
        return self.percentiles((p,))[0]

    def percentiles(self, ps: tuple[float, ...]) -> list[float]:
        """Several percentiles [µs] from one cumulative sum: O(:attr:`BINS`)."""
        c = np.cumsum(self.counts)
        total = int(c[-1])
        if total == 0:
            return [0.0] * len(ps)
        idx = np.searchsorted(c, np.asarray(ps) / 100.0 * total).tolist()
        top = self.BINS - 1
        return [round(min(self.value(min(int(i), top)), self.max_us), 1) for i in idx]


@dataclass
class LoopStats:
    """Loop health, kept by the loop in O(1) per period; summaries in O(bins).

    Per cycle (:meth:`record`, called by :meth:`ControlLoop._pace` at the end of the
    cycle's work):

    - **lateness**: how late the cycle ran against its *own* deadline (the period
      start it was due at): its wake-up lateness, or, if its work ended after the next
      period had begun (an overrun, or the process paused), the time its work ended
      minus that deadline. A 7.5 ms stall is one 7.5 ms late cycle (and 7 missed
      periods), not seven misses and zero lateness.
    - **own cost**: the loop thread's work in the period, from wake-up to the end of
      the work (everything but the wait: the law, the safety layer, the runtime's
      frame and status).
    - **missed** periods (slots skipped after an overrun), and over the last whole
      second (a tumbling 1 s window on the loop's clock, O(1)): ``rate_hz`` (cycles
      run per second) and ``missed_per_s``.

    Why a coarse histogram in the loop's own process (and not a shared-memory one
    swept by the supervisor): the status the control process sends (~30 a second)
    carries every figure, so the API, ``/metrics``, the database and the bench read
    the same record without a second channel; 513 log bins make a percentile a
    ~5 µs cumsum (the former 50,001 1 µs bins cost 0.7–1.4 ms per status), at a
    resolution (≤ 3.1 % bins, the middle reported) finer than a VM's jitter.
    ``counts`` of both histograms are plain int64 arrays: they can live in shared
    memory unchanged if a reader elsewhere ever needs them.
    """

    cycles: int = 0
    missed: int = 0  # periods skipped because a cycle's work ended after the next start
    lateness: list[float] = field(default_factory=list)  # every lateness [s], if asked
    late_hist: LogHistogram = field(default_factory=LogHistogram)  # [µs]
    cost_hist: LogHistogram = field(default_factory=LogHistogram)  # [µs]
    window_s: float = 1.0
    rate_hz: float = 0.0  # over the last whole window
    missed_per_s: int = 0  # over the last whole window
    _win_t0: float = 0.0
    _win_cycles: int = 0
    _win_missed: int = 0
    _last_t: float = 0.0

    @property
    def lateness_max_s(self) -> float:
        return self.late_hist.max_us * 1e-6

    def start(self, now: float) -> None:
        """The loop starts at ``now`` [s, loop clock]: the first rate window opens."""
        self._win_t0 = self._last_t = now
        self._win_cycles, self._win_missed = self.cycles, self.missed

    def record(self, late: float, cost: float, now: float) -> None:
        """One cycle: its lateness [s], its own cost [s], the time its work ended [s].

        O(1), no allocation. ``cycles`` and ``missed`` are counted by the caller.
        """
        self.late_hist.add(late * 1e6)
        self.cost_hist.add(cost * 1e6)
        self._last_t = now
        span = now - self._win_t0
        if span >= self.window_s:
            self.rate_hz = (self.cycles - self._win_cycles) / span
            self.missed_per_s = self.missed - self._win_missed
            self._win_t0, self._win_cycles, self._win_missed = now, self.cycles, self.missed

    def percentile_us(self, p: float) -> float:
        """The ``p``-th percentile of the whole run's lateness [µs]."""
        return self.late_hist.percentile(p)

    def health(self, dt: float, now: float | None = None) -> dict[str, float]:
        """The loop's figures over the whole run, and over the last second.

        ``now`` (the loop's clock): if the loop has not cycled for two windows (a
        braked session: the loop is not running), ``rate_hz`` and ``missed_per_s`` are
        0 rather than the last running second's. O(bins): no per-period work.
        """
        rate, missed_s = self.rate_hz, self.missed_per_s
        if now is not None and now - self._last_t > 2 * self.window_s:
            rate, missed_s = 0.0, 0
        lh, ch = self.late_hist, self.cost_hist
        late50, late99 = lh.percentiles((50, 99))
        cost50, cost99 = ch.percentiles((50, 99))
        return {
            "cycles": self.cycles,
            "missed_deadlines": self.missed,
            "missed_per_s": missed_s,
            "rate_hz": round(rate, 1),
            "lateness_p50_us": late50,
            "lateness_p99_us": late99,
            "lateness_max_us": round(lh.max_us, 1),
            "own_cost_p50_us": cost50,
            "own_cost_p99_us": cost99,
            "own_cost_max_us": round(ch.max_us, 1),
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
        self._t0 = self._next = self._woke = 0.0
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
        self._t0 = self._next = self._woke = self.clock.now()
        self.stats.start(self._t0)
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
        """Account for this cycle, then wait for the next period's start.

        This cycle was due at ``deadline`` and woke at ``_woke``; its work ends now.
        Its lateness is against its own deadline: the wake-up's lateness, or, if the
        work ended after the next period had begun, ``now − deadline`` (the whole
        overrun). Its own cost is ``now − _woke``.

        The schedule keeps its phase: a cycle that ends after the next start misses
        the slots it overran (counted in ``missed``, told to the safety layer) instead
        of running a burst of back-to-back cycles to catch up (which would sample the
        plant faster than the period).
        """
        st = self.stats
        st.cycles += 1
        self.t = st.cycles * self.dt
        deadline = self._next
        now = self.clock.now()
        self._next += self.dt
        missed = 0
        if now > self._next:  # the work (or a pause of this process) overran
            missed = int((now - self._next) / self.dt) + 1
            self._next += missed * self.dt
            st.missed += missed
            late = now - deadline
        else:
            late = self._woke - deadline
        st.record(late, now - self._woke, now)
        if self._keep_lateness:
            st.lateness.append(late)
        if self.safety is not None:
            self.safety.deadline(missed, self.t)
        self._woke = self.clock.wait_until(self._next)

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
