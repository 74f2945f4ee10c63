"""The hardware-installation station as MJCF, generated from the window layout.

Thesis Sec. 3.1.3-3.3 (Figs. 6, 12): two UR5e arms 1 m apart face each other; UR5e-1 carries the
suction tool, UR5e-2 the screwdriver; the casement frame is clamped between them; the ramp, the
hinge track and the operator sit at their final poses on the frame (``mjxassembly.window``), each
with 29 connector sites (Sec. 3.3.3) and one site per screw point; a storage table holds the
hardware before the pick-and-place phase.

Station geometry (world frame: z up, table and clamp plane at z = 0, metres):

* UR5e-1 base at (-0.5, 0, 0), UR5e-2 base at (+0.5, 0, 0); at q = 0 each arm points at the
  other (UR5e-1's DH base frame is turned by pi about z). ``installation_xml(ur1_setback=d)``
  moves UR5e-1 to (-0.5 - d, 0, 0), an option outside the thesis (see there).
* The frame stands upright in the plane x = 0, clamped on its sill: the window plane is the y-z
  plane, the window width runs along y (hinge side at -y), the height along z, the profile depth
  along x with the exterior face towards UR5e-2 (+x). The hardware is screwed onto the sill's
  inner face, which faces up at z = profile width (0.06 m), so the screws point up and both arms
  reach them from above, each from its own side of the frame. Lying the frame flat instead puts
  the screws horizontal at 25-45 mm above the table, where the UR5e wrist (45 mm housings) cannot
  align a tool without dipping below the table. Standing upright midway between the bases
  (``FRAME_X`` = 0), the 850 x 600 window is within reach (tests/test_scenes.py solves the IK):
  the suction cup reaches every connector and screw point with its axis into the surface, the
  bit tip every screw point likewise and every connector with its axis within 45 degrees of the
  surface normal (except the six on the operator's room-side faces, 73 mm beyond the sill and
  facing UR5e-1, which only the cup needs). Straight-on, the screwdriver falls short of the
  room-side connectors (it would have to point back at its own base from behind the frame at table
  height); moving the frame 0.1 m towards UR5e-2 fixes that but puts 5 exterior-side ramp
  connectors 8-9 cm out of the cup's reach, and the cup is the tool that grips.
* A hardware body's frame: x along the sill (world +y), y across the profile towards the room
  side (world -x), z up (the outward normal of the mounting face); its origin is the first
  screw's point on the mounting face.
* Windows that cannot hold their hardware raise ``ValueError``: with the 60 mm profile the
  10" hinge track (to 256.5 mm from the hinge-side jamb) and the ramp (101.6 mm from the
  lock-side jamb) share the sash line only from 500 mm wide, the 13" track from 600 mm; so the
  reversed dyad operator (350-500 mm, Eq. 3-2) appears in the layout but in no scene.
* Storage table on UR5e-1's side at (-0.45, 0.56), top at z = 0.06 (the sill height), so a pick
  and place is a level transfer.

Sites: +z of every connector and screw site is the outward surface normal. A tool is aligned
with a site when its axis points into the surface: the cup's +z (``ur1_tool``) or the bit's +z
(``ur2_tip``) equals the site's -z.

Contacts (contype / conaffinity bits; only these pairs are tested): arm-arm, arm-frame,
arm-hardware and arm-storage, the tools counting as part of their arm. No pair inside one arm (so
no self-collision of adjacent links) and none among frame, hardware and storage. The base and
shoulder geoms, which stay within 0.2 m of their base axis, are tested only against the other
arm's wrist and tool (nothing else reaches them). The clamp jaws are visual (no taller than the
sill, beside it). Every contact is frictionless (condim 1): the task needs contact detection and
non-penetration, and one constraint row per contact keeps the MJX solver small. The hardware are
mocap bodies: contacts with them are detected and push the arm, never the hardware.

Solver, chosen for MJX: ``implicitfast`` (the servo damping is integrated implicitly), timestep
2 ms, Newton with 4 iterations and 8 line-search iterations, pyramidal cones (the MJX default).
The UR5e position servos (kp 2000 / 500 Nm/rad, kv 200 / 20 Nms/rad) with 0.1 kg m^2 armature
are stable at 2 ms.
"""

from __future__ import annotations

import dataclasses
import functools
import numbers
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

from mjxassembly import SCENES_DIR, window

