"""The scene: nodes, poses by forward kinematics, the trail and the limit markers."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pinocchio as pin
import pytest
import viser
import viser.transforms as vtf

from app.viewer.hub import SessionSetup, _limits
from app.viewer.scene import LIMIT_MARGIN_RAD, ArmScene, near_limit, urdf_visuals
from plant import PatientProfile, load_robot

Q = np.radians([20.0, 45.0, 10.0, 60.0, -20.0, 5.0, 15.0])
Q_REF = np.radians([25.0, 50.0, 0.0, 70.0, 0.0, -10.0, 0.0])


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def _world(robot, q, visuals):
    """Each visual's world position (k, 3) and rotation (k, 3, 3), straight from Pinocchio."""
    pin.framesForwardKinematics(robot.model, robot.data, q)
    pos, rot = [], []
    for v in visuals:
        m = robot.data.oMf[robot.model.getFrameId(v.link)]
        pos.append(m.act(np.array(v.position)))
        rot.append(m.rotation @ np.array(v.rotation))
    return np.array(pos), np.array(rot)


def test_the_scene_has_arm_ghost_trail_and_markers(server) -> None:
    robot = load_robot("ets-marse")
    ArmScene(server, robot, robot.lower, robot.upper)
    names = set(server.scene._handle_from_node_name)  # viser's registry of scene nodes
    assert {"/arm/sphere", "/arm/cylinder", "/ghost/sphere", "/ghost/cylinder", "/trail"} <= names
    assert {f"/limits/J{i}" for i in range(1, 8)} <= names


def test_the_drawing_is_the_urdfs_visuals() -> None:
    robot = load_robot("ets-marse")
    visuals = urdf_visuals(robot.urdf)
    spheres = [v for v in visuals if v.shape == "sphere"]
    assert {v.link for v in spheres} >= {f"link{i}" for i in range(1, 8)} | {"handle"}
    assert sorted(v.link for v in visuals if v.shape == "cylinder") == ["link3", "link5", "link7"]
    with pytest.raises(ValueError, match="cannot draw"):
        urdf_visuals(
            '<robot name="r"><link name="a"><visual><geometry><mesh filename="x"/>'
            "</geometry></visual></link></robot>"
        )


def test_arm_and_ghost_follow_q_and_q_ref_by_forward_kinematics(server) -> None:
    robot = load_robot("ets-marse")
    scene = ArmScene(server, robot, robot.lower, robot.upper)
    scene.update(Q, Q_REF)
    visuals = urdf_visuals(robot.urdf)
    for body, q in ((scene.arm, Q), (scene.ghost, Q_REF)):
        assert body is not None
        for handle, _ix, _pos, _rot in body.groups:
            shape = handle.name.rsplit("/", 1)[1]
            vs = [v for v in visuals if v.shape == shape]
            want_p, want_r = _world(robot, q, vs)
            np.testing.assert_allclose(handle.batched_positions, want_p, atol=1e-6)
            got_r = vtf.SO3(np.asarray(handle.batched_wxyzs, float)).as_matrix()
            np.testing.assert_allclose(got_r, want_r, atol=1e-5)
    # the handle's own sphere sits where plant's FK puts the handle
    spheres = next(h for h, *_ in scene.arm.groups if h.name.endswith("sphere"))
    k = [v.link for v in visuals if v.shape == "sphere"].index("handle")
    np.testing.assert_allclose(spheres.batched_positions[k], robot.fk(Q, "handle"), atol=1e-6)


def test_the_trail_runs_through_the_handle_positions(server) -> None:
    robot = load_robot("ets-marse")
    scene = ArmScene(server, robot, robot.lower, robot.upper, trail_len=5)
    qs = [Q + 0.05 * k for k in range(8)]
    for q in qs:
        scene.update(q)
    pts = np.array([robot.fk(q, "handle") for q in qs[-5:]])  # the last 5 kept
    np.testing.assert_allclose(scene.trail.points[:, 0], pts[:-1], atol=1e-6)
    np.testing.assert_allclose(scene.trail.points[:, 1], pts[1:], atol=1e-6)
    assert scene.trail.visible


def test_limit_markers_show_only_near_a_limit(server) -> None:
    robot = load_robot("ets-marse")
    lo, hi = robot.lower, robot.upper
    scene = ArmScene(server, robot, lo, hi)
    mid = (lo + hi) / 2
    scene.update(mid)
    assert not any(m.visible for m in scene.markers)
    q = mid.copy()
    q[3] = lo[3] + math.radians(3.0)  # elbow 3° from its lower limit
    q[5] = hi[5] - math.radians(4.9)
    scene.update(q)
    assert [m.visible for m in scene.markers] == [i in (3, 5) for i in range(7)]
    pin.framesForwardKinematics(robot.model, robot.data, q)
    elbow = robot.data.oMf[robot.model.getFrameId("link4")].translation
    np.testing.assert_allclose(scene.markers[3].position, elbow, atol=1e-6)
    q[3] = lo[3] + math.radians(6.0)  # outside the 5° margin again
    scene.update(q)
    assert [m.visible for m in scene.markers] == [i == 5 for i in range(7)]


def test_near_limit_uses_the_margin_on_both_sides() -> None:
    lo, hi = np.zeros(2), np.ones(2)
    m = LIMIT_MARGIN_RAD
    assert near_limit(np.array([m - 1e-9, 0.5]), lo, hi).tolist() == [True, False]
    assert near_limit(np.array([0.5, 1 - m + 1e-9]), lo, hi).tolist() == [False, True]
    assert near_limit(np.array([-0.2, 1.3]), lo, hi).tolist() == [True, True]  # past


def test_the_session_limits_are_the_rom_inside_the_device() -> None:
    robot = load_robot("ets-marse")
    lo, hi = _limits(robot, [-200.0] * 7, [10.0] * 7)
    np.testing.assert_allclose(lo, robot.lower)  # never looser than the device
    np.testing.assert_allclose(hi, np.minimum(robot.upper, math.radians(10.0)))


def test_a_patient_fitted_arm_is_drawn_with_the_patients_segments() -> None:
    long = load_robot("ets-marse", PatientProfile(1.9, 90.0, upper_arm_m=0.34, forearm_m=0.29))
    short = load_robot("ets-marse", PatientProfile(1.5, 50.0, upper_arm_m=0.27, forearm_m=0.23))
    zero = np.zeros(7)
    assert np.linalg.norm(long.fk(zero)) > np.linalg.norm(short.fk(zero)) + 0.05
    cyl = [v.scale[2] for v in urdf_visuals(long.urdf) if v.shape == "cylinder"]
    cyl_short = [v.scale[2] for v in urdf_visuals(short.urdf) if v.shape == "cylinder"]
    assert max(cyl) > max(cyl_short)
    assert SessionSetup().patient == {}


def test_bad_input_is_refused_with_a_clear_error(server) -> None:
    robot = load_robot("ets-marse")
    with pytest.raises(ValueError, match=r"limits must be \(7,\)"):
        ArmScene(server, robot, robot.lower[:3], robot.upper)
    scene = ArmScene(server, robot, robot.lower, robot.upper)
    with pytest.raises(ValueError, match="finite"):
        scene.update(np.full(7, np.nan))
