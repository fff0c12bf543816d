"""§9 metrics: the batch and streaming forms agree, and known signals give their
analytic values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from control.metrics import MetricsAccumulator, MetricsError, TrackingMetrics, compute_metrics


def _stream(
    t: np.ndarray,
    e: np.ndarray,
    tau: np.ndarray | None = None,
    phi: np.ndarray | float | None = None,
    x: np.ndarray | None = None,
    x_d: np.ndarray | None = None,
    default_phi: float | None = None,
) -> TrackingMetrics:
    acc = MetricsAccumulator(e.shape[1], phi=default_phi)
    for k in range(t.size):
        p = None if phi is None else (phi if np.ndim(phi) == 0 else phi[k])  # type: ignore[index]
        acc.add(
            float(t[k]),
            e[k],
            None if tau is None else tau[k],
            p,
            None if x is None else x[k],
            None if x_d is None else x_d[k],
        )
    return acc.result()


def _assert_same(a: TrackingMetrics, b: TrackingMetrics) -> None:
    for key, va in a.__dict__.items():
        vb = b.__dict__[key]
        if va is None or vb is None:
            assert va is None and vb is None, key
        elif isinstance(va, np.ndarray) and va.dtype.kind == "i":
            np.testing.assert_array_equal(va, vb, err_msg=key)
        else:
            np.testing.assert_allclose(va, vb, rtol=1e-10, atol=1e-14, err_msg=key)


@settings(max_examples=30, deadline=None)
@given(st.integers(2, 400), st.integers(1, 7), st.integers(0, 2**31 - 1))
def test_streaming_equals_batch(m: int, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.0, 2e-3, m)) + rng.uniform(0, 5)  # uneven, may repeat
    e = rng.normal(0.0, 0.05, (m, n))
    tau = rng.normal(0.0, 10.0, (m, n))
    phi = rng.uniform(0.02, 0.08, (m, n))
    x, x_d = rng.normal(0, 0.3, (m, 3)), rng.normal(0, 0.3, (m, 3))
    _assert_same(compute_metrics(t, e, tau, phi, x, x_d), _stream(t, e, tau, phi, x, x_d))
    # a per-joint band given once, and no torque / handle
    band = rng.uniform(0.02, 0.08, n)
    batch = compute_metrics(t, e, phi=band)
    stream = _stream(t, e, default_phi=band)  # type: ignore[arg-type]
    _assert_same(batch, stream)
    assert batch.tau_rms is None and batch.handle_error_max is None
    # no band at all: band fields absent, not zero
    assert compute_metrics(t, e).band_violations is None
    assert _stream(t, e).time_outside_band is None


def test_integrals_of_a_known_signal() -> None:
    """e = sin 2πt on [0, 1]: IAE = 2/π, ITAE = 1/π, ISE = 1/2."""
    dt = 1e-3
    t = np.linspace(0.0, 1.0, 1001)
    e = np.sin(2 * np.pi * t)[:, None]
    m = compute_metrics(t, e)
    # trapezoid error ≤ T dt² max|f''| / 12 per smooth piece (|sin| kinks on the grid)
    bound = dt**2 * (2 * np.pi) ** 2 * 2.0 / 12
    assert m.iae[0] == pytest.approx(2 / np.pi, abs=bound)
    assert m.itae[0] == pytest.approx(1 / np.pi, abs=4 * bound)
    assert m.ise[0] == pytest.approx(0.5, abs=bound)
    assert m.max_abs_error[0] == pytest.approx(1.0, abs=1e-5)
    assert m.duration == pytest.approx(1.0) and m.samples == 1001
    # and the same with a 10× coarser, uneven grid stays within its own bound
    rng = np.random.default_rng(0)
    tc = np.sort(np.concatenate([[0.0, 0.25, 0.5, 0.75, 1.0], rng.uniform(0, 1, 95)]))
    mc = compute_metrics(tc, np.sin(2 * np.pi * tc)[:, None])
    hmax = float(np.max(np.diff(tc)))
    assert mc.iae[0] == pytest.approx(2 / np.pi, abs=hmax**2 * (2 * np.pi) ** 2 * 2 / 12 + 1e-12)


def test_band_entries_and_time_outside() -> None:
    """|sin 2πt| ≥ 1/2 on [1/12, 5/12] ∪ [7/12, 11/12] each period: 2 entries, 2/3 s."""
    dt = 1e-4
    t = np.arange(0.0, 3.0 + dt / 2, dt)
    e = np.column_stack([np.sin(2 * np.pi * t), 0.01 * np.ones_like(t), 0.9 * np.ones_like(t)])
    m = compute_metrics(t, e, phi=0.5)
    assert m.band_violations is not None and m.time_outside_band is not None
    assert m.band_violations.tolist() == [6, 0, 1]  # joint 3 starts outside: one entry
    assert m.time_outside_band[0] == pytest.approx(2.0, abs=2 * 6 * dt)
    assert m.time_outside_band[1] == 0.0
    assert m.time_outside_band[2] == pytest.approx(3.0)
    # a shrinking band φ(t) (eq 4): a constant error enters once, when φ falls below it
    phi = (0.1 - 0.01) * np.exp(-2.0 * t) + 0.01
    m = compute_metrics(t, np.full((t.size, 1), 0.05), phi=phi)
    t_in = -math.log((0.05 - 0.01) / 0.09) / 2.0
    assert m.band_violations is not None and m.band_violations[0] == 1
    assert m.time_outside_band is not None
    assert m.time_outside_band[0] == pytest.approx(3.0 - t_in, abs=2 * dt)


def test_torque_rms_max_and_chattering_index() -> None:
    dt = 1e-3
    t = np.arange(0.0, 2.0 + dt / 2, dt)
    A, f = 3.0, 50.0
    smooth = 5.0 + 0.0 * t  # constant: no chattering
    ramp = 4.0 * t  # slope 4 N·m/s: CI = 4
    square = A * np.sign(np.sin(2 * np.pi * f * t + 0.1))  # ±A at 50 Hz: CI = 4 A f
    sine = A * np.sin(2 * np.pi * 5.0 * t)
    tau = np.column_stack([smooth, ramp, square, sine])
    m = compute_metrics(t, np.zeros_like(tau), tau)
    assert m.chattering is not None and m.tau_rms is not None and m.tau_max is not None
    assert m.chattering[0] == 0.0
    assert m.chattering[1] == pytest.approx(4.0, rel=1e-9)
    assert m.chattering[2] == pytest.approx(4 * A * f, rel=1e-2)
    assert m.chattering[3] == pytest.approx(4 * A * 5.0, rel=1e-3)  # 4 A f for a sine too
    assert m.tau_rms[0] == pytest.approx(5.0)
    assert m.tau_rms[2] == pytest.approx(A)
    assert m.tau_rms[3] == pytest.approx(A / math.sqrt(2), rel=1e-3)
    assert m.tau_max.tolist() == pytest.approx([5.0, 8.0, A, A], rel=1e-6)


def test_handle_error() -> None:
    t = np.linspace(0.0, 1.0, 101)
    x_d = np.column_stack([np.cos(t), np.sin(t), t])
    off = np.zeros((101, 3))
    off[:, 1] = 0.003
    off[50, 1] = 0.012  # one 12 mm spike
    m = compute_metrics(t, np.zeros((101, 1)), x=x_d + off, x_d=x_d)
    assert m.handle_error_max == pytest.approx(0.012)
    assert m.handle_error_rms == pytest.approx(math.sqrt((100 * 0.003**2 + 0.012**2) / 101))
    with pytest.raises(MetricsError, match="both"):
        compute_metrics(t, np.zeros((101, 1)), x=x_d)


def test_streaming_rejects_time_going_back_and_reports_json() -> None:
    acc = MetricsAccumulator(2, phi=0.1)
    acc.add(0.0, np.zeros(2))
    acc.add(0.001, np.array([0.2, 0.0]))
    with pytest.raises(MetricsError, match="before"):
        acc.add(0.0005, np.zeros(2))
    d = acc.result().as_dict()
    assert d["band_violations"] == [1, 0] and d["samples"] == 2
    assert d["iae"] == pytest.approx([0.5 * 0.2 * 0.001, 0.0])
    acc.reset()
    with pytest.raises(MetricsError, match="no samples"):
        acc.result()
    with pytest.raises(MetricsError, match="shape"):
        compute_metrics(np.zeros(3), np.zeros((4, 2)))
