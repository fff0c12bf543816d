"""One arm in a viser scene: the measured arm, its ghost at the reference, the handle's
trail and joint-limit markers, posed by Pinocchio kinematics.

The drawing comes from the same URDF text Pinocchio reads (``Robot.urdf``, emitted by
``plant.urdf`` and fitted to the patient by ``plant.load_robot``): :func:`urdf_visuals`
reads each link's primitive visuals (spheres, cylinders, boxes). All the visuals of
one shape become **one batched mesh** (a unit mesh scaled per instance), so posing a
whole arm is one forward-kinematics pass (``Robot.link_placements``) and, per shape,
one update of ``batched_positions``/``batched_wxyzs``, all inside one
``server.atomic()``. ``architecture.md`` measured ``ViserUrdf.update_cfg`` at
~1.5–1.9 ms per update for 7 links against ~0.15 ms for this; ``app/bench.py``'s
``viewer`` section measures :meth:`ArmScene.update` on this machine.

Scene nodes (names are the contract the tests and the browser tests use):

- ``/arm/sphere``, ``/arm/cylinder``, ``/arm/box``: the measured arm (URDF colours);
- ``/ghost/...``: the same shapes at the reference, translucent blue (when asked for);
- ``/trail``: line segments through the last ``trail_len`` handle positions [m];
- ``/limits/J1`` … ``/limits/J7``: a red sphere on joint *i*, visible only while the
  measured ``q[i]`` is within ``margin_rad`` of the limits given (the session's range of
  motion inside the device's), hidden otherwise.

A scene belongs to one thread (Pinocchio's ``data`` is not shared): build and update it
from the same thread.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections import deque
from dataclasses import dataclass
from typing import Literal, cast

import numpy as np
import numpy.typing as npt
import trimesh.creation
import viser
import viser.transforms as vtf

from plant import Robot

__all__ = ["LIMIT_MARGIN_RAD", "ArmScene", "Visual", "near_limit", "urdf_reach", "urdf_visuals"]

Vec = npt.NDArray[np.float64]
Mat = npt.NDArray[np.float64]
Shape = Literal["sphere", "cylinder", "box"]
SHAPES: tuple[Shape, ...] = ("sphere", "cylinder", "box")
LIMIT_MARGIN_RAD = math.radians(5.0)
GHOST_RGB = (70, 150, 255)
GHOST_OPACITY = 0.35
LIMIT_RGB = (230, 40, 40)
TRAIL_RGB = (240, 140, 30)
_DEFAULT_RGB = (150, 155, 165)


@dataclass(frozen=True)
class Visual:
    """One primitive visual of a link: ``scale`` (3,) [m] of the unit shape (sphere:
    radius ×3; cylinder: radius, radius, length; box: its sizes), placed at
    ``position`` (3,) [m] / ``rotation`` (3, 3) in the link's frame; colour 0–255."""

    link: str
    shape: Shape
    scale: tuple[float, ...]
    position: tuple[float, ...]
    rotation: tuple[tuple[float, ...], ...]
    rgb: tuple[int, int, int]


def _floats(text: str | None, n: int, what: str) -> tuple[float, ...]:
    values = tuple(float(v) for v in (text or " ".join(["0"] * n)).split())
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise ValueError(f"URDF {what}: expected {n} finite numbers, got {text!r}")
    return values


