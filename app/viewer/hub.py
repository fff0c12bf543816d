"""The viewer hub: the viewer process's viser servers (``app.viewer.process``), one per
watched session or previewed exercise, created lazily and torn down when idle.

Every view is a :class:`viser.ViserServer` bound to **127.0.0.1** on a free port (port
0, read back with ``get_port()``): it has no authentication, so only the dashboard's
relay (``app.server.routers.viewer``) talks to it. Its theme hides the share button (viser's
share button tunnels the scene to an outside server) and the logo.

- :class:`SessionView`: the live session's arm. Its own thread polls the runtime's
  decimated 100 Hz frames (``frames_since``, of :class:`app.viewer.frames.RuntimeFrames`,
  an observer of the runtime; columns
  ``app.runtime.telemetry.frame_columns(7)``: ``t, state, q1..7, q_ref1..7, phi1..7,
  tau1..7, s1..7``) about 30 times a second, paced by a sleep (a busy loop starves
  viser's sender thread), and poses :class:`app.viewer.scene.ArmScene`: the arm at the
  newest ``q``, the ghost at its ``q_ref``, the trail through the handle at every new
  frame, the limit markers against the patient's range of motion inside the device's
  limits. The robot is the patient-fitted ETS-MARSE (``plant.load_robot`` with the
  session's patient profile: the upper-arm and forearm lengths change the URDF). It
  only *reads* the copy the runtime pushed: the control process never waits for it.
  It ends when the session's control process ends.
- :class:`ExerciseView`: loops an exercise's preview reference (``t`` [s], ``q`` [rad]
  from ``GET /exercises/{id}``) on the default robot, with the handle's whole path as
  the trail.

A view nobody has watched for ``idle_s`` (no viser client connected) is stopped by the
hub's reaper thread (every ``reap_s``); so is a session view whose session ended.

**Caps** (``EXOREHAB_MAX_VIEWS``, ``EXOREHAB_MAX_VIEWS_PER_USER``): every view is a
thread, a port and ~30 scene updates a second (16 of them in the web process measurably
slowed the whole server: why they now run in the viewer process), so the hub holds at
most ``max_views``, and one user at most ``max_views_per_user`` of them. A view counts
for the users relayed to it now (:meth:`ViewerHub.session_view` /
:meth:`ViewerHub.exercise_view` … :meth:`ViewerHub.release`) or, once nobody is, for
the last one who was, until it is reaped. Joining a view that exists costs nothing and is never
refused. Making one more: first the user's own unwatched views are stopped (oldest
first: a therapist paging through previews never runs out), then, if the server is
full, anyone's unwatched ones; if that is not enough, :class:`ViewerBusy` says which
cap (the relay closes with 4429).
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
import viser

from plant import PatientProfile, Robot, load_robot

from ..runtime.telemetry import frame_columns
from .common import SessionSetup, ViewerBusy, ViewerError
from .scene import ArmScene

__all__ = [
    "ExerciseView",
    "SessionSetup",
    "SessionView",
    "View",
    "ViewerBusy",
    "ViewerError",
    "ViewerHub",
]

log = logging.getLogger("exorehab.viewer")

Vec = npt.NDArray[np.float64]
N = 7
_COLUMNS = frame_columns(N)
_Q = _COLUMNS.index("q1")
_Q_REF = _COLUMNS.index("q_ref1")
RATE_HZ = 30.0


def _limits(robot: Robot, lo_deg: Any, hi_deg: Any) -> tuple[Vec, Vec]:
    """The range of motion [rad] inside the device's limits (never looser)."""
    lo = robot.lower if lo_deg is None else np.maximum(robot.lower, np.radians(lo_deg))
    hi = robot.upper if hi_deg is None else np.minimum(robot.upper, np.radians(hi_deg))
    return np.asarray(lo, float), np.asarray(hi, float)