ARM_BASE_X = 0.5
"""Half the distance between the two UR5e bases [m] (thesis 3.3.1: 1 m apart)."""

UR1_SETBACK_MAX = 0.2
"""Largest :func:`installation_xml` ``ur1_setback`` [m], the range measured (RESULTS.md,
eighteenth session). The scripted pick-and-place (``mjxassembly.render``) carries the ramp
from the storage table, which stays in place, up to 0.15 m; at 0.2 m its straight descent to
the grip fails."""

FRAME_X = 0.0
"""x of the window plane (the frame's mid-depth) [m]: midway between the bases (see above)."""

HOME_Q = (0.0, -1.9, 2.1, -1.77, -1.5707963267948966, 0.0)
"""Joint positions of both arms in the ``home`` keyframe [rad]: tool pointing down 0.35 m in
front of the base, clear of the frame and of the other arm."""

UR5E_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
"""Joint (and actuator) names of one UR5e, without the ``ur1_`` / ``ur2_`` prefix."""

N_CONNECTORS = 29
"""Connector sites per hardware (thesis Sec. 3.3.3)."""

# Collision bits (module docstring, "Contacts").
_BIT_UR1, _BIT_UR2, _BIT_FRAME, _BIT_HARDWARE, _BIT_STORAGE = 1, 2, 4, 8, 16
_BIT_UR1_BASE, _BIT_UR2_BASE = 32, 64
_OBSTACLES = _BIT_FRAME | _BIT_HARDWARE | _BIT_STORAGE
_NEAR_BASE_GEOMS = ("base", "shoulder", "shoulder_lift_housing")
"""Geoms that stay within 0.2 m of their base axis: they meet only the other arm's wrist and
tool (its forearm end is 1 m - 0.817 m = 0.18 m from them at full stretch)."""
_DISTAL_GEOMS = ("wrist_1", "wrist_2", "wrist_3", "tool_body", "cup", "driver_plate_col",
                 "driver_body", "extension", "bit")
"""Wrist and tool geoms: the only ones that reach the other arm's base and shoulder."""

CONTACT_GROUPS: dict[str, tuple[str, ...]] = {
    "ur1": ("ur1_",),
    "ur2": ("ur2_",),
    "frame": ("frame_",),
    "ramp": ("ramp_",),
    "hinge_track": ("hinge_track_",),
    "operator": ("operator_",),
    "storage": ("storage_",),
}
"""Geom-name prefixes of the contact groups, for ``physics.make_model(contact_groups=...)``."""

_QUAT_RZ90 = np.array([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])

# Hardware dimensions [m] (body frame: x along the sill, y towards the room, z up).
RAMP_SIZE = (0.036, 0.022, 0.016)
"""Ramp block (x, y, z) [m]: a "cube-shaped" sash-lift ramp (thesis 3.1.4, Fig. 7)."""
TRACK_WIDTH, TRACK_THICKNESS = 0.022, 0.004
"""Hinge track base strip width and thickness [m]."""
TRACK_RAIL = (0.006, 0.012)
"""Hinge track rail (width, height) [m], along the strip's room-side edge."""
TRACK_END_MARGIN = 0.012
"""Strip length beyond the last screw [m]; the strip starts at the hinge-side jamb."""
OPERATOR_PLATE = (0.016, 0.030, 0.008)
"""Operator base plate: (margin beyond the outer screws along x, width, thickness) [m]."""
OPERATOR_HOUSING = (0.044, 0.085, 0.030)
"""Operator gear housing, the stem of the T (x, y, z) [m], out from the plate to the room:
85 mm, so that with the 30 mm plate it projects 100 mm from the screw line (73 mm beyond the
sill's room-side face), like a casement operator's gear box under its crank."""
OPERATOR_STEM = (0.030, 0.024, 0.014)
"""Crank-spline boss on the housing's room-side end (x, y, z) [m]: the operator's highest face
(z 44 mm), where UR5e-1 approaches it (``envs.installation``: the top face's centre), 88 mm
across the profile from the screw line, so the suction tool (r 35 mm) and the screwdriver
(r 22 mm) and the two wrists (r 45 mm each) fit side by side while UR5e-2 drives the screws
beside the housing (76-96 mm from the boss centre for screws 2-5)."""

@dataclasses.dataclass(frozen=True)
class Box:
    """An axis-aligned box in its parent's frame."""

    name: str
    half_size: tuple[float, float, float]
    """Half extents [m]."""
    pos: tuple[float, float, float]
    """Centre [m]."""