def _rpy_matrix(r: float, p: float, y: float) -> Mat:
    """URDF roll-pitch-yaw: ``Rz(y) Ry(p) Rx(r)``."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def urdf_visuals(urdf: str) -> list[Visual]:
    """The primitive visuals of every link of ``urdf`` (meshes are not supported: the
    project's URDFs have none). Raises ``ValueError`` on a visual it cannot draw."""
    root = ET.fromstring(urdf)
    colours: dict[str, tuple[int, int, int]] = {}
    for mat in root.iter("material"):
        colour = mat.find("color")
        if mat.get("name") and colour is not None:
            rgba = _floats(colour.get("rgba"), 4, f"material {mat.get('name')} rgba")
            colours[str(mat.get("name"))] = (
                round(255 * rgba[0]),
                round(255 * rgba[1]),
                round(255 * rgba[2]),
            )
    out: list[Visual] = []
    for link in root.findall("link"):
        name = str(link.get("name"))
        for vis in link.findall("visual"):
            origin = vis.find("origin")
            xyz = _floats(origin.get("xyz") if origin is not None else None, 3, f"{name} xyz")
            rpy = _floats(origin.get("rpy") if origin is not None else None, 3, f"{name} rpy")
            geom = vis.find("geometry")
            shape_el = geom[0] if geom is not None and len(geom) else None
            if shape_el is None or shape_el.tag not in SHAPES:
                tag = None if shape_el is None else shape_el.tag
                raise ValueError(f"URDF link {name}: cannot draw a {tag!r} visual")
            shape = cast(Shape, shape_el.tag)
            if shape == "sphere":
                r = _floats(shape_el.get("radius"), 1, f"{name} sphere radius")[0]
                scale = (r, r, r)
            elif shape == "cylinder":
                r = _floats(shape_el.get("radius"), 1, f"{name} cylinder radius")[0]
                length = _floats(shape_el.get("length"), 1, f"{name} cylinder length")[0]
                scale = (r, r, length)
            else:
                sx, sy, sz = _floats(shape_el.get("size"), 3, f"{name} box size")
                scale = (sx, sy, sz)
            mat_el = vis.find("material")
            rgb = colours.get(str(mat_el.get("name")) if mat_el is not None else "", _DEFAULT_RGB)
            rot = _rpy_matrix(*rpy)
            out.append(
                Visual(
                    name, shape, scale, xyz, tuple(tuple(float(x) for x in row) for row in rot), rgb
                )
            )
    return out


def urdf_reach(robot: Robot) -> float:
    """The arm's length [m]: shoulder to handle, outstretched (q = 0)."""
    return float(np.linalg.norm(robot.fk(np.zeros(robot.n), "handle")))


def near_limit(
    q: Vec, lower: Vec, upper: Vec, margin: float = LIMIT_MARGIN_RAD
) -> npt.NDArray[np.bool_]:
    """Per joint (n,): ``q`` [rad] within ``margin`` [rad] of ``lower``/``upper`` (or past)."""
    q = np.asarray(q, dtype=float)
    return np.asarray((q <= lower + margin) | (q >= upper - margin))


def _unit_mesh(shape: Shape) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32]]:
    if shape == "sphere":
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    elif shape == "cylinder":
        m = trimesh.creation.cylinder(radius=1.0, height=1.0, sections=20)
    else:
        m = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    return np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32)


class _Body:
    """One drawn copy of the arm (measured or ghost): one batched mesh per shape."""

    def __init__(
        self,
        server: viser.ViserServer,
        root: str,
        robot: Robot,
        visuals: list[Visual],
        rgb: tuple[int, int, int] | None,
        opacity: float | None,
    ) -> None:
        links = [name for name, _, _ in robot.link_placements(np.zeros(robot.n))]
        self.index = {name: i for i, name in enumerate(links)}
        self.groups: list[tuple[viser.BatchedMeshHandle, npt.NDArray[np.intp], Mat, Mat]] = []
        for shape in SHAPES:
            vs = [v for v in visuals if v.shape == shape]
            if not vs:
                continue
            missing = sorted({v.link for v in vs} - set(self.index))
            if missing:
                raise ValueError(f"URDF visuals on links Pinocchio does not know: {missing}")
            verts, faces = _unit_mesh(shape)
            link_ix = np.array([self.index[v.link] for v in vs], dtype=np.intp)
            pos = np.array([v.position for v in vs], dtype=float)  # (k, 3) in the link
            rot = np.array([v.rotation for v in vs], dtype=float)  # (k, 3, 3)
            colours = np.array([rgb or v.rgb for v in vs], dtype=np.uint8)
            handle = server.scene.add_batched_meshes_simple(
                f"{root}/{shape}",
                verts,
                faces,
                batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (len(vs), 1)),
                batched_positions=np.zeros((len(vs), 3)),
                batched_scales=np.array([v.scale for v in vs], dtype=float),
                batched_colors=colours,
                opacity=opacity,
                lod="off",
                cast_shadow=False,
                receive_shadow=False,
            )
            self.groups.append((handle, link_ix, pos, rot))

    def pose(self, placements: tuple[Mat, Mat]) -> None:
        """Place every visual: ``placements`` = link positions (L, 3), rotations (L, 3, 3)."""
        lp, lr = placements
        for handle, ix, pos, rot in self.groups:
            r_link = lr[ix]
            handle.batched_positions = lp[ix] + np.einsum("kij,kj->ki", r_link, pos)
            handle.batched_wxyzs = vtf.SO3.from_matrix(r_link @ rot).wxyz


