"""Tracking metrics (``control.md`` §9), defined once, in a batch and a streaming form.

Samples ``k = 0..N−1`` at times ``t_k`` [s] (any spacing), per joint ``i``; the error
is ``e = θ − θd`` [rad], the band ``φ`` [rad] (scalar, per joint, or per sample) and
the torque ``τ`` [N·m]. With ``Δ_k = t_{k+1} − t_k`` and ``T = t_{N−1} − t_0``:

- ``IAE  = Σ_k ½ (|e_k| + |e_{k+1}|) Δ_k``                (trapezoid, [rad·s])
- ``ITAE = Σ_k ½ ((t_k−t_0)|e_k| + (t_{k+1}−t_0)|e_{k+1}|) Δ_k``   ([rad·s²])
- ``ISE  = Σ_k ½ (e_k² + e_{k+1}²) Δ_k``                  ([rad²·s])
- ``max |e|`` over the samples;
- band violations: the number of *entries* into ``|e| ≥ φ`` (a sample outside whose
  predecessor was inside, or the first sample if it starts outside);
- time outside the band: ``Σ_k [|e_k| ≥ φ_k] Δ_k`` (each sample's state held until
  the next sample);
- torque RMS ``√(Σ τ_k² / N)`` and max ``|τ|``;
- **the chattering index**, one definition used everywhere: the torque's total
  variation per second, ``CI = Σ_k |τ_{k+1} − τ_k| / T`` [N·m/s]. A smooth torque
  scores about its mean slew rate; a ±A chatter at frequency f adds ``≈ 4 A f``;
- handle (Euclidean) error ``d_k = ‖x_k − x_d,k‖`` [m]: max and RMS ``√(Σ d_k² / N)``.

:func:`compute_metrics` works on whole arrays; :class:`MetricsAccumulator` takes one
sample at a time in O(n) with no allocation per sample (for the 1 kHz runtime). The
two agree to round-off (tested).

May import: ``numpy`` and ``control.base`` (for the error root).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from .base import ControlError

__all__ = ["MetricsAccumulator", "MetricsError", "TrackingMetrics", "compute_metrics"]

Vec = npt.NDArray[np.float64]
IntVec = npt.NDArray[np.int64]


class MetricsError(ControlError, ValueError):
    """Metric inputs of the wrong shape or out of order."""


@dataclass(frozen=True)
class TrackingMetrics:
    """The §9 metrics of one run; per-joint arrays are ``(n,)``.

    Band fields are ``None`` when no band was given; torque fields when no torque;
    handle fields when no handle positions.
    """

    samples: int
    duration: float  # [s] T = t_{N-1} − t_0
    iae: Vec  # [rad·s]
    itae: Vec  # [rad·s²]
    ise: Vec  # [rad²·s]
    max_abs_error: Vec  # [rad]
    band_violations: IntVec | None
    time_outside_band: Vec | None  # [s]
    tau_rms: Vec | None  # [N·m]
    tau_max: Vec | None  # [N·m]
    chattering: Vec | None  # [N·m/s], total variation per second
    handle_error_max: float | None  # [m]
    handle_error_rms: float | None  # [m]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready: arrays as lists, ``None`` kept."""
        out: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


def _band(phi: npt.ArrayLike | None, m: int, n: int) -> Vec | None:
    if phi is None:
        return None
    p = np.asarray(phi, dtype=float)
    if p.ndim == 0 or p.shape == (n,):
        return np.broadcast_to(p, (m, n))
    if p.shape == (m, n):
        return p
    if p.shape == (m,):
        return np.broadcast_to(p[:, None], (m, n))
    raise MetricsError(f"band phi must be scalar, ({n},), ({m},) or ({m}, {n}); got {p.shape}")


