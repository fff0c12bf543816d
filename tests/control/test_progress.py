"""Repetitions and progress from the measured arm (``control.progress``): turning points
of the library's exercises, and the counter on measured paths made from the reference
(exact, noisy, half-done, still)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.progress import TURN_TOLERANCE_RAD, ItemPath, RepetitionCounter, turning_points
from control.trajectories import make_exercise
from plant import load_robot

ROBOT = load_robot("ets-marse")
J4 = 3


def _cycle(name: str):
    return make_exercise(name, ROBOT)


def _measured(cycle, repetitions: int, scale: float = 1.0, dt: float = 0.005) -> np.ndarray:
    """The arm doing ``repetitions`` cycles, ``scale`` of each movement about the start."""
    q = cycle.evaluate(cycle.grid(dt))[0]
    q = cycle.start + scale * (q - cycle.start)
    return np.vstack([q] * repetitions)


def test_the_turning_points_are_the_strokes_ends() -> None:
    points, moving = turning_points(_cycle("elbow-flexion"))
    assert np.degrees(points[:, J4]) == pytest.approx([100.0, 10.0], abs=1e-6)
    assert moving.tolist() == [j == J4 for j in range(7)]  # only the elbow is compared
    points, _ = turning_points(_cycle("shoulder-rotation"))
    assert np.degrees(points[:, 2]) == pytest.approx([40.0, -40.0, 0.0], abs=0.01)
    points, moving = turning_points(_cycle("diagonal-reaching"))
    assert len(points) == 2 and moving[[0, 1, 3]].all() and not moving[[2, 4, 5, 6]].any()


@pytest.mark.parametrize("name", ["elbow-flexion", "shoulder-rotation", "cartesian-square"])
def test_an_arm_that_does_the_exercise_counts_every_repetition(name: str) -> None:
    cycle = _cycle(name)
    counter = RepetitionCounter([ItemPath.of(cycle, 3)])
    progress = []
    for q in _measured(cycle, 3):
        counter.update(q)
        progress.append(counter.progress)
    assert counter.done == [3] and counter.finished and counter.progress == 1.0
    assert np.all(np.diff(progress) >= 0.0)  # it never goes back


def test_an_arm_that_does_not_move_counts_nothing() -> None:
    cycle = _cycle("elbow-flexion")
    counter = RepetitionCounter([ItemPath.of(cycle, 2)])
    for _ in range(5000):
        counter.update(cycle.start)  # at the start all along: ready, nothing done
    assert counter.done == [0] and counter.progress == 0.0 and not counter.finished


def test_half_the_movement_is_no_repetition_and_says_how_far() -> None:
    cycle = _cycle("elbow-flexion")
    counter = RepetitionCounter([ItemPath.of(cycle, 2)])
    for q in _measured(cycle, 2, scale=0.5):
        counter.update(q)
    # 4 strokes planned (up, down, twice); half of the first one covered, no more
    assert counter.done == [0]
    assert counter.progress == pytest.approx(0.5 / 4, abs=0.01)


def test_the_start_pose_comes_first() -> None:
    """A repetition begun from mid-range does not count until the exercise's start."""
    cycle = _cycle("elbow-flexion")
    counter = RepetitionCounter([ItemPath.of(cycle, 1)])
    mid = cycle.start.copy()
    mid[J4] = math.radians(60)
    top = cycle.start.copy()
    top[J4] = math.radians(100)
    for q in (mid, top, cycle.start):  # 60° → 100° → 10°: the start only at the end
        counter.update(q)
    assert counter.done == [0] and counter.point == 0


def test_a_plan_of_two_items_is_followed_in_order() -> None:
    a, b = _cycle("elbow-flexion"), _cycle("shoulder-flexion")
    counter = RepetitionCounter([ItemPath.of(a, 1), ItemPath.of(b, 2)])
    for q in _measured(b, 2):  # the second item first: nothing of the first one done
        counter.update(q)
    assert counter.done == [0, 0]
    for q in np.vstack([_measured(a, 1), _measured(b, 2)]):
        counter.update(q)
    assert counter.done == [1, 2] and counter.finished


@settings(max_examples=40, deadline=None)
@given(
    reps=st.integers(1, 4),
    noise_deg=st.floats(0.0, 0.45 * math.degrees(TURN_TOLERANCE_RAD)),
    seed=st.integers(0, 2**16),
)
def test_tracking_error_inside_the_tolerance_changes_no_count(reps, noise_deg, seed) -> None:
    """Property: a measured arm within half the tolerance of the reference on every
    joint, every sample, counts exactly the planned repetitions; progress is monotone
    and in [0, 1]."""
    cycle = _cycle("elbow-flexion")
    counter = RepetitionCounter([ItemPath.of(cycle, reps)])
    rng = np.random.default_rng(seed)
    q = _measured(cycle, reps, dt=0.02)
    q = q + rng.uniform(-1, 1, q.shape) * math.radians(noise_deg)
    last = 0.0
    for row in q:
        counter.update(row)
        assert last <= counter.progress <= 1.0
        last = counter.progress
    assert counter.done == [reps]


def test_non_finite_samples_are_ignored() -> None:
    cycle = _cycle("elbow-flexion")
    counter = RepetitionCounter([ItemPath.of(cycle, 1)])
    counter.update(np.full(7, np.nan))
    assert counter.point == -1 and counter.progress == 0.0