@dataclasses.dataclass(frozen=True)
class Hardware:
    """One hardware component: shape, sites and its two poses (final and storage)."""

    name: str
    boxes: tuple[Box, ...]
    """Collision boxes in the body frame."""
    screws: np.ndarray
    """Screw points on the top face, body frame [n_screws, 3] (m)."""
    connectors: np.ndarray
    """Connector points, body frame [29, 3] (m)."""
    connector_normals: np.ndarray
    """Outward unit normal at each connector, body frame [29, 3] (+z of the site)."""
    final_pos: np.ndarray
    """Installed body position, world [3] (m)."""
    final_quat: np.ndarray
    """Installed body orientation, world [4] (w, x, y, z)."""
    storage_pos: np.ndarray
    """Body position on the storage table, world [3] (m)."""
    storage_quat: np.ndarray
    """Body orientation on the storage table, world [4]."""

    def to_world(self, points: np.ndarray, pos=None, quat=None) -> np.ndarray:
        """Body-frame points [n, 3] to world [n, 3] at a pose (default: the final pose)."""
        pos = self.final_pos if pos is None else np.asarray(pos)
        quat = self.final_quat if quat is None else np.asarray(quat)
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, np.asarray(quat, dtype=np.float64))
        return points @ rot.reshape(3, 3).T + pos


@dataclasses.dataclass(frozen=True)
class StationLayout:
    """World geometry of the station for one window configuration (see the module docstring)."""

    width_mm: float
    height_mm: float
    hinge: str
    egress: bool
    frame: window.FrameGeometry
    frame_boxes: tuple[Box, ...]
    """Frame members (sill, head, jambs) in the world frame; they collide with the arms."""
    clamp_boxes: tuple[Box, ...]
    """Clamp jaws in the world frame: visual only (no taller than the sill, beside it)."""
    storage_box: Box
    """Storage table in the world frame."""
    hardware: dict[str, Hardware]
    """Keyed by ``window.HARDWARE`` names, in that order."""


def _sill_to_world(xy_mm: np.ndarray, width_m: float, frame: window.FrameGeometry) -> np.ndarray:
    """Sill coordinates ``(x, y)`` in mm (``mjxassembly.window``) [n, 2] to world points [n, 3]."""
    pw, depth = frame.profile_width_mm / 1000.0, frame.profile_depth_mm / 1000.0
    xy = np.asarray(xy_mm, dtype=np.float64) / 1000.0
    return np.stack([FRAME_X + depth / 2 - xy[:, 1], -width_m / 2 + pw + xy[:, 0],
                     np.full(len(xy), pw)], axis=1)


def _face_points(centre, axis_u, axis_v, n_u, n_v, half_u, half_v):
    """Grid of n_u x n_v points on a face, evenly spaced and inset from its edges. -> [n, 3].

    Along an axis with n points the spacing is 2 * half / (n + 1), a single point is central.
    """
    us = np.linspace(-half_u, half_u, n_u + 2)[1:-1]
    vs = np.linspace(-half_v, half_v, n_v + 2)[1:-1]
    return np.array([np.asarray(centre) + u * np.asarray(axis_u) + v * np.asarray(axis_v)
                     for u in us for v in vs])


_EX, _EY, _EZ = np.eye(3)


def _box_faces(box: Box, faces: dict[str, tuple[int, int]]):
    """Connector points and normals on the named faces (``"+x"``, ..., ``"+z"``) of a box.

    ``faces`` maps a face to its grid (n_u, n_v); u, v are the face's two in-plane box axes in
    x, y, z order. Returns points [n, 3] and normals [n, 3].
    """
    half, centre = np.asarray(box.half_size), np.asarray(box.pos)
    points, normals = [], []
    for face, (n_u, n_v) in faces.items():
        sign, axis = (1.0 if face[0] == "+" else -1.0), "xyz".index(face[1])
        normal = np.eye(3)[axis] * sign
        u_axis, v_axis = [a for a in range(3) if a != axis]
        grid = _face_points(centre + normal * half[axis], np.eye(3)[u_axis], np.eye(3)[v_axis],
                            n_u, n_v, half[u_axis], half[v_axis])
        points.append(grid)
        normals.append(np.tile(normal, (len(grid), 1)))
    return np.concatenate(points), np.concatenate(normals)


