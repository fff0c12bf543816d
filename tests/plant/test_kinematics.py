"""Kinematics against the DH table, finite differences, and the IK round trip."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant import IKError, InvalidParameter, PatientProfile, load_robot
from plant.params import DEFAULT_ETS_MARSE

SEEDS = st.integers(min_value=0, max_value=2**32 - 1)


def _dh_chain(q: np.ndarray, d_e: float, d_w: float) -> list[np.ndarray]:
    """Table 1 evaluated directly: T(i-1,i) = Rx(α) Tx(a) Rz(θ) Tz(d), base Rx(180°)."""

    def rx(a: float) -> np.ndarray:
        c, s = np.cos(a), np.sin(a)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])

    def rz(a: float) -> np.ndarray:
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])

    def tz(d: float) -> np.ndarray:
        t = np.eye(4)
        t[2, 3] = d
        return t

    alpha = np.radians([0, -90, 90, -90, 90, -90, -90])
    offset = np.radians([0, 0, 0, 0, 0, -90, 0])
    d = [0.0, 0.0, d_e, 0.0, d_w, 0.0, 0.0]
    t = rx(np.pi)
    out = []
    for i in range(7):
        t = t @ rx(alpha[i]) @ rz(q[i] + offset[i]) @ tz(d[i])
        out.append(t.copy())
    return out


@settings(max_examples=30, deadline=None)
@given(seed=SEEDS)
def test_link_frames_match_the_dh_table(seed, ets) -> None:
    q = np.random.default_rng(seed).uniform(ets.lower, ets.upper)
    placements = {name: (p, r) for name, p, r in ets.link_placements(q)}
    for i, t in enumerate(_dh_chain(q, 0.30, 0.25)):
        p, r = placements[f"link{i + 1}"]
        assert np.allclose(p, t[:3, 3], atol=1e-12)
        assert np.allclose(r, t[:3, :3], atol=1e-12)


def test_zero_pose_is_arm_hanging_down(ets) -> None:
    q = np.zeros(7)
    p = DEFAULT_ETS_MARSE
    assert np.allclose(ets.fk(q, "link3"), [0, 0, -p.d_e], atol=1e-12)  # elbow
    assert np.allclose(ets.fk(q, "wrist"), [0, 0, -(p.d_e + p.d_w)], atol=1e-12)
    assert np.allclose(ets.fk(q, "handle"), [0, 0, -(p.d_e + p.d_w + p.handle_m)], atol=1e-12)
    # +θ2 raises the arm forward (+X); θ2 = 90° reaches straight ahead
    up = ets.fk(np.radians([0, 90, 0, 0, 0, 0, 0]), "wrist")
    assert np.allclose(up, [p.d_e + p.d_w, 0, 0], atol=1e-12)
    # +θ4 flexes the elbow, bringing the hand forward
    assert ets.fk(np.radians([0, 0, 0, 60, 0, 0, 0]), "wrist")[0] > 0.2


@pytest.mark.parametrize("frame", ["handle", "wrist"])
@settings(max_examples=30, deadline=None)
@given(seed=SEEDS)
def test_jacobian_matches_finite_differences(frame, seed, ets) -> None:
    q = np.random.default_rng(seed).uniform(ets.lower, ets.upper)
    h = 1e-7
    fd = np.column_stack(
        [(ets.fk(q + h * e, frame) - ets.fk(q - h * e, frame)) / (2 * h) for e in np.eye(7)]
    )
    assert np.abs(ets.jacobian(q, frame) - fd).max() < 1e-7


def test_two_link_kinematics(consistent) -> None:
    q = np.array([0.3, 0.9])
    x = consistent.fk(q)
    assert np.allclose(x, [np.cos(0.3) + np.cos(1.2), 0.0, np.sin(0.3) + np.sin(1.2)], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=SEEDS)
def test_ik_round_trip_on_random_reachable_poses(seed, ets) -> None:
    rng = np.random.default_rng(seed)
    q_true = rng.uniform(ets.lower, ets.upper)
    target = ets.fk(q_true)
    q = ets.ik(target)
    assert np.linalg.norm(ets.fk(q) - target) < 1e-6
    assert np.all(q >= ets.lower) and np.all(q <= ets.upper)


def test_ik_respects_a_tighter_range_of_motion(ets) -> None:
    lo, hi = ets.lower.copy(), ets.upper.copy()
    hi[3] = np.radians(90.0)  # patient ROM: elbow ≤ 90°
    target = ets.fk(np.radians([10, 40, 0, 70, 0, 0, 0]))
    q = ets.ik(target, lower=lo, upper=hi)
    assert q[3] <= hi[3] + 1e-12
    assert np.linalg.norm(ets.fk(q) - target) < 1e-6


def test_ik_unreachable_target_raises(ets) -> None:
    with pytest.raises(IKError, match="did not converge"):
        ets.ik(np.array([2.0, 0.0, 0.0]), restarts=2)


def test_segment_lengths_fit_within_device_range() -> None:
    r = load_robot("ets-marse", PatientProfile(upper_arm_m=0.33, forearm_m=0.22))
    assert np.allclose(r.fk(np.zeros(7), "wrist"), [0, 0, -0.55], atol=1e-12)
    assert np.allclose(r.fk(np.zeros(7), "link3"), [0, 0, -0.33], atol=1e-12)
    with pytest.raises(InvalidParameter, match=r"upper-arm length 0.4 m is outside"):
        load_robot("ets-marse", PatientProfile(upper_arm_m=0.4))
    with pytest.raises(InvalidParameter, match=r"forearm length"):
        load_robot("ets-marse", PatientProfile(forearm_m=0.1))


def test_unknown_robot_names_the_choices() -> None:
    with pytest.raises(KeyError, match="ets-marse, two-link-seed-printed"):
        load_robot("marse")


def test_unknown_frame_names_the_frames(ets) -> None:
    with pytest.raises(InvalidParameter, match="handle"):
        ets.fk(np.zeros(7), "hand")
