"""URDF emitted from ``plant.params``: the single robot description.

Pinocchio (dynamics, kinematics) and viser (the 3D view) both read the text produced
here, so the simulated robot and the drawn robot cannot disagree. The default files
in ``plant/models/`` are this module's output for the default parameters; a test
checks they are up to date (``python -m plant.urdf`` rewrites them).

Base placement (ETS-MARSE, right arm, seated patient): the world frame sits at the
shoulder centre with X anterior, Y to the patient's left, Z up; gravity is −Z. The
DH base frame 0 is the world frame turned by Rx(180°), so that at the zero pose the
arm hangs straight down (upper arm and forearm along −Z, thumb forward).

- +θ2 raises the arm forward (flexion); θ2 = 90° is a horizontal forward reach.
- +θ4 flexes the elbow, carrying the hand forward.
- +θ1 (vertical axis) swings the elevated arm to the patient's right (horizontal
  abduction); −θ1 takes it across the body.

This module imports nothing from the project but ``plant.params``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import escape

import numpy as np
import numpy.typing as npt

from .params import DEFAULT_ETS_MARSE, DEFAULT_TWO_LINK, EtsMarseParams, TwoLinkParams

__all__ = ["MODELS_DIR", "ets_marse_urdf", "two_link_urdf", "write_default_models"]

MODELS_DIR = Path(__file__).resolve().parent / "models"
Mat = npt.NDArray[np.float64]

_BASE_ROT = np.diag([1.0, -1.0, -1.0])  # Rx(180°): DH frame 0 in the world
_SEG_RADIUS = 0.035  # [m] visual radius of the arm segments
_JOINT_RADIUS = 0.045  # [m] visual radius of the actuator housings


def _rx(a: float) -> Mat:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rz(a: float) -> Mat:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rpy(r: Mat) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) of a rotation matrix."""
    pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    if abs(math.cos(pitch)) < 1e-9:  # gimbal lock: put everything in yaw
        return 0.0, pitch, math.atan2(-r[0, 1], r[1, 1])
    return math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0])


def _align_z(u: Mat) -> Mat:
    """A rotation whose z axis is the unit vector ``u`` (for URDF cylinders)."""
    z = u / np.linalg.norm(u)
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _fmt(v: float) -> str:
    """Shortest text that round-trips the float exactly (no precision lost in the URDF)."""
    v = float(v)
    if abs(v) < 1e-15:
        return "0"
    s = repr(v)
    return s[:-2] if s.endswith(".0") else s


def _origin(xyz: Mat | tuple[float, ...], rot: Mat | None = None) -> str:
    rpy = _rpy(rot) if rot is not None else (0.0, 0.0, 0.0)
    return (
        f'<origin xyz="{" ".join(_fmt(float(v)) for v in xyz)}" '
        f'rpy="{" ".join(_fmt(v) for v in rpy)}"/>'
    )


def _inertial(mass: float, com: Mat, inertia: Mat) -> str:
    i = inertia
    return (
        f'<inertial>{_origin(com)}<mass value="{_fmt(mass)}"/>'
        f'<inertia ixx="{_fmt(i[0, 0])}" ixy="{_fmt(i[0, 1])}" ixz="{_fmt(i[0, 2])}" '
        f'iyy="{_fmt(i[1, 1])}" iyz="{_fmt(i[1, 2])}" izz="{_fmt(i[2, 2])}"/></inertial>'
    )


def _cylinder_between(a: Mat, b: Mat, radius: float, material: str) -> str:
    u = b - a
    length = float(np.linalg.norm(u))
    if length < 1e-9:
        return ""
    return (
        f"<visual>{_origin((a + b) / 2.0, _align_z(u))}<geometry>"
        f'<cylinder radius="{_fmt(radius)}" length="{_fmt(length)}"/></geometry>'
        f'<material name="{material}"/></visual>'
    )


def _sphere(center: Mat, radius: float, material: str) -> str:
    return (
        f'<visual>{_origin(center)}<geometry><sphere radius="{_fmt(radius)}"/>'
        f'</geometry><material name="{material}"/></visual>'
    )


def cylinder_inertia(axis: Mat, i_t: float, i_a: float) -> Mat:
    """Inertia tensor (3, 3) of an axisymmetric body: transverse ``i_t``, axial ``i_a``."""
    u = axis / np.linalg.norm(axis)
    uu = np.outer(u, u)
    return i_t * (np.eye(3) - uu) + i_a * uu


