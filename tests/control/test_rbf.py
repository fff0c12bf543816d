"""RBF compensator: features (eq 33), output (eq 36), adaptation (eq 44), ridge fit, storage."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import plant
from control.base import InvalidGain, WeightsMismatch
from control.rbf import (
    RBFConfig,
    RBFNetwork,
    adapt_weights,
    fit_ridge,
    halton,
    rbf_features,
    rbf_predict,
)


@pytest.fixture(scope="module")
def two_link() -> plant.Robot:
    return plant.load_robot("two-link-seed-consistent")


def _box_cfg(**kw: object) -> RBFConfig:
    base: dict[str, object] = dict(q_lo=(0.0, 1.0), q_hi=(1.5, 2.5), qd_box=(2.0, 2.0))
    base.update(kw)
    return RBFConfig(**base)  # type: ignore[arg-type]


def _known(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """A smooth known function of (q, q̇), shaped like N (gravity-like + friction-like)."""
    return np.array(
        [
            -20 * np.cos(q[0]) - 5 * np.cos(q[0] + q[1]) - 0.5 * qd[0],
            -5 * np.cos(q[0] + q[1]) - 0.3 * np.tanh(qd[1]),
        ]
    )


def test_features_are_eq_33(two_link: plant.Robot) -> None:
    """φ_j = 1 at its centre, the Gaussian of the normalised distance elsewhere."""
    net = RBFNetwork.from_config(_box_cfg(layout="full", centres=16), two_link)
    c = net.centres[3]
    phi = net.features(c[:2], c[2:])
    assert phi[3] == pytest.approx(1.0)
    assert np.all((phi > 0) & (phi <= 1))
    x = np.array([0.3, 1.7, 0.1, -0.5])
    manual = np.exp(-(net.coef * (x - net.centres) ** 2).sum(axis=1))
    np.testing.assert_allclose(net.features(x[:2], x[2:]), manual, rtol=1e-12)
    np.testing.assert_allclose(net.features_batch(x[None, :2], x[None, 2:])[0], manual)


def test_structured_velocity_features_feed_only_their_joint(two_link: plant.Robot) -> None:
    net = RBFNetwork.from_config(_box_cfg(centres=20, vel_centres=4), two_link)
    assert net.k == 20 + 2 * 4
    assert net.owner.tolist() == [-1] * 20 + [0] * 4 + [1] * 4
    # a velocity feature ignores positions and the other joint's velocity
    assert np.all(net.coef[20:24, [0, 1, 3]] == 0) and np.all(net.coef[20:24, 2] > 0)
    w = np.ones((net.k, 2))
    net.set_weights(w)
    assert np.all(net.weights[20:24, 1] == 0) and np.all(net.weights[24:, 0] == 0)
    phi = net.features(np.array([0.5, 1.5]), np.array([0.2, -0.4]))
    out = np.empty(2)
    rbf_predict(phi, net.weights, net.owner, out)
    np.testing.assert_allclose(out, net.weights.T @ phi)
    np.testing.assert_allclose(out, [phi[:24].sum(), phi[:20].sum() + phi[24:].sum()])


def test_adaptation_step_is_eq_44() -> None:
    """One Euler step: Ŵ ← Ŵ + dt (φ (Γ s)ᵀ − σ Ŵ), then the norm projection."""
    rng = np.random.default_rng(1)
    w0 = rng.normal(size=(6, 2))
    w0[4, 1] = w0[5, 0] = 0.0  # structurally zero (owner)
    phi = rng.uniform(size=6)
    s = np.array([2.0, -3.0])
    rate = np.array([0.3, 0.5])
    owner = np.array([-1, -1, -1, -1, 0, 1])
    w = w0.copy()
    adapt_weights(w, phi, owner, s, rate, 1e-3, 0.5, np.inf)
    mask = np.array([[1, 1]] * 4 + [[1, 0], [0, 1]], float)
    expect = (w0 * (1 - 1e-3 * 0.5) + 1e-3 * np.outer(phi, rate * s)) * mask
    np.testing.assert_allclose(w, expect, rtol=1e-12)
    w = w0.copy()
    adapt_weights(w, phi, owner, 1e6 * s, rate, 1e-3, 0.0, 2.0)
    assert np.linalg.norm(w) == pytest.approx(2.0)


def _fit_error(net: RBFNetwork, samples: int, seed: int = 0) -> float:
    fit = fit_ridge(net, target=_known, samples=samples, seed=seed, test_samples=3000, ridge=1e-8)
    return float(fit.rmse_test.mean())


def test_fit_error_decreases_with_more_centres(two_link: plant.Robot) -> None:
    """At a fixed relative width, 4× the centres at least halves the held-out error."""
    errs = [
        _fit_error(
            RBFNetwork.from_config(_box_cfg(layout="full", centres=k, width=1.5), two_link), 8000
        )
        for k in (8, 32, 128)
    ]
    assert errs[0] > 1.5 * errs[1] > 1.5 * 1.5 * errs[2]
    assert errs[2] < 0.5  # N·m, 2 % of the function's amplitude (~25 N·m)


def test_fit_error_decreases_with_more_data(two_link: plant.Robot) -> None:
    """Too few samples overfit (held-out error large); more data brings it down."""
    errs = [
        _fit_error(
            RBFNetwork.from_config(_box_cfg(layout="full", centres=128, width=1.5), two_link), m
        )
        for m in (150, 600, 6000)
    ]
    assert errs[0] > 2 * errs[1] > 2 * errs[2]


def test_fit_on_the_robot_model_recovers_n(two_link: plant.Robot) -> None:
    """The offline fit of N = −Cq̇ − G (eq 3) from the robot model; N̂ = Ŵᵀφ (eq 36)."""
    net = RBFNetwork.from_config(_box_cfg(layout="full", centres=256), two_link)
    fit = fit_ridge(net, two_link, samples=6000, test_samples=1000)
    assert np.all(fit.rmse_test < 0.05 * fit.rms_target)
    q, qd = np.array([0.7, 1.6]), np.array([0.3, -0.2])
    assert net(q, qd) == pytest.approx(two_link.nonlinear(q, qd), abs=0.1 * fit.rms_target.max())


def test_save_load_round_trip(tmp_path: Path, two_link: plant.Robot) -> None:
    net = RBFNetwork.from_config(_box_cfg(centres=12), two_link)
    net.set_weights(np.random.default_rng(0).normal(size=(net.k, 2)))
    path = tmp_path / "w.npz"
    net.save(path)
    back = RBFNetwork.load(path, n=2)
    for a in ("centres", "coef", "weights", "owner", "lo", "hi"):
        np.testing.assert_array_equal(getattr(back, a), getattr(net, a))
    q, qd = np.array([0.5, 1.2]), np.array([0.1, 0.0])
    np.testing.assert_allclose(back(q, qd), net(q, qd))
    back.weights[:] = 0.0
    back.reset()  # back to the loaded weights
    np.testing.assert_array_equal(back.weights, net.weights)


def test_load_shape_mismatch_is_a_clear_error(tmp_path: Path, two_link: plant.Robot) -> None:
    net = RBFNetwork.from_config(_box_cfg(centres=12), two_link)
    path = tmp_path / "w.npz"
    net.save(path)
    with pytest.raises(WeightsMismatch, match=r"robot has n = 7"):
        RBFNetwork.load(path, n=7)
    np.savez(
        tmp_path / "bad.npz",
        centres=net.centres,
        coef=net.coef,
        weights=np.zeros((net.k + 1, 2)),
        lo=net.lo,
        hi=net.hi,
    )
    with pytest.raises(WeightsMismatch, match=r"weights have shape"):
        RBFNetwork.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "junk.npz", x=np.zeros(3))
    with pytest.raises(WeightsMismatch, match="not an RBF network"):
        RBFNetwork.load(tmp_path / "junk.npz")
    with pytest.raises(WeightsMismatch, match="needs"):
        net.set_weights(np.zeros((3, 2)))


def test_config_validation() -> None:
    with pytest.raises(InvalidGain, match="layout"):
        RBFConfig(layout="grid")
    with pytest.raises(InvalidGain, match="centres"):
        RBFConfig(centres=0)
    with pytest.raises(InvalidGain, match="width"):
        RBFConfig(width=float("nan"))


def test_halton_fills_the_cube() -> None:
    x = halton(1024, 7, seed=3)
    assert x.shape == (1024, 7) and np.all((x >= 0) & (x < 1))
    # every coordinate is stratified: each tenth holds ~a tenth of the points
    for j in range(7):
        counts = np.histogram(x[:, j], bins=10, range=(0, 1))[0]
        assert counts.min() > 80 and counts.max() < 125


def test_features_kernel_matches_batch(two_link: plant.Robot) -> None:
    net = RBFNetwork.from_config(_box_cfg(), two_link)
    rng = np.random.default_rng(4)
    x = rng.uniform(net.lo, net.hi, size=(5, 4))
    out = np.empty(net.k)
    for row in x:
        rbf_features(row[:2].copy(), row[2:].copy(), net.centres, net.coef, out)
        np.testing.assert_allclose(out, net.features_batch(row[None, :2], row[None, 2:])[0])