def _ramp(screw0_world, storage_pos) -> Hardware:
    sx, sy, sz = RAMP_SIZE
    block = Box("ramp_block", (sx / 2, sy / 2, sz / 2), (0.0, 0.0, sz / 2))
    # 9 on the top, 5 on each of the four sides: 9 + 4 * 5 = 29.
    points, normals = _box_faces(block, {"+z": (3, 3), "+x": (5, 1), "-x": (5, 1),
                                         "+y": (5, 1), "-y": (5, 1)})
    return Hardware("ramp", (block,), np.array([[0.0, 0.0, sz]]), points, normals,
                    screw0_world, _QUAT_RZ90, storage_pos, _QUAT_RZ90)


def _hinge_track(screws_x: np.ndarray, screw0_world, storage_pos) -> Hardware:
    start, end = -screws_x[0], screws_x[-1] - screws_x[0] + TRACK_END_MARGIN
    rail_w, rail_h = TRACK_RAIL
    length, mid = end - start, (start + end) / 2
    strip = Box("hinge_track_strip", (length / 2, TRACK_WIDTH / 2, TRACK_THICKNESS / 2),
                (mid, 0.0, TRACK_THICKNESS / 2))
    rail = Box("hinge_track_rail", (length / 2, rail_w / 2, rail_h / 2),
               (mid, TRACK_WIDTH / 2 - rail_w / 2, rail_h / 2))
    # The strip's top beside the rail (10), the rail's top (10), the room-side face of rail and
    # strip (9): 10 + 10 + 9 = 29.
    free_w = TRACK_WIDTH - rail_w
    strip_top = Box("", (length / 2, free_w / 2, TRACK_THICKNESS / 2),
                    (mid, -TRACK_WIDTH / 2 + free_w / 2, TRACK_THICKNESS / 2))
    p1, n1 = _box_faces(strip_top, {"+z": (10, 1)})
    p2, n2 = _box_faces(rail, {"+z": (10, 1), "+y": (9, 1)})
    screws = np.stack([screws_x - screws_x[0], np.zeros_like(screws_x),
                       np.full_like(screws_x, TRACK_THICKNESS)], axis=1)
    return Hardware("hinge_track", (strip, rail), screws, np.concatenate([p1, p2]),
                    np.concatenate([n1, n2]), screw0_world, _QUAT_RZ90, storage_pos,
                    np.array([1.0, 0.0, 0.0, 0.0]))


def _operator(screws_x: np.ndarray, screw0_world, storage_pos) -> Hardware:
    margin, plate_w, plate_t = OPERATOR_PLATE
    hx, hy, hz = OPERATOR_HOUSING
    bx, by, bz = OPERATOR_STEM
    span = screws_x[-1] - screws_x[0]
    plate = Box("operator_plate", ((span + 2 * margin) / 2, plate_w / 2, plate_t / 2),
                (span / 2, 0.0, plate_t / 2))
    housing = Box("operator_housing", (hx / 2, hy / 2, hz / 2),
                  (span / 2, plate_w / 2 + hy / 2, hz / 2))
    stem = Box("operator_stem", (bx / 2, by / 2, bz / 2),
               (span / 2, plate_w / 2 + hy - by / 2, hz + bz / 2))
    # The housing's top not under the boss, for its connectors.
    free = hy - by
    housing_top = Box("", (hx / 2, free / 2, hz / 2), (span / 2, plate_w / 2 + free / 2, hz / 2))
    # Spread over the whole part: the plate's top in two rows of 4 (8), the free housing top
    # 3 x 2 (6), its room-side face 3 x 1 (3) and end faces 2 x 1 (4), the boss's top 3 x 1
    # (3), room-side face 3 x 1 (3) and end faces 1 x 1 (2): 8 + 6 + 3 + 4 + 3 + 3 + 2 = 29.
    p1, n1 = _box_faces(plate, {"+z": (4, 2)})
    p2, n2 = _box_faces(housing_top, {"+z": (3, 2)})
    p3, n3 = _box_faces(housing, {"+y": (3, 1), "+x": (2, 1), "-x": (2, 1)})
    p4, n4 = _box_faces(stem, {"+z": (3, 1), "+y": (3, 1), "+x": (1, 1), "-x": (1, 1)})
    screws = np.stack([screws_x - screws_x[0], np.zeros_like(screws_x),
                       np.full_like(screws_x, plate_t)], axis=1)
    return Hardware("operator", (plate, housing, stem), screws,
                    np.concatenate([p1, p2, p3, p4]), np.concatenate([n1, n2, n3, n4]),
                    screw0_world, _QUAT_RZ90, storage_pos, _QUAT_RZ90)