@dataclass(frozen=True)
class _Frames:
    """Zero-pose world rotations/origins of DH frames 1..7, and joint fixed parts."""

    rot: list[Mat]  # R_world_i, i = 1..7
    pos: list[Mat]  # p_world_i
    fixed_rot: list[Mat]  # R_(i-1),i at θ = 0 (Rx(α) Rz(offset))
    fixed_pos: list[Mat]  # p_(i-1),i (Rx(α) · (0, 0, d))


def _dh_frames(p: EtsMarseParams) -> _Frames:
    d = (p.d_s, 0.0, p.d_e, 0.0, p.d_w, 0.0, 0.0)
    r, t = _BASE_ROT.copy(), np.zeros(3)
    rots, poss, frs, fps = [], [], [], []
    for i in range(7):
        ra = _rx(math.radians(p.alpha_deg[i]))
        fr = ra @ _rz(math.radians(p.theta_offset_deg[i]))
        fp = ra @ np.array([0.0, 0.0, d[i]])
        t = t + r @ fp
        r = r @ fr
        rots.append(r.copy())
        poss.append(t.copy())
        frs.append(fr)
        fps.append(fp)
    return _Frames(rots, poss, frs, fps)


def ets_link_geometry(p: EtsMarseParams) -> list[tuple[Mat, Mat]]:
    """Per link, ``(proximal point, unit segment direction)`` in world at the zero pose.

    The COM of link i lies at ``proximal + com_m · direction`` (``plant.md`` table).
    """
    f = _dh_frames(p)
    shoulder, elbow, wrist = f.pos[1], f.pos[2], f.pos[4]
    up = (elbow - shoulder) / np.linalg.norm(elbow - shoulder)
    fore = (wrist - elbow) / np.linalg.norm(wrist - elbow)
    hand = fore  # the hand continues the forearm at θ6 = θ7 = 0
    j2_axis = f.rot[1][:, 2]
    return [
        (shoulder, j2_axis),  # 1: lateral, on the J2 axis
        (shoulder, up),  # 2
        (shoulder, up),  # 3
        (elbow, fore),  # 4
        (elbow, fore),  # 5
        (wrist, hand),  # 6
        (wrist, hand),  # 7
    ]


def _to_link(frames: _Frames, i: int, x_world: Mat, is_vector: bool = False) -> Mat:
    r = frames.rot[i]
    return r.T @ x_world if is_vector else r.T @ (x_world - frames.pos[i])


_MATERIALS = (
    '<material name="frame"><color rgba="0.55 0.6 0.68 1"/></material>'
    '<material name="motor"><color rgba="0.2 0.25 0.3 1"/></material>'
    '<material name="handle"><color rgba="0.95 0.55 0.15 1"/></material>'
)


def ets_marse_urdf(p: EtsMarseParams = DEFAULT_ETS_MARSE) -> str:
    """The ETS-MARSE URDF (robot only, no human arm) for parameters ``p``.

    Links ``link1``..``link7`` are the DH frames 1..7; fixed frames ``wrist`` (frame-5
    origin) and ``handle`` (``handle_m`` beyond the wrist along the hand) are added
    for kinematics. Visuals are primitives; inertials follow the cylinder model.
    """
    f = _dh_frames(p)
    geo = ets_link_geometry(p)
    lower, upper, vel = p.lower(), p.upper(), p.velocity()
    parts = [
        '<?xml version="1.0"?>',
        '<robot name="ets_marse">',
        _MATERIALS,
        '<link name="world"/>',
        '<link name="base"><visual><origin xyz="0 0.12 0.05" rpy="0 0 0"/><geometry>'
        '<box size="0.12 0.12 0.1"/></geometry><material name="frame"/></visual></link>',
        '<joint name="mount" type="fixed"><parent link="world"/><child link="base"/>'
        f"{_origin((0.0, 0.0, 0.0), _BASE_ROT)}</joint>",
    ]
    shoulder, elbow, wrist = f.pos[1], f.pos[2], f.pos[4]
    handle_w = wrist + p.handle_m * geo[6][1]
    seg_world = {
        2: (shoulder, elbow),
        4: (elbow, wrist),
        6: (wrist, wrist + 0.5 * p.handle_m * geo[6][1]),
    }
    for i, link in enumerate(p.links):
        prox, u = geo[i]
        com = _to_link(f, i, prox + link.com_m * u)
        inertia = cylinder_inertia(_to_link(f, i, u, True), link.inertia_t, link.inertia_a)
        visuals = [_sphere(_to_link(f, i, f.pos[i]), _JOINT_RADIUS, "motor")]
        if i in seg_world:
            a, b = seg_world[i]
            visuals.append(
                _cylinder_between(_to_link(f, i, a), _to_link(f, i, b), _SEG_RADIUS, "frame")
            )
        body = _inertial(link.mass, com, inertia) + "".join(visuals)
        parts.append(f'<link name="link{i + 1}">{body}</link>')
        parent = "base" if i == 0 else f"link{i}"
        parts.append(
            f'<joint name="J{i + 1}" type="revolute"><parent link="{parent}"/>'
            f'<child link="link{i + 1}"/>{_origin(f.fixed_pos[i], f.fixed_rot[i])}'
            f'<axis xyz="0 0 1"/><limit lower="{_fmt(lower[i])}" upper="{_fmt(upper[i])}" '
            f'effort="{_fmt(p.effort_nm[i])}" velocity="{_fmt(vel[i])}"/>'
            f'<dynamics damping="{_fmt(p.viscous[i])}" friction="{_fmt(p.coulomb[i])}"/>'
            "</joint>"
        )
    parts.append('<link name="wrist"/>')
    parts.append(
        '<joint name="wrist_frame" type="fixed"><parent link="link5"/><child link="wrist"/>'
        f"{_origin((0.0, 0.0, 0.0))}</joint>"
    )
    h7 = _to_link(f, 6, handle_w)
    parts.append('<link name="handle">' + _sphere(np.zeros(3), 0.03, "handle") + "</link>")
    parts.append(
        '<joint name="handle_frame" type="fixed"><parent link="link7"/><child link="handle"/>'
        f"{_origin(h7)}</joint>"
    )
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