class View:
    """One viser server and the thread that draws into it (see the module docstring)."""

    kind = "view"

    def __init__(self, key: str, rate_hz: float = RATE_HZ, start_timeout: float = 30.0) -> None:
        if not (0.0 < rate_hz <= 120.0):
            raise ValueError(f"rate_hz must be in (0, 120], got {rate_hz}")
        self.key, self.period = key, 1.0 / rate_hz
        self.server: viser.ViserServer | None = None
        self.scene: ArmScene | None = None
        self.ended = False  # its subject is gone (a session view's session ended)
        self.updates = 0
        self.last_watched = time.monotonic()
        self.watchers: dict[Any, int] = {}  # user → open relays (the hub's lock guards it)
        self.charged: Any = None  # the last user relayed to it
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name=f"viewer-{key}", daemon=True)
        self._thread.start()
        if not self._ready.wait(start_timeout):
            self.stop()
            raise ViewerError(f"the 3D view {key} did not start within {start_timeout} s")
        if self._error is not None:
            self.stop()
            raise ViewerError(f"the 3D view {key} could not start: {self._error}")

    # -- to implement -------------------------------------------------------------------
    def _build(self, server: viser.ViserServer) -> ArmScene:
        raise NotImplementedError

    def _tick(self, scene: ArmScene) -> None:
        raise NotImplementedError

    # -- the thread ---------------------------------------------------------------------
    def _main(self) -> None:
        try:
            server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
            self.server = server
            server.gui.configure_theme(show_share_button=False, show_logo=False)
            # viser's control panel holds nothing for a therapist (its server field
            # would show the view token): minimized, replayed to every client
            server.gui.main_panel.minimize()
            self.scene = scene = self._build(server)
        except Exception as exc:  # reported to the creator by __init__
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        while not self._stop.is_set() and not self.ended:
            start = time.monotonic()
            try:
                self._tick(scene)
                self.updates += 1
            except Exception as exc:
                log.error("3D view %s failed: %s", self.key, type(exc).__name__)
                self.ended = True
                break
            # sleep, never spin: viser's sender thread needs the GIL between updates
            self._stop.wait(max(self.period - (time.monotonic() - start), 0.002))

    @property
    def port(self) -> int:
        if self.server is None:
            raise ViewerError(f"the 3D view {self.key} has no server")
        return int(self.server.get_port())

    def clients(self) -> int:
        return 0 if self.server is None else len(self.server.get_clients())

    def watched(self) -> None:
        """Note that someone is (about to be) watching: restarts the idle clock."""
        self.last_watched = time.monotonic()

    def idle_for(self, now: float) -> float:
        """Seconds since anyone watched [s] (0 while a client is connected)."""
        if self.clients() > 0:
            self.last_watched = now
        return now - self.last_watched

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout)
        if self.server is not None:
            with contextlib.suppress(Exception):
                self.server.stop()


class SessionView(View):
    """A live session's arm, ghost, trail and limit markers (see the module docstring)."""

    kind = "session"

    def __init__(
        self,
        session_id: int,
        frames_since: Callable[[int, int], tuple[int, list[list[float]]]],
        alive: Callable[[int], bool | None],
        setup: SessionSetup,
        rate_hz: float = RATE_HZ,
    ) -> None:
        """``frames_since(id, after) -> (last index, rows)``: the runtime's frames;
        ``alive(id)``: ``True``/``False`` while/after a control process exists, ``None``
        before one was ever seen (then the view waits, drawing ``setup.q0``)."""
        self.session_id, self.setup = session_id, setup
        self._frames_since, self._alive = frames_since, alive
        self._last = -1
        self._seen_process = False
        super().__init__(f"session-{session_id}", rate_hz)

    def _build(self, server: viser.ViserServer) -> ArmScene:
        profile = PatientProfile(**self.setup.patient) if self.setup.patient else None
        self.robot = robot = load_robot("ets-marse", profile)
        lo, hi = _limits(robot, self.setup.rom_lower_deg, self.setup.rom_upper_deg)
        scene = ArmScene(server, robot, lo, hi, ghost=True)
        q0 = np.zeros(N) if self.setup.q0 is None else np.asarray(self.setup.q0, float)
        if q0.shape != (N,) or not np.all(np.isfinite(q0)):
            q0 = np.zeros(N)
        q0 = robot.clip(q0)
        scene.update(q0, q0, handle_path=np.empty((0, 3)))
        return scene

    def _tick(self, scene: ArmScene) -> None:
        self._last, frames = self._frames_since(self.session_id, self._last)
        alive = self._alive(self.session_id)
        if alive is not None:
            self._seen_process = True
        rows = np.asarray(frames, dtype=float).reshape(-1, len(_COLUMNS)) if frames else None
        if rows is not None:
            q = rows[:, _Q : _Q + N]
            ok = np.all(np.isfinite(q), axis=1)
            if ok.any():
                q = q[ok]
                path = np.array([self.robot.fk(qi, "handle") for qi in q])
                scene.update(q[-1], rows[ok][-1, _Q_REF : _Q_REF + N], handle_path=path)
        if self._seen_process and alive is not True and not frames:
            self.ended = True  # the control process ended and every frame was drawn


