"""Repetitions and progress from what the arm did: measured joint positions, not the clock.

An exercise's one cycle (one repetition) is a path through **turning points**: the
poses where its reference comes to rest or turns back (:func:`turning_points`). A
repetition counts when the *measured* arm has reached each turning point of the cycle,
in order, within a tolerance; a plan item's first repetition also needs the item's
start pose first (where the exercise begins). :class:`RepetitionCounter` follows the
plan this way, one period at a time (O(n), no allocation)::

    counter = RepetitionCounter([ItemPath.of(cycle, repetitions), ...])
    counter.update(q)            # every period, q (n,) [rad] measured
    counter.progress             # share of the plan's movement covered, in [0, 1]
    counter.done                 # repetitions counted per item
    counter.finished             # every planned repetition counted

**Turning points** of a cycle sampled every 10 ms: the samples where the reference's
speed ``max_j |q̇_j|`` is at most :data:`STOP_FRACTION` of the cycle's peak (the middle
sample of each such run), the run at ``t = 0`` left out (that is the start), the
cycle's end always the last one. Every exercise of the library is made of
rest-to-rest strokes, so its turning points are its strokes' ends (elbow flexion:
100°, then 10°). A cycle that never comes to rest inside (a spline through waypoints)
gets its farthest pose from the start before its end. Only the joints the cycle moves
(range over the cycle > :data:`MOVING_RAD`) are compared: a joint the exercise does not
use may drift without hiding a repetition.

**Reached**: every moving joint within ``tol_k = min(tolerance, ¼ of the stroke)`` of
turning point ``k`` (∞-norm), with ``tolerance`` :data:`TURN_TOLERANCE_RAD` (5°) by
default and the stroke ``‖p_k − p_{k−1}‖∞`` the move from the previous turning point
(from the start, for the first). A quarter of the stroke: a small movement is not
counted by standing still.

**Progress** = ``(strokes reached + f) / strokes planned``, with ``f`` the best share of
the current stroke covered so far, ``max(0, (d₀ − ‖q − p_k‖∞) / stroke)`` on the moving
joints, ``d₀`` the distance when ``p_k`` became the target (no credit for where the arm
happened to be; 0 until the item's start pose is reached). It never goes back, is 1 exactly
when every repetition is counted, and a patient who moves half the range reaches
``½ / strokes``: a half-done movement is not a done one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .base import ControlError
from .trajectories import Trajectory

__all__ = [
    "MOVING_RAD",
    "STOP_FRACTION",
    "TURN_TOLERANCE_RAD",
    "ItemPath",
    "RepetitionCounter",
    "turning_points",
]

Vec = npt.NDArray[np.float64]
Mat = npt.NDArray[np.float64]

TURN_TOLERANCE_RAD = math.radians(5.0)
"""A turning point is reached within 5° on every joint the exercise moves [E]: above the
tracking error of the sessions' controllers (a few tenths of a degree), well under any
exercise's stroke (the library's smallest is 40°)."""
STOP_FRACTION = 0.02
"""The reference is at a turning point where its speed is at most 2 % of its peak."""
MOVING_RAD = math.radians(1.0)
"""A joint is one the exercise moves if its range over the cycle exceeds 1°."""
SAMPLE_S = 0.01  # [s] the cycle's sampling for its turning points


def turning_points(cycle: Trajectory, dt: float = SAMPLE_S) -> tuple[Mat, npt.NDArray[np.bool_]]:
    """``(points (k, n) [rad], moving (n,) bool)`` of one cycle (see the module docstring)."""
    grid = cycle.grid(dt)
    q, qd, _ = cycle.evaluate(grid)
    speed = np.max(np.abs(qd), axis=1)
    span = q.max(axis=0) - q.min(axis=0)
    moving = span > MOVING_RAD
    if not moving.any():
        moving = np.ones(cycle.n, dtype=bool)
    peak = float(speed.max())
    points: list[Vec] = []
    if peak > 0.0:
        still = speed <= STOP_FRACTION * peak
        k = 0
        m = still.size
        while k < m:
            if not still[k]:
                k += 1
                continue
            end = k
            while end + 1 < m and still[end + 1]:
                end += 1
            if k > 0 and end < m - 1:  # neither the start's rest nor the end's
                points.append(q[(k + end) // 2])
            k = end + 1
    if not points:  # no rest inside: the farthest pose from the start stands in
        far = np.max(np.abs(q - q[0])[:, moving], axis=1)
        i = int(np.argmax(far[:-1])) if far.size > 1 else 0
        if far[i] > MOVING_RAD and i > 0:
            points.append(q[i])
    points.append(q[-1])
    return np.array(points), moving


@dataclass(frozen=True)
class ItemPath:
    """One plan item as the counter sees it: ``start`` (n,) [rad], the cycle's turning
    points ``points`` (k, n) [rad], the ``moving`` joints (n,) and ``repetitions``."""

    start: Vec
    points: Mat
    moving: npt.NDArray[np.bool_]
    repetitions: int

    @classmethod
    def of(cls, cycle: Trajectory, repetitions: int) -> ItemPath:
        points, moving = turning_points(cycle)
        return cls(cycle.start, points, moving, int(repetitions))

    def poses(self) -> Mat:
        """Every pose a patient doing the item passes, in order: the start, then the
        turning points of each repetition ``(1 + k·repetitions, n)`` [rad]."""
        return np.vstack([self.start[None, :], *([self.points] * self.repetitions)])


class RepetitionCounter:
    """Counts a plan's repetitions from the measured arm (see the module docstring).

    ``items``: the plan, in order; ``tolerance`` [rad]. :meth:`update` is O(n) and
    allocates nothing (scratch arrays made once).
    """

    def __init__(self, items: Sequence[ItemPath], tolerance: float = TURN_TOLERANCE_RAD) -> None:
        if not items:
            raise ControlError("a plan needs at least one item")
        if not (math.isfinite(tolerance) and tolerance > 0):
            raise ControlError(f"tolerance must be a positive number of radians, not {tolerance!r}")
        self.items = tuple(items)
        self.n = self.items[0].start.size
        self.tolerance = float(tolerance)
        self._masks = [it.moving.astype(float) for it in self.items]
        # per item: the stroke lengths (from the start, then from each point) and tols
        self._strokes: list[Vec] = []
        for it in self.items:
            prev = np.vstack([it.points[-1:], it.points[:-1]])  # a repetition after the first
            prev[0] = it.start if len(it.points) == 1 else it.points[-1]
            strokes = np.max(np.abs(it.points - prev)[:, it.moving], axis=1)
            self._strokes.append(np.maximum(strokes, 1e-6))
        self._first = [
            max(float(np.max(np.abs(it.points[0] - it.start)[it.moving])), 1e-6)
            for it in self.items
        ]
        self.planned = [it.repetitions for it in self.items]
        self.strokes_planned = sum(len(it.points) * it.repetitions for it in self.items)
        self._d = np.zeros(self.n)
        self.reset()

    def reset(self) -> None:
        """Back to the plan's beginning: nothing counted."""
        self.item = 0  # the item under way (len(items) when finished)
        self.point = -1  # its turning point aimed at; -1: its start pose first
        self.done = [0] * len(self.items)
        self.strokes_reached = 0
        self.best = 0.0  # the best share of the current stroke covered
        self._d0: float | None = None  # the distance to the target when it became one

    @property
    def finished(self) -> bool:
        return self.item >= len(self.items)

    @property
    def total(self) -> int:
        """Repetitions counted over the whole plan."""
        return sum(self.done)

    @property
    def progress(self) -> float:
        """The share of the plan's movement covered, in [0, 1]."""
        if self.finished:
            return 1.0
        return min(1.0, (self.strokes_reached + self.best) / self.strokes_planned)

    def _stroke(self) -> float:
        """The current stroke's length [rad] (from the start pose, for an item's first)."""
        if self.point == 0 and self.done[self.item] == 0:
            return self._first[self.item]
        return float(self._strokes[self.item][self.point])

    def update(self, q: Vec) -> None:
        """One measured pose ``q`` (n,) [rad]; non-finite poses are ignored."""
        if self.finished:
            return
        it = self.items[self.item]
        target = it.start if self.point < 0 else it.points[self.point]
        d = self._d
        np.subtract(q, target, out=d)
        np.abs(d, out=d)
        d *= self._masks[self.item]
        dist = float(d.max())
        if not math.isfinite(dist):
            return
        if self.point < 0:
            if dist <= self.tolerance:
                self.point, self.best, self._d0 = 0, 0.0, None
            return
        stroke = self._stroke()
        if self._d0 is None:
            self._d0 = min(dist, stroke)  # where the stroke began: no credit for slack
        share = (self._d0 - dist) / stroke
        if share > self.best:
            self.best = min(share, 1.0)
        if dist <= min(self.tolerance, 0.25 * stroke):
            self.strokes_reached += 1
            self.best, self._d0 = 0.0, None
            self.point += 1
            if self.point == len(it.points):
                self.done[self.item] += 1
                self.point = 0
                if self.done[self.item] >= it.repetitions:
                    self.item += 1
                    self.point = -1