def two_link_urdf(p: TwoLinkParams = DEFAULT_TWO_LINK) -> str:
    """The seed's planar arm (``two-link-seed-consistent``) as a URDF.

    Both joints turn about −Y, so +θ lifts a link from +X toward +Z; angles are from
    the horizontal and gravity is −Z, as in eq 48.
    """
    ax = '<axis xyz="0 -1 0"/>'

    def link(name: str, m: float, lc: float, i: float, length: float) -> str:
        inertia = np.diag([1e-6, i, i])  # rod along x; only the −Y moment matters
        return (
            f'<link name="{name}">{_inertial(m, np.array([lc, 0.0, 0.0]), inertia)}'
            + _cylinder_between(np.zeros(3), np.array([length, 0.0, 0.0]), 0.04, "frame")
            + _sphere(np.zeros(3), 0.06, "motor")
            + "</link>"
        )

    def joint(k: int, parent: str, x: float) -> str:
        return (
            f'<joint name="J{k + 1}" type="revolute"><parent link="{parent}"/>'
            f'<child link="link{k + 1}"/>{_origin((x, 0.0, 0.0))}{ax}'
            f'<limit lower="{_fmt(p.lower[k])}" upper="{_fmt(p.upper[k])}" '
            f'effort="{_fmt(p.effort_nm[k])}" velocity="{_fmt(p.velocity[k])}"/></joint>'
        )

    return (
        "\n".join(
            [
                '<?xml version="1.0"?>',
                f'<robot name="{escape("two_link_seed")}">',
                _MATERIALS,
                '<link name="world"/>',
                joint(0, "world", 0.0),
                link("link1", p.m1, p.lc1, p.i1, p.l1),
                joint(1, "link1", p.l1),
                link("link2", p.m2, p.lc2, p.i2, p.l2),
                '<link name="handle">' + _sphere(np.zeros(3), 0.05, "handle") + "</link>",
                '<joint name="handle_frame" type="fixed"><parent link="link2"/>'
                f'<child link="handle"/>{_origin((p.l2, 0.0, 0.0))}</joint>',
                "</robot>",
            ]
        )
        + "\n"
    )


def write_default_models() -> list[Path]:
    """Rewrite ``plant/models/*.urdf`` from the default parameters."""
    MODELS_DIR.mkdir(exist_ok=True)
    out = [
        (MODELS_DIR / "ets_marse.urdf", ets_marse_urdf()),
        (MODELS_DIR / "two_link_seed.urdf", two_link_urdf()),
    ]
    for path, text in out:
        path.write_text(text)
    return [p for p, _ in out]


if __name__ == "__main__":  # pragma: no cover
    for path in write_default_models():
        print(path)


def ets_segment_point(p: EtsMarseParams, joint: int, distance: float) -> tuple[Mat, Mat]:
    """A point ``distance`` [m] along link ``joint``'s segment, in that link's frame.

    Returns ``(point (3,), unit direction (3,))`` in the frame of ``link{joint}``
    (1-based), using the proximal point and direction of :func:`ets_link_geometry`.
    Used to hang the human arm's segments on links 3, 5 and 7.
    """
    f = _dh_frames(p)
    prox, u = ets_link_geometry(p)[joint - 1]
    i = joint - 1
    return _to_link(f, i, prox + distance * u), _to_link(f, i, u, True)