class ExerciseView(View):
    """Loops an exercise's reference: ``t`` (m,) [s] increasing from 0, ``q`` (m, 7) [rad]."""

    kind = "exercise"

    def __init__(
        self, exercise_id: str, t: Any, q: Any, rate_hz: float = RATE_HZ, speed: float = 1.0
    ) -> None:
        ts, qs = np.asarray(t, dtype=float).reshape(-1), np.asarray(q, dtype=float)
        if ts.size < 2 or qs.shape != (ts.size, N):
            raise ViewerError(f"a preview needs t (m,) and q (m, {N}), got {ts.shape}/{qs.shape}")
        if not (np.all(np.isfinite(ts)) and np.all(np.isfinite(qs)) and np.all(np.diff(ts) > 0)):
            raise ViewerError("a preview needs finite q and strictly increasing finite t")
        if not (0.0 < speed <= 4.0 and math.isfinite(speed)):
            raise ViewerError(f"speed must be in (0, 4], got {speed}")
        self.exercise_id, self.t, self.q, self.speed = exercise_id, ts - ts[0], qs, speed
        self._t0 = time.monotonic()
        super().__init__(f"exercise-{exercise_id}", rate_hz)

    def sample(self, tau: float) -> Vec:
        """The reference (7,) [rad] at preview time ``tau`` [s], looped over its duration."""
        tau = tau % self.t[-1]
        return np.array([np.interp(tau, self.t, self.q[:, j]) for j in range(N)])

    def _build(self, server: viser.ViserServer) -> ArmScene:
        self.robot = robot = load_robot("ets-marse")
        scene = ArmScene(
            server, robot, robot.lower, robot.upper, ghost=False, trail_len=len(self.t)
        )
        path = np.array([robot.fk(qi, "handle") for qi in self.q])
        scene.update(self.q[0], handle_path=path)
        return scene

    def _tick(self, scene: ArmScene) -> None:
        tau = (time.monotonic() - self._t0) * self.speed
        scene.update(self.sample(tau), handle_path=np.empty((0, 3)))