def _footprints(hw: Hardware) -> np.ndarray:
    """World x-y extents of each box of a hardware at its final pose, [n_boxes, 2, 2] (m):
    ``[box, (min, max), (x, y)]``."""
    signs = np.array([[sx, sy, 0.0] for sx in (-1, 1) for sy in (-1, 1)])
    extents = []
    for box in hw.boxes:
        corners = hw.to_world(np.array(box.pos) + np.array(box.half_size) * signs)[:, :2]
        extents.append([corners.min(axis=0), corners.max(axis=0)])
    return np.array(extents)


def station_layout(width_mm: float = 850.0, height_mm: float = 600.0,
                   hinge: str = "10in_standard", egress: bool = False,
                   frame: window.FrameGeometry = window.DEFAULT_FRAME) -> StationLayout:
    """World geometry of the station for one window (see the module docstring).

    Raises ``ValueError`` for windows outside ``mjxassembly.window``'s ranges and when a
    hardware leaves the sill or two hardware in the same band of the sill overlap (narrow
    windows with long hinge tracks).
    """
    layout = window.hardware_layout(width_mm, height_mm, hinge, egress, frame)
    width, height = float(width_mm) / 1000.0, float(height_mm) / 1000.0
    pw, depth = frame.profile_width_mm / 1000.0, frame.profile_depth_mm / 1000.0
    inner = width - 2 * pw
    clamp_half = (0.02, 0.02, pw / 2)
    frame_boxes = (
        Box("frame_sill", (depth / 2, width / 2, pw / 2), (FRAME_X, 0.0, pw / 2)),
        Box("frame_head", (depth / 2, width / 2, pw / 2), (FRAME_X, 0.0, height - pw / 2)),
        Box("frame_jamb_hinge", (depth / 2, pw / 2, (height - 2 * pw) / 2),
            (FRAME_X, -width / 2 + pw / 2, height / 2)),
        Box("frame_jamb_lock", (depth / 2, pw / 2, (height - 2 * pw) / 2),
            (FRAME_X, width / 2 - pw / 2, height / 2)),
    )
    clamp_boxes = tuple(
        # Clamp jaws against both faces of the sill, under the jambs.
        Box(f"frame_clamp_{2 * i + j}", clamp_half,
            (FRAME_X + sx * (depth / 2 + clamp_half[0]), sy * (width / 2 - pw / 2), clamp_half[2]))
        for i, sy in enumerate((-1.0, 1.0)) for j, sx in enumerate((-1.0, 1.0))
    )
    storage = Box("storage_table", (0.18, 0.13, 0.03), (-0.45, 0.56, 0.03))
    top = storage.pos[2] + storage.half_size[2]
    world = {name: _sill_to_world(xy, width, frame) for name, xy in layout.items()}
    hardware = {
        "ramp": _ramp(world["ramp"][0], np.array([-0.54, 0.47, top])),
        "hinge_track": _hinge_track(layout["hinge_track"][:, 0] / 1000.0, world["hinge_track"][0],
                                    np.array([-0.585, 0.63, top])),
        "operator": _operator(layout["operator"][:, 0] / 1000.0, world["operator"][0],
                              np.array([-0.36, 0.46, top])),
    }
    sill_lo, sill_hi = -inner / 2, inner / 2
    footprints = {name: _footprints(hw) for name, hw in hardware.items()}
    for name, boxes in footprints.items():
        lo, hi = boxes[:, 0, 1].min(), boxes[:, 1, 1].max()
        if lo < sill_lo - 1e-9 or hi > sill_hi + 1e-9:
            raise ValueError(f"the {name} spans y = {lo:.4f}..{hi:.4f} m, beyond the sill's "
                             f"inner face ({sill_lo:.4f}..{sill_hi:.4f} m) of a {width_mm:g} mm "
                             f"window with the {hinge} hinge; use a wider window")
    names = list(footprints)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            for box_a in footprints[a]:
                for box_b in footprints[b]:
                    if np.all(box_a[0] < box_b[1]) and np.all(box_b[0] < box_a[1]):
                        raise ValueError(
                            f"the {a} and the {b} overlap on the sill of a {width_mm:g} mm "
                            f"window with the {hinge} hinge (y = {box_a[0, 1]:.4f}..."
                            f"{box_a[1, 1]:.4f} m and {box_b[0, 1]:.4f}..{box_b[1, 1]:.4f} m); "
                            f"use a wider window or a shorter hinge")
    return StationLayout(float(width_mm), float(height_mm), hinge, bool(egress), frame,
                         frame_boxes, clamp_boxes, storage, hardware)


