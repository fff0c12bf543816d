"""``control.references.RateRamp``: the smooth change of a trajectory's playing rate that
pauses and resumes a reference (``app.runtime.worker``, ``AssistiveMode.halted``)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from control.references import RateRamp
from control.trajectories import Quintic

rates = st.floats(0.0, 2.0)


@given(r0=rates, r1=rates, duration=st.floats(0.05, 2.0), tau0=st.floats(-5.0, 5.0))
def test_tau_integrates_the_rate_and_the_rate_its_slope(r0, r1, duration, tau0) -> None:
    ramp = RateRamp(1.0, tau0, r0, r1, duration)
    h = 1e-6 * duration
    for x in np.linspace(0.05, 0.95, 7):
        t = 1.0 + x * duration
        (ta, ra, _, _), (tb, rb, _, _) = ramp.at(t - h), ramp.at(t + h)
        _, rate, rate_dot, over = ramp.at(t)
        assert not over
        assert abs((tb - ta) / (2 * h) - rate) < 1e-6
        assert abs((rb - ra) / (2 * h) - rate_dot) < 1e-5 * max(1.0, abs(r1 - r0) / duration)


@given(r0=rates, r1=rates, duration=st.floats(0.05, 2.0))
def test_it_starts_and_ends_at_its_rates_without_a_step(r0, r1, duration) -> None:
    ramp = RateRamp(0.0, 0.0, r0, r1, duration)
    tau, rate, rate_dot, over = ramp.at(0.0)
    assert (tau, rate, rate_dot, over) == (0.0, r0, 0.0, False)
    tau, rate, rate_dot, over = ramp.at(duration)
    assert over and rate == r1 and rate_dot == 0.0
    # ∫₀¹ S = 1/2: the ramp covers the mean of its rates
    assert abs(tau - duration * (r0 + r1) / 2) < 1e-12
    assert ramp.at(duration + 3.0)[:3] == ramp.at(duration)[:3]  # then its end values


def test_a_sample_played_at_the_rate_is_the_chain_rule() -> None:
    """q̇ = r θ'(τ), q̈ = r² θ''(τ) + ṙ θ'(τ): checked against finite differences of the
    played position θ(τ(t)) along a pause ramp."""
    traj = Quintic(np.zeros(2), np.array([1.0, -0.5]), 2.0)
    ramp = RateRamp(0.0, 0.6, 1.0, 0.0, 0.25)

    def played(t: float) -> np.ndarray:
        return np.asarray(traj.sample(ramp.at(t)[0]).q, float)

    t, h = 0.1, 1e-5
    tau, rate, rate_dot, _ = ramp.at(t)
    got = RateRamp.sample(traj.sample(tau), rate, rate_dot)
    np.testing.assert_allclose(got.q, played(t), atol=1e-12)
    np.testing.assert_allclose(got.qd, (played(t + h) - played(t - h)) / (2 * h), atol=1e-8)
    qdd = (played(t + h) - 2 * played(t) + played(t - h)) / h**2
    np.testing.assert_allclose(got.qdd, qdd, atol=1e-3)