class ViewerHub:
    """The server's views, by key; started and stopped by the app's lifespan.

    ``runtime``: the :class:`app.viewer.frames.RuntimeFrames` whose frames session
    views draw (``None``: no session views, previews only). ``idle_s`` [s]: a view with
    no client for this long is stopped; ``max_views`` bounds the servers (each is a
    thread and a port).
    """

    def __init__(
        self,
        runtime: Any | None,
        *,
        idle_s: float = 30.0,
        reap_s: float = 1.0,
        max_views: int = 16,
        max_views_per_user: int = 4,
        rate_hz: float = RATE_HZ,
    ) -> None:
        if idle_s <= 0 or reap_s <= 0 or max_views < 1 or max_views_per_user < 1:
            raise ValueError("idle_s and reap_s must be > 0, max_views and max_views_per_user ≥ 1")
        # any object with RuntimeManager's ``get`` and ``frames_since`` (else: previews only)
        ok = runtime is not None and hasattr(runtime, "frames_since") and hasattr(runtime, "get")
        self.runtime = runtime if ok else None
        self.idle_s, self.reap_s = idle_s, reap_s
        self.max_views, self.max_views_per_user, self.rate_hz = (
            max_views,
            max_views_per_user,
            rate_hz,
        )
        self.views: dict[str, View] = {}
        self._making: dict[object, Any] = {}  # ticket → user: views being made count already
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._reaper: threading.Thread | None = None

    def start(self) -> None:
        self._stop.clear()
        self._reaper = threading.Thread(target=self._reap_loop, name="viewer-reaper", daemon=True)
        self._reaper.start()

    def stop(self) -> None:
        self._stop.set()
        if self._reaper is not None:
            self._reaper.join(5.0)
        with self._lock:
            views = list(self.views.values())
            self.views.clear()
        for v in views:
            v.stop()

    def describe(self) -> dict[str, dict[str, Any]]:
        """The views, by key: ``kind``, ``port``, ``watchers`` (user → relays),
        ``charged`` (who it counts for once nobody watches) and ``ended``."""
        with self._lock:
            views = dict(self.views)
            return {
                k: {
                    "kind": v.kind,
                    "port": v.port,
                    "watchers": dict(v.watchers),
                    "charged": v.charged,
                    "ended": v.ended,
                }
                for k, v in views.items()
            }

    # -- views -------------------------------------------------------------------------
    def _alive(self, session_id: int) -> bool | None:
        proc = self.runtime.get(session_id) if self.runtime is not None else None
        return None if proc is None else bool(proc.alive)

    def held_by(self, user: Any) -> int:
        """How many views count for ``user`` (see the module docstring)."""
        with self._lock:
            return self._held_by(user)

    def _held_by(self, user: Any) -> int:
        views = sum(
            1
            for v in self.views.values()
            if user in v.watchers or (not v.watchers and v.charged == user)
        )
        return views + sum(1 for u in self._making.values() if u == user)

    def refusal(self, key: str, user: Any) -> str | None:
        """Why ``user`` could not open view ``key`` now (``None``: they could)."""
        with self._lock:
            view = self.views.get(key)
            if view is not None and not view.ended:
                return None
            return self._room(user, dry_run=True)[0]

    def _room(self, user: Any, dry_run: bool = False) -> tuple[str | None, list[View]]:
        """Under the lock: make room for one more view of ``user``; returns why not (or
        ``None``) and the views taken out to make room (to stop outside the lock)."""
        idle = sorted(
            (v for v in self.views.values() if not v.watchers),
            key=lambda v: v.last_watched,
        )
        dropped: list[View] = []
        mine = self._held_by(user)
        for v in (v for v in idle if v.charged == user):
            if mine < self.max_views_per_user:
                break
            dropped.append(v)
            mine -= 1
        if mine >= self.max_views_per_user:
            return (
                f"too many 3D views open for this user (at most {self.max_views_per_user}): "
                f"close one and try again",
                [],
            )
        total = len(self.views) + len(self._making) - len(dropped)
        for v in (v for v in idle if v not in dropped):
            if total < self.max_views:
                break
            dropped.append(v)
            total -= 1
        if total >= self.max_views:
            return (
                f"too many 3D views open on this server (at most {self.max_views}): "
                f"try again later",
                [],
            )
        if not dry_run:
            for v in dropped:
                self.views.pop(v.key, None)
        return None, dropped

    def _join(self, view: View, user: Any) -> View:
        """Under the lock: ``user`` is relayed to ``view`` (until :meth:`release`)."""
        view.watchers[user] = view.watchers.get(user, 0) + 1
        view.charged = user
        view.watched()
        return view

    def release(self, view: View, user: Any) -> None:
        """``user``'s relay to ``view`` ended (the view idles, then is reaped)."""
        with self._lock:
            left = view.watchers.get(user, 0) - 1
            if left > 0:
                view.watchers[user] = left
            else:
                view.watchers.pop(user, None)
            view.watched()

    def _get_or_make(self, key: str, make: Callable[[], View], user: Any = None) -> View:
        with self._lock:
            view = self.views.get(key)
            if view is not None and not view.ended:
                return self._join(view, user)
        if view is not None:
            self._drop(key, view)
        with self._lock:
            other = self.views.get(key)
            if other is not None and not other.ended:
                return self._join(other, user)
            why, dropped = self._room(user)
            if why is not None:
                raise ViewerBusy(why)
            ticket = object()
            self._making[ticket] = user
        for v in dropped:
            v.stop()
        try:
            made = make()  # outside the lock: starting a viser server takes a while
        finally:
            with self._lock:
                self._making.pop(ticket, None)
        with self._lock:
            other = self.views.get(key)
            if other is None or other.ended:
                self.views[key] = made
                return self._join(made, user)
            joined = self._join(other, user)
        made.stop()  # someone else made it meanwhile
        return joined

    def session_view(self, session_id: int, setup: SessionSetup, user: Any = None) -> View:
        """The view of session ``session_id`` (made on first use), relayed to ``user``
        until :meth:`release`; :class:`ViewerBusy` when a cap refuses it."""
        runtime = self.runtime
        if runtime is None:
            raise ViewerError("the control runtime is not configured on this server")
        return self._get_or_make(
            f"session-{session_id}",
            lambda: SessionView(session_id, runtime.frames_since, self._alive, setup, self.rate_hz),
            user,
        )

    def exercise_view(self, exercise_id: str, t: Any, q: Any, user: Any = None) -> View:
        """The preview of exercise ``exercise_id`` (made on first use), as
        :meth:`session_view`."""
        return self._get_or_make(
            f"exercise-{exercise_id}", lambda: ExerciseView(exercise_id, t, q, self.rate_hz), user
        )

    def _drop(self, key: str, view: View) -> None:
        with self._lock:
            if self.views.get(key) is view:
                del self.views[key]
        view.stop()

    def reap(self, now: float | None = None) -> list[str]:
        """Stop the views that ended or idled past ``idle_s``; returns their keys."""
        now = time.monotonic() if now is None else now
        with self._lock:
            items = list(self.views.items())
        gone = [k for k, v in items if v.ended or v.idle_for(now) >= self.idle_s]
        for k, v in items:
            if k in gone:
                self._drop(k, v)
        return gone

    def _reap_loop(self) -> None:
        while not self._stop.wait(self.reap_s):
            try:
                self.reap()
            except Exception as exc:  # keep reaping
                log.error("viewer reaper: %s", type(exc).__name__)