def _quat(vec_from, vec_to) -> np.ndarray:
    """Shortest-arc quaternion rotating unit vector ``vec_from`` onto ``vec_to``."""
    quat = np.empty(4)
    cross = np.cross(vec_from, vec_to)
    dot = float(np.dot(vec_from, vec_to))
    if dot < -1 + 1e-12:  # opposite: half turn about any perpendicular axis
        axis = np.cross(vec_from, _EX if abs(vec_from[0]) < 0.9 else _EY)
        return np.concatenate([[0.0], axis / np.linalg.norm(axis)])
    quat[0], quat[1:] = 1.0 + dot, cross
    return quat / np.linalg.norm(quat)


def _fmt(values) -> str:
    """Space-separated numbers at full double precision (``-0`` written as ``0``)."""
    return " ".join(f"{float(v) + 0.0:.12g}" for v in np.atleast_1d(values))


def _prefix_tree(element: ET.Element, prefix: str) -> None:
    """Prefix every name and reference (class, childclass, joint) in a subtree, in place."""
    for el in element.iter():
        for attr in ("name", "class", "childclass", "joint"):
            if attr in el.attrib:
                el.set(attr, prefix + el.get(attr))


def _set_collision_bits(body: ET.Element, prefix: str) -> None:
    """Collision bits and condim of one arm's geoms (module docstring, "Contacts").

    Geoms written with contype="0" conaffinity="0" stay visual.
    """
    if prefix == "ur1_":
        own, other, own_base, other_base = _BIT_UR1, _BIT_UR2, _BIT_UR1_BASE, _BIT_UR2_BASE
    else:
        own, other, own_base, other_base = _BIT_UR2, _BIT_UR1, _BIT_UR2_BASE, _BIT_UR1_BASE
    for geom in body.iter("geom"):
        if geom.get("contype") == "0" and geom.get("conaffinity") == "0":
            continue
        short = geom.get("name")[len(prefix):]
        if short in _NEAR_BASE_GEOMS:
            contype, conaffinity = own_base, 0
        else:
            contype = own
            conaffinity = other | _OBSTACLES | (other_base if short in _DISTAL_GEOMS else 0)
        geom.set("contype", str(contype))
        geom.set("conaffinity", str(conaffinity))
        geom.set("condim", "1")


def _arm(prefix: str, base_pos, base_quat, tool: str):
    """One UR5e with its tool, from scenes/ur5e.xml and scenes/<tool>.xml, names prefixed.

    Returns (default classes [list], base body, actuators [list]).
    """
    arm = ET.parse(SCENES_DIR / "ur5e.xml").getroot()
    tool_root = ET.parse(SCENES_DIR / f"{tool}.xml").getroot()
    defaults = list(arm.find("default")) + list(tool_root.find("default"))
    body = arm.find("worldbody/body")
    tool_body = tool_root.find("worldbody/body")
    actuators = list(arm.find("actuator"))
    for element in defaults + [body, tool_body] + actuators:
        _prefix_tree(element, prefix)
    # The tool's root frame is the flange site.
    flange_body = next(b for b in body.iter("body")
                       if b.find(f"site[@name='{prefix}flange']") is not None)
    flange = flange_body.find(f"site[@name='{prefix}flange']")
    for attr in ("pos", "quat"):
        if attr in flange.attrib:
            tool_body.set(attr, flange.get(attr))
    flange_body.append(tool_body)
    body.set("pos", _fmt(base_pos))
    body.set("quat", _fmt(base_quat))
    _set_collision_bits(body, prefix)
    return defaults, body, actuators


def _box(parent: ET.Element, box: Box, bit: int, rgba) -> None:
    ET.SubElement(parent, "geom", name=box.name, type="box", size=_fmt(box.half_size),
                  pos=_fmt(box.pos), contype=str(bit), conaffinity="0", condim="1",
                  rgba=_fmt(rgba))


_RGBA = {"ramp": (0.85, 0.35, 0.2, 1), "hinge_track": (0.7, 0.7, 0.72, 1),
         "operator": (0.25, 0.25, 0.28, 1)}