def compute_metrics(
    t: npt.ArrayLike,
    e: npt.ArrayLike,
    tau: npt.ArrayLike | None = None,
    phi: npt.ArrayLike | None = None,
    x: npt.ArrayLike | None = None,
    x_d: npt.ArrayLike | None = None,
) -> TrackingMetrics:
    """Batch metrics: ``t`` (m,) [s], ``e`` (m, n) [rad], ``tau`` (m, n) [N·m], ``phi``
    (see :class:`TrackingMetrics`), handle ``x``, ``x_d`` (m, 3) [m]."""
    ta = np.asarray(t, dtype=float).reshape(-1)
    ea = np.asarray(e, dtype=float)
    if ea.ndim == 1:
        ea = ea[:, None]
    m, n = ea.shape
    if ta.shape != (m,) or m < 1:
        raise MetricsError(f"t has shape {ta.shape}, e has {ea.shape}: need (m,) and (m, n)")
    dt = np.diff(ta)
    if np.any(dt < 0.0):
        raise MetricsError("sample times must not decrease")
    rel = ta - ta[0]
    ae = np.abs(ea)

    def trap(y: Vec) -> Vec:
        return np.sum(0.5 * (y[:-1] + y[1:]) * dt[:, None], axis=0)

    iae, itae, ise = trap(ae), trap(rel[:, None] * ae), trap(ea * ea)
    band = _band(phi, m, n)
    viol: IntVec | None = None
    outside_t: Vec | None = None
    if band is not None:
        out = ae >= band
        entries = out.copy()
        entries[1:] &= ~out[:-1]
        viol = entries.sum(axis=0).astype(np.int64)
        outside_t = np.sum(out[:-1] * dt[:, None], axis=0)
    duration = float(ta[-1] - ta[0])
    tau_rms = tau_max = chat = None
    if tau is not None:
        ua = np.asarray(tau, dtype=float).reshape(m, -1)
        if ua.shape != (m, n):
            raise MetricsError(f"tau has shape {ua.shape}, expected ({m}, {n})")
        tau_rms = np.sqrt(np.mean(ua * ua, axis=0))
        tau_max = np.max(np.abs(ua), axis=0)
        tv = np.sum(np.abs(np.diff(ua, axis=0)), axis=0)
        chat = tv / duration if duration > 0 else np.zeros(n)
    h_max = h_rms = None
    if x is not None or x_d is not None:
        if x is None or x_d is None:
            raise MetricsError("handle error needs both x and x_d")
        xa = np.asarray(x, dtype=float).reshape(m, 3)
        xda = np.asarray(x_d, dtype=float).reshape(m, 3)
        d = np.linalg.norm(xa - xda, axis=1)
        h_max, h_rms = float(np.max(d)), float(np.sqrt(np.mean(d * d)))
    return TrackingMetrics(
        m, duration, iae, itae, ise, np.max(ae, axis=0), viol, outside_t,
        tau_rms, tau_max, chat, h_max, h_rms,
    )  # fmt: skip