def _placements(robot: Robot, q: Vec) -> tuple[Mat, Mat]:
    frames = robot.link_placements(q)
    return np.array([p for _, p, _ in frames]), np.array([r for _, _, r in frames])


class ArmScene:
    """The measured arm, optionally its ghost, the handle trail and the limit markers.

    ``lower``/``upper`` (n,) [rad]: the limits the markers watch (the session's range of
    motion inside the device's; the device's for a preview). ``trail_len``: handle
    positions kept (at 30 Hz, 300 is 10 s).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        robot: Robot,
        lower: Vec,
        upper: Vec,
        *,
        ghost: bool = True,
        trail_len: int = 300,
        margin_rad: float = LIMIT_MARGIN_RAD,
    ) -> None:
        n = robot.n
        self.lower = np.asarray(lower, dtype=float).reshape(-1)
        self.upper = np.asarray(upper, dtype=float).reshape(-1)
        if self.lower.shape != (n,) or self.upper.shape != (n,):
            raise ValueError(
                f"limits must be ({n},) [rad], got {self.lower.shape}/{self.upper.shape}"
            )
        if trail_len < 2:
            raise ValueError(f"trail_len must be at least 2, got {trail_len}")
        if not (0.0 <= margin_rad < math.pi):
            raise ValueError(f"margin_rad must be in [0, π), got {margin_rad}")
        self.server, self.robot, self.margin = server, robot, float(margin_rad)
        visuals = urdf_visuals(robot.urdf)
        self.arm = _Body(server, "/arm", robot, visuals, None, None)
        self.ghost = (
            _Body(server, "/ghost", robot, visuals, GHOST_RGB, GHOST_OPACITY) if ghost else None
        )
        self._joint_links = np.array([self.arm.index[f"link{i + 1}"] for i in range(n)])
        self.trail_points: deque[Vec] = deque(maxlen=trail_len)
        self.trail = server.scene.add_line_segments(
            "/trail", np.zeros((1, 2, 3)), TRAIL_RGB, thickness=0.006, visible=False
        )
        self.markers = [
            server.scene.add_icosphere(
                f"/limits/J{i + 1}", radius=0.06, color=LIMIT_RGB, opacity=0.7, visible=False
            )
            for i in range(n)
        ]
        self.q = np.zeros(n)
        self._frame_camera(urdf_reach(robot))

    def _frame_camera(self, reach: float) -> None:
        """Start every client's camera on the arm: in front of and beside the shoulder
        (the base frame's origin), ``reach`` [m] being the arm's length."""
        cam = self.server.initial_camera
        cam.look_at = (0.45 * reach, 0.0, -0.35 * reach)
        cam.position = (1.6 * reach, -2.2 * reach, 0.5 * reach)
        cam.up = (0.0, 0.0, 1.0)

    def update(self, q: Vec, q_ref: Vec | None = None, handle_path: Vec | None = None) -> None:
        """Pose the arm at ``q`` (n,) [rad] and the ghost at ``q_ref`` (n,) [rad]; add the
        handle positions of ``handle_path`` (k, 3) [m] (default: the handle at ``q``) to
        the trail; show the markers of joints near a limit. One ``atomic()`` batch."""
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.robot.n,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q must be ({self.robot.n},) finite [rad], got {q}")
        self.q = q
        arm = _placements(self.robot, q)
        ghost = None
        if self.ghost is not None and q_ref is not None:
            q_ref = np.asarray(q_ref, dtype=float).reshape(-1)
            if q_ref.shape == q.shape and np.all(np.isfinite(q_ref)):
                ghost = _placements(self.robot, q_ref)
        if handle_path is None:
            handle_path = self.robot.fk(q, "handle")[None, :]
        added = np.asarray(handle_path, dtype=float).reshape(-1, 3)
        self.trail_points.extend(added)
        near = near_limit(q, self.lower, self.upper, self.margin)
        with self.server.atomic():
            self.arm.pose(arm)
            if ghost is not None and self.ghost is not None:
                self.ghost.pose(ghost)
            if len(added) and len(self.trail_points) >= 2:  # resent only when it grew
                pts = np.array(self.trail_points)
                self.trail.points = np.stack([pts[:-1], pts[1:]], axis=1)
                self.trail.visible = True
            for i, marker in enumerate(self.markers):
                if near[i]:
                    marker.position = arm[0][self._joint_links[i]]
                if marker.visible != bool(near[i]):
                    marker.visible = bool(near[i])

    def clear_trail(self) -> None:
        self.trail_points.clear()
        self.trail.visible = False