def _build_xml(layout: StationLayout, ur1_setback: float = 0.0) -> str:
    root = ET.Element("mujoco", model="installation")
    setback = f", ur1_setback={ur1_setback:g}" if ur1_setback else ""
    root.append(ET.Comment(
        f" Generated by mjxassembly.scene.installation_xml({layout.width_mm:g}, "
        f"{layout.height_mm:g}, {layout.hinge!r}, {layout.egress}{setback}); do not edit. "))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", timestep="0.002", integrator="implicitfast", iterations="4",
                  ls_iterations="8")
    ET.SubElement(root, "statistic", center="0 0 0.3", extent="1.5")
    default = ET.SubElement(root, "default")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", name="top", pos="0 0 3", dir="0 0 -1", directional="true")
    ET.SubElement(world, "geom", name="floor", type="plane", size="2 2 0.05", contype="0",
                  conaffinity="0", rgba="0.8 0.8 0.8 1")
    actuator = ET.Element("actuator")
    for prefix, x, quat, tool in (("ur1_", -ARM_BASE_X - ur1_setback, (0, 0, 0, 1), "suction_tool"),
                                  ("ur2_", ARM_BASE_X, (1, 0, 0, 0), "screwdriver")):
        classes, body, actuators = _arm(prefix, (x, 0, 0), quat, tool)
        default.extend(classes)
        world.append(body)
        actuator.extend(actuators)

    for box in layout.frame_boxes:
        _box(world, box, _BIT_FRAME, (0.95, 0.95, 0.92, 1))
    for box in layout.clamp_boxes:
        _box(world, box, 0, (0.3, 0.3, 0.35, 1))
    _box(world, layout.storage_box, _BIT_STORAGE, (0.55, 0.4, 0.25, 1))

    for name, hw in layout.hardware.items():
        body = ET.SubElement(world, "body", name=name, mocap="true", pos=_fmt(hw.final_pos),
                             quat=_fmt(hw.final_quat))
        for box in hw.boxes:
            _box(body, box, _BIT_HARDWARE, _RGBA[name])
        for i, (point, normal) in enumerate(zip(hw.connectors, hw.connector_normals)):
            ET.SubElement(body, "site", name=f"{name}_c{i:02d}", pos=_fmt(point),
                          quat=_fmt(_quat(_EZ, normal)), size="0.003", rgba="0 0.6 1 0.8",
                          group="4")
        for i, point in enumerate(hw.screws):
            ET.SubElement(body, "site", name=f"{name}_s{i}", pos=_fmt(point), size="0.004",
                          rgba="1 0.8 0 1", group="4")

    root.append(actuator)
    home = np.concatenate([HOME_Q, HOME_Q])
    keyframe = ET.SubElement(root, "keyframe")
    ET.SubElement(keyframe, "key", name="home", qpos=_fmt(home), ctrl=_fmt(home),
                  mpos=_fmt(np.concatenate([hw.final_pos for hw in layout.hardware.values()])),
                  mquat=_fmt(np.concatenate([hw.final_quat for hw in layout.hardware.values()])))
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"


def installation_xml(width_mm: float = 850.0, height_mm: float = 600.0,
                     hinge: str = "10in_standard", egress: bool = False,
                     ur1_setback: float = 0.0) -> str:
    """MJCF of the installation station for one window (see the module docstring).

    The first four arguments are those of ``mjxassembly.window.hardware_layout``.
    ``ur1_setback`` (m, 0 to `UR1_SETBACK_MAX`) moves UR5e-1's base that far away from the
    frame along the station axis (to x = -0.5 - setback); 0 is the thesis's station, the bases
    1 m apart (Sec. 3.3.1). Not the thesis: with the bases 1 m apart UR5e-1 grips the ramp with
    its elbow folded to 2.2-2.3 rad, and Task 1's last stage drives it into its elbow/shoulder
    singularity in a few percent of episodes; 0.15 m back removed most of those endings of the
    scripted approach (RESULTS.md, eighteenth session). UR5e-2, the frame and the storage
    table stay where they are. The returned XML is self-contained (the UR5e and tool includes
    are inlined) and loads with ``mujoco.MjModel.from_xml_string``.
    """
    ur1_setback = check_ur1_setback(ur1_setback)
    return _build_xml(station_layout(width_mm, height_mm, hinge, egress), ur1_setback)