class MetricsAccumulator:
    """Streaming form of :func:`compute_metrics`: ``add`` one sample, O(n), no allocation.

    ``phi`` given here is the default band (scalar or (n,)); a per-sample ``phi`` in
    :meth:`add` overrides it. Torque / handle metrics are reported if every sample
    carried them. Not thread-safe; call :meth:`result` whenever a summary is wanted.
    """

    def __init__(self, n: int, phi: npt.ArrayLike | None = None) -> None:
        if n < 1:
            raise MetricsError(f"n must be >= 1, got {n}")
        self.n = n
        self._phi_default: Vec | None = (
            None if phi is None else np.broadcast_to(np.asarray(phi, float), (n,)).copy()
        )
        z = lambda: np.zeros(n)  # noqa: E731
        self._iae, self._itae, self._ise, self._max = z(), z(), z(), z()
        self._out_t, self._tau_sq, self._tau_max, self._tv = z(), z(), z(), z()
        self._viol = np.zeros(n, dtype=np.int64)
        self._ae_prev, self._tae_prev, self._e2_prev, self._tau_prev = z(), z(), z(), z()
        self._ae, self._tmp = z(), z()
        self._out_prev = np.zeros(n, dtype=bool)
        self._out = np.zeros(n, dtype=bool)
        self._entry = np.zeros(n, dtype=bool)
        self.reset()

    def reset(self) -> None:
        for a in (
            self._iae, self._itae, self._ise, self._max, self._out_t, self._tau_sq,
            self._tau_max, self._tv, self._ae_prev, self._tae_prev, self._e2_prev,
            self._tau_prev,
        ):  # fmt: skip
            a[:] = 0.0
        self._viol[:] = 0
        self._out_prev[:] = False
        self.count = 0
        self._t0 = self._t_prev = 0.0
        self._band = True  # every sample so far had a band
        self._torque = True
        self._handle = True
        self._d_max = 0.0
        self._d_sq = 0.0

    def add(
        self,
        t: float,
        e: Vec,
        tau: Vec | None = None,
        phi: float | Vec | None = None,
        x: Vec | None = None,
        x_d: Vec | None = None,
    ) -> None:
        """One sample at time ``t`` [s]: error ``e`` (n,) [rad], torque ``tau`` (n,),
        band ``phi`` (scalar or (n,)) [rad], handle ``x``, ``x_d`` (3,) [m]."""
        ae, tmp = self._ae, self._tmp
        np.abs(e, out=ae)
        first = self.count == 0
        if first:
            self._t0 = self._t_prev = float(t)
        dt = float(t) - self._t_prev
        if dt < 0.0:
            raise MetricsError(f"sample time {t} is before the previous one {self._t_prev}")
        rel = float(t) - self._t0
        half = 0.5 * dt
        if not first:
            # IAE, ITAE, ISE: trapezoid on |e|, (t−t0)|e|, e²
            np.add(self._ae_prev, ae, out=tmp)
            tmp *= half
            self._iae += tmp
            np.multiply(ae, rel, out=tmp)
            tmp += self._tae_prev
            tmp *= half
            self._itae += tmp
            np.multiply(e, e, out=tmp)
            tmp += self._e2_prev
            tmp *= half
            self._ise += tmp
        np.maximum(self._max, ae, out=self._max)
        self._ae_prev[:] = ae
        np.multiply(ae, rel, out=self._tae_prev)
        np.multiply(e, e, out=self._e2_prev)
        # band
        band = self._phi_default if phi is None else phi
        if band is None:
            self._band = False
        elif self._band:
            np.greater_equal(ae, band, out=self._out)
            if not first:
                np.add(self._out_t, dt, out=self._out_t, where=self._out_prev)
            entry = self._entry
            np.logical_not(self._out_prev, out=entry)
            np.logical_and(self._out, entry, out=entry)
            self._viol += entry
            self._out_prev[:] = self._out
        # torque
        if tau is None:
            self._torque = False
        elif self._torque:
            np.multiply(tau, tau, out=tmp)
            self._tau_sq += tmp
            np.abs(tau, out=tmp)
            np.maximum(self._tau_max, tmp, out=self._tau_max)
            if not first:
                np.subtract(tau, self._tau_prev, out=tmp)
                np.abs(tmp, out=tmp)
                self._tv += tmp
            self._tau_prev[:] = tau
        # handle
        if x is None or x_d is None:
            self._handle = False
        elif self._handle:
            d = math.sqrt((x[0] - x_d[0]) ** 2 + (x[1] - x_d[1]) ** 2 + (x[2] - x_d[2]) ** 2)
            self._d_max = max(self._d_max, d)
            self._d_sq += d * d
        self._t_prev = float(t)
        self.count += 1

    def result(self) -> TrackingMetrics:
        """The metrics of every sample added since :meth:`reset`."""
        if self.count == 0:
            raise MetricsError("no samples")
        N = self.count
        T = self._t_prev - self._t0
        band = self._band
        torque = self._torque
        handle = self._handle
        return TrackingMetrics(
            N,
            T,
            self._iae.copy(),
            self._itae.copy(),
            self._ise.copy(),
            self._max.copy(),
            self._viol.copy() if band else None,
            self._out_t.copy() if band else None,
            np.sqrt(self._tau_sq / N) if torque else None,
            self._tau_max.copy() if torque else None,
            (self._tv / T if T > 0 else np.zeros(self.n)) if torque else None,
            self._d_max if handle else None,
            math.sqrt(self._d_sq / N) if handle else None,
        )
