"""The mathematics of teach and replay's smoothing (``control.smoothing``): the smoothing
spline keeps within its RMS tolerance, starts and ends at rest, *is* the clamped spline
through its waypoints, reproduces a smooth demonstration; the exact peaks are the
spline's; and the fit into limits respects position, speed and acceleration limits
(property tests)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.smoothing import extremes, fit_into_limits, smooth
from control.trajectories import CubicSpline, TrajectoryError

RATE_HZ = 100.0  # the telemetry's
REPRODUCE = 3.0
"""A smooth demonstration plus noise, smoothed within an RMS tolerance ``tol``, stays
within ``REPRODUCE × tol`` of the clean demonstration at every recorded time. Measured
on a grid of these demonstrations (10–90°, 1–5 s moves): up to 2.55 × with no noise
(the whole RMS budget goes where the curvature is, so the peak deviation is a few times
the RMS), 1.2–1.9 × with 0.1–0.5° of noise (the budget goes to the noise)."""


def _min_jerk(t, t0, t1, a, b):
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    return a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def _demonstration(amp_deg: float, move_s: float, hold_s: float = 0.5) -> tuple:
    """Elbow out and back by min-jerk moves, shoulder flexion half as far, others still."""
    total = 2 * move_s + 3 * hold_s
    t = np.arange(0.0, total + 1e-9, 1.0 / RATE_HZ)
    q = np.zeros((t.size, 7))
    out_end = hold_s + move_s
    elbow = _min_jerk(t, hold_s, out_end, 20.0, 20.0 + amp_deg)
    elbow -= _min_jerk(t, out_end + hold_s, out_end + hold_s + move_s, 0.0, amp_deg)
    q[:, 3] = np.radians(elbow)
    q[:, 1] = np.radians(_min_jerk(t, hold_s, out_end, 10.0, 10.0 + amp_deg / 2))
    q[:, 6] = np.radians(5.0)
    return t, q


@settings(max_examples=25, deadline=None)
@given(
    amp=st.floats(10.0, 90.0),
    move_s=st.floats(1.0, 5.0),
    noise_deg=st.floats(0.0, 0.5),
    seed=st.integers(0, 2**16),
)
def test_a_smooth_demonstration_is_reproduced_within_the_tolerance(amp, move_s, noise_deg, seed):
    t, clean = _demonstration(amp, move_s)
    rng = np.random.default_rng(seed)
    y = clean + rng.normal(0.0, math.radians(noise_deg), clean.shape) if noise_deg else clean
    tol = math.radians(noise_deg + 0.1)
    s = smooth(t, y, tol)
    assert np.all(s.rms <= tol * (1 + 1e-9))
    spline = CubicSpline(s.t, s.q, bc="clamped")
    q, qd, _ = spline.evaluate(t - t[0])
    # the saved spline is the smoothing spline: its residual is the one reported
    rms = np.sqrt(np.mean((q - y) ** 2, axis=0))
    np.testing.assert_allclose(rms, s.rms, rtol=1e-6, atol=1e-12)
    assert np.abs(q - clean).max() <= REPRODUCE * tol
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-12)  # at rest at both ends


def test_more_smoothing_means_less_acceleration_and_a_larger_deviation() -> None:
    t, clean = _demonstration(60.0, 1.5)
    y = clean + np.random.default_rng(3).normal(0.0, math.radians(0.3), clean.shape)
    peaks, devs = [], []
    for tol_deg in (0.3, 1.0, 3.0):
        s = smooth(t, y, math.radians(tol_deg))
        peaks.append(extremes(CubicSpline(s.t, s.q)).acceleration[3])
        devs.append(s.rms[3])
    assert peaks[0] > peaks[1] > peaks[2]
    assert devs[0] < devs[1] < devs[2]


def test_a_joint_held_still_becomes_a_constant() -> None:
    t, y = _demonstration(40.0, 2.0)
    y = y + np.random.default_rng(5).normal(0.0, math.radians(0.2), y.shape)
    s = smooth(t, y, math.radians(0.5))
    assert np.ptp(s.q[:, 0]) < math.radians(0.05)  # J1 was noise around 0 only


def test_bad_recordings_are_refused() -> None:
    t = np.array([0.0, 0.01])
    with pytest.raises(TrajectoryError, match="at least 2 samples"):
        smooth(t[:1], np.zeros((1, 7)), 0.01)
    with pytest.raises(TrajectoryError, match="increase strictly"):
        smooth(np.array([0.0, 0.0]), np.zeros((2, 7)), 0.01)
    with pytest.raises(TrajectoryError, match="tolerance"):
        smooth(t, np.zeros((2, 7)), -1.0)


@settings(max_examples=40, deadline=None)
@given(
    knots=st.integers(2, 12),
    seed=st.integers(0, 2**16),
    bc=st.sampled_from(["clamped", "natural"]),
)
def test_the_exact_peaks_bound_a_dense_sampling_and_are_reached(knots, seed, bc):
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.2, 2.0, knots - 1)])
    q = rng.uniform(-1.5, 1.5, (knots, 3))
    s = CubicSpline(t, q, bc=bc)
    e = extremes(s)
    qs, qds, qdds = s.evaluate(s.grid(1e-4))
    slack = 1e-9
    assert np.all(qs.min(axis=0) >= e.lower - slack) and np.all(qs.max(axis=0) <= e.upper + slack)
    assert np.all(np.abs(qds).max(axis=0) <= e.speed + slack)
    assert np.all(np.abs(qdds).max(axis=0) <= e.acceleration + slack)
    # and they are the peaks (a dense sampling comes within its step of them)
    np.testing.assert_allclose(np.abs(qds).max(axis=0), e.speed, rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(qs.max(axis=0), e.upper, rtol=1e-4, atol=1e-6)
    at_knots = s.evaluate(s.knots)[2]  # q̈ is linear between knots: its peak is at one
    np.testing.assert_allclose(np.abs(at_knots).max(axis=0), e.acceleration, rtol=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    knots=st.integers(3, 30),
    seed=st.integers(0, 2**16),
    speed=st.floats(0.2, 2.0),
    accel=st.floats(0.5, 10.0),
    room=st.floats(0.05, 1.0),
)
def test_the_fitted_path_respects_position_speed_and_acceleration_limits(
    knots, seed, speed, accel, room
):
    """Any recording-like path (random waypoints 0.1 s apart, at rest at both ends),
    fitted into random limits: inside the range less the margin, and within the speed
    and acceleration limits everywhere — checked on a dense sampling, not only by the
    exact peaks the fit uses."""
    rng = np.random.default_rng(seed)
    n = 4
    t = np.arange(knots) * 0.1
    q = np.cumsum(rng.normal(0.0, 0.2, (knots, n)), axis=0)
    lower = rng.uniform(-1.0, 0.0, n)
    upper = lower + room + rng.uniform(0.0, 1.0, n)
    margin = math.radians(1.0)
    velocity = np.full(n, speed)
    acceleration = np.full(n, accel)
    fit = fit_into_limits(t, q, "clamped", lower, upper, velocity, acceleration, margin)
    s = CubicSpline(fit.t, fit.q, bc="clamped")
    qs, qds, qdds = s.evaluate(s.grid(1e-3))
    eps = 1e-9
    assert np.all(qs >= lower + margin - eps) and np.all(qs <= upper - margin + eps)
    assert np.all(np.abs(qds) <= velocity * (1 + 1e-9))
    assert np.all(np.abs(qdds) <= acceleration * (1 + 1e-9))
    assert fit.time_scale >= 1.0 and np.all((fit.scale > 0) & (fit.scale <= 1))
    # the shape is kept: each joint an affine image of the original, at every waypoint
    inside = (fit.a >= lower + margin) & (fit.b <= upper - margin)  # left as they were
    centre_old = 0.5 * (fit.a + fit.b)
    centre_new = 0.5 * (fit.lo + fit.hi)
    np.testing.assert_allclose(
        fit.q, centre_new + fit.scale * (q - centre_old), rtol=1e-12, atol=1e-12
    )
    np.testing.assert_allclose(fit.q[:, inside], q[:, inside], atol=1e-12)


def test_no_room_is_refused() -> None:
    lo, hi = np.zeros(2), np.array([1.0, math.radians(1.5)])
    with pytest.raises(TrajectoryError, match="J2"):
        fit_into_limits(
            np.array([0.0, 1.0]),
            np.zeros((2, 2)),
            "clamped",
            lo,
            hi,
            np.ones(2),
            np.ones(2),
            math.radians(1.0),
        )