def check_ur1_setback(value) -> float:
    """``value`` as a float if it is a valid ``ur1_setback`` (a number, 0 to `UR1_SETBACK_MAX`
    m); else a ValueError naming the range. Shared by the scene and ``InstallationConfig``."""
    if not (isinstance(value, numbers.Real) and 0.0 <= value <= UR1_SETBACK_MAX):
        raise ValueError(f"ur1_setback must lie in 0-{UR1_SETBACK_MAX:g} m (UR5e-1's base moved "
                         f"away from the frame), got {value!r}")
    return float(value)


@functools.lru_cache(maxsize=16)
def _cached_xml(width_mm, height_mm, hinge, egress, ur1_setback):
    return installation_xml(width_mm, height_mm, hinge, egress, ur1_setback)


def load_installation(width_mm: float = 850.0, height_mm: float = 600.0,
                      hinge: str = "10in_standard", egress: bool = False,
                      ur1_setback: float = 0.0) -> mujoco.MjModel:
    """Compiled installation station (``installation_xml`` loaded from its XML text)."""
    return mujoco.MjModel.from_xml_string(
        _cached_xml(float(width_mm), float(height_mm), hinge, bool(egress), float(ur1_setback)))


@dataclasses.dataclass(frozen=True)
class InstallationIds:
    """MuJoCo indices of the installation scene, resolved once from a model.

    Arrays are numpy int arrays; hardware-indexed fields follow ``window.HARDWARE`` order
    (ramp, hinge track, operator).
    """

    ur1_qpos: np.ndarray
    """qpos addresses of UR5e-1's joints [6]."""
    ur2_qpos: np.ndarray
    """qpos addresses of UR5e-2's joints [6]."""
    ur1_dof: np.ndarray
    """dof addresses of UR5e-1's joints [6]."""
    ur2_dof: np.ndarray
    """dof addresses of UR5e-2's joints [6]."""
    ur1_actuators: np.ndarray
    """Actuator ids of UR5e-1 [6]."""
    ur2_actuators: np.ndarray
    """Actuator ids of UR5e-2 [6]."""
    ur1_tool: int
    """Site id of the suction cup face centre."""
    ur2_tip: int
    """Site id of the screwdriver bit tip."""
    ur2_plate: int
    """Site id of the screwdriver connection plate centre."""
    ur1_joint_sites: np.ndarray
    """Site ids of UR5e-1's joint centres [6]."""
    ur2_joint_sites: np.ndarray
    """Site ids of UR5e-2's joint centres [6]."""
    hardware_mocap: np.ndarray
    """Mocap index of each hardware body [3]."""
    connectors: np.ndarray
    """Connector site ids [3, 29]."""
    screws: tuple[np.ndarray, ...]
    """Screw site ids per hardware (lengths 1, 3 or 4, 6)."""

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "InstallationIds":
        def joints(prefix):
            ids = [model.joint(prefix + name).id for name in UR5E_JOINTS]
            return model.jnt_qposadr[ids].copy(), model.jnt_dofadr[ids].copy()

        def sites(names):
            return np.array([model.site(name).id for name in names])

        def n_screws(name):
            n = 0
            while mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"{name}_s{n}") >= 0:
                n += 1
            return n

        (q1, d1), (q2, d2) = joints("ur1_"), joints("ur2_")
        return cls(
            ur1_qpos=q1, ur2_qpos=q2, ur1_dof=d1, ur2_dof=d2,
            ur1_actuators=np.array([model.actuator("ur1_" + n).id for n in UR5E_JOINTS]),
            ur2_actuators=np.array([model.actuator("ur2_" + n).id for n in UR5E_JOINTS]),
            ur1_tool=model.site("ur1_tool").id, ur2_tip=model.site("ur2_tip").id,
            ur2_plate=model.site("ur2_plate").id,
            ur1_joint_sites=sites([f"ur1_j{i}" for i in range(1, 7)]),
            ur2_joint_sites=sites([f"ur2_j{i}" for i in range(1, 7)]),
            hardware_mocap=np.array([model.body_mocapid[model.body(n).id]
                                     for n in window.HARDWARE]),
            connectors=np.array([sites([f"{n}_c{i:02d}" for i in range(N_CONNECTORS)])
                                 for n in window.HARDWARE]),
            screws=tuple(sites([f"{n}_s{i}" for i in range(n_screws(n))])
                         for n in window.HARDWARE),
        )
