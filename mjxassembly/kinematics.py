"""Kinematics of serial arms as pure JAX functions (thesis Sec. 3.3.2).

The thesis drives both UR5e arms with forward kinematics (FK), inverse kinematics (IK), two
motion types (point-to-point PTP and straight-line LIN, Fig. 13) and velocity control, where an
action is a Cartesian twist ``[Vx, Vy, Vz, Rx, Ry, Rz]`` (Eq. 3-8) that the IK turns into joint
motion; "one of the manipulator end-effectors gives no IK solution" ends an episode
(Sec. 3.4.5). This module provides those pieces for any chain of hinge joints in a MuJoCo model
(the UR5e and the Panda):

* :class:`Chain` -- the chain from the world to a site, extracted once from an ``MjModel``.
* :func:`fk`, :func:`jacobian`, :func:`fk_jacobian` -- site pose and geometric Jacobian,
  equal to MuJoCo's ``site_xpos`` / ``site_xmat`` and ``mj_jacSite``.
* :func:`velocity_ik` -- damped least squares with explicit failure criteria
  (:class:`IKFailure`).
* :func:`solve_ik`, :func:`solve_ik_multistart` -- iterative position (and orientation) IK
  with a bounded loop, from one or several starts; :func:`solve_ik_steps` -- a few of its
  iterations, to spread a solve over calls.
* :func:`ptp`, :func:`lin`, :func:`min_duration` -- the two motion generators.

Every function works on one robot configuration (no batch axes) and is jit- and vmap-safe:
``jax.vmap(functools.partial(fk, chain))(qs)`` evaluates a batch. Frames follow MuJoCo: world
coordinates, z up, rotation matrices map site to world coordinates; rotation conventions are in
:mod:`mjxassembly.spatial`.

Precision: the chain's constants are folded in float64 when it is built; the JAX functions run
in the dtype of ``q`` (float32 unless x64 is enabled). In float32, FK and Jacobian agree with
MuJoCo's float64 results to about 1e-6 (tests require 1e-5).
"""

import dataclasses
import enum
import functools
from typing import Literal

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

from mjxassembly import spatial

__all__ = [
    "Chain",
    "IKConfig",
    "IKFailure",
    "LinConfig",
    "LinInfo",
    "SolveConfig",
    "SolveInfo",
    "VelocityIKInfo",
    "fk",
    "fk_jacobian",
    "jacobian",
    "lin",
    "min_duration",
    "ptp",
    "solve_ik",
    "solve_ik_multistart",
    "solve_ik_steps",
    "velocity_ik",
]

Profile = Literal["quintic", "trapezoid"]


# --------------------------------------------------------------------------------------------
# Chain extraction


def _np_quat_to_mat(quat):
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(quat, dtype=np.float64))
    return mat.reshape(3, 3)


def _np_axis_angle(axis, angle):
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def _forward(xp, fixed_pos, fixed_rot, axes, q):
    """Shared FK kernel for NumPy (chain construction, any leading batch axes) and JAX.

    ``q`` [..., n] -> anchors [..., n, 3], world axes [..., n, 3], site position [..., 3] and
    rotation [..., 3, 3].
    Frame ``G_0 = T_0`` and ``G_i = G_{i-1} Rot(a_i, q_i) T_i``; joint ``i`` turns about axis
    ``R(G_{i-1}) a_i`` through the point ``p(G_{i-1})``.
    """
    n = axes.shape[0]
    eye = xp.eye(3, dtype=fixed_rot.dtype)
    batch = q.shape[:-1]
    rot = xp.broadcast_to(fixed_rot[0], batch + (3, 3))
    pos = xp.broadcast_to(fixed_pos[0], batch + (3,))
    anchors, world_axes = [], []
    for i in range(n):
        a = axes[i]
        k = xp.stack(
            [
                xp.stack([0 * a[0], -a[2], a[1]]),
                xp.stack([a[2], 0 * a[0], -a[0]]),
                xp.stack([-a[1], a[0], 0 * a[0]]),
            ]
        )
        anchors.append(pos)
        world_axes.append(xp.einsum("...ij,j->...i", rot, a))
        s = xp.sin(q[..., i])[..., None, None]
        c = xp.cos(q[..., i])[..., None, None]
        rot_joint = eye + s * k + (1 - c) * (k @ k)
        rot = xp.einsum("...ij,...jk->...ik", rot, rot_joint)
        pos = pos + xp.einsum("...ij,j->...i", rot, fixed_pos[i + 1])
        rot = xp.einsum("...ij,jk->...ik", rot, fixed_rot[i + 1])
    return xp.stack(anchors, axis=-2), xp.stack(world_axes, axis=-2), pos, rot


@struct.dataclass
class Chain:
    """A serial chain of hinge joints from the world to a site, as arrays (a JAX pytree).

    Built by :meth:`from_model`. MuJoCo moves a body with a hinge joint ``j`` (axis ``a``,
    anchor ``p`` in the body frame, reference ``qpos0``) by
    ``T_body = T_parent T_offset Trans(p) Rot(a, q - qpos0) Trans(-p)``. All constant factors
    between two joints -- body offsets of every body on the path (fixed bodies included),
    ``Trans(+-p)``, ``Rot(a, -qpos0)`` and the site offset -- are folded, in float64, into
    ``n + 1`` fixed transforms ``T_0 .. T_n``, so that the site pose is
    ``T_0 Rot(a_1, q_1) T_1 ... Rot(a_n, q_n) T_n``.

    Attributes:
      fixed_pos: [n+1, 3] translations of ``T_0 .. T_n`` (m).
      fixed_rot: [n+1, 3, 3] rotations of ``T_0 .. T_n``.
      axes: [n, 3] unit joint axes, each in the frame just before its joint.
      lower, upper: [n] joint limits (rad) from ``jnt_range``; +-inf for unlimited joints.
      base_pos, base_rot: [3], [3, 3] world pose of the body the first moving body hangs from
        (the robot's mounting frame, e.g. its base link).
      shoulder: [3] world point of the first joint's axis closest to the second joint's axis
        (the shoulder of a UR5e or a Panda); it does not move with the joints.
      reach: [] largest distance from ``shoulder`` to the site over the joint limits (m),
        found by sampling and gradient ascent when the chain is built.
      site: site name. joints: joint names, root to tip.
      qpos_adr, dof_adr: the joints' indices into ``qpos`` and ``qvel`` of the model.
    """

    fixed_pos: np.ndarray
    fixed_rot: np.ndarray
    axes: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    base_pos: np.ndarray
    base_rot: np.ndarray
    shoulder: np.ndarray
    reach: np.ndarray
    site: str = struct.field(pytree_node=False)
    joints: tuple[str, ...] = struct.field(pytree_node=False)
    qpos_adr: tuple[int, ...] = struct.field(pytree_node=False)
    dof_adr: tuple[int, ...] = struct.field(pytree_node=False)

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @classmethod
    def from_model(cls, mj_model, site, joints=None):
        """Extract the chain from the world to ``site`` through the hinge ``joints``.

        Args:
          mj_model: a compiled ``mujoco.MjModel``.
          site: name of the end site (e.g. ``"ur1_tool"``, ``"panda_tcp"``).
          joints: names of the joints on the path, root to tip; None takes every joint on the
            path. Every joint on the path must be a hinge and listed, in path order: a joint
            left out would have no value to hold it at.

        Raises:
          ValueError: unknown site or joint, a joint off the path or missing from ``joints``,
            a non-hinge joint, a mocap body on the path (its pose is not a model constant), or
            no joint at all.
        """
        m = mj_model
        site_id = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site)
        if site_id < 0:
            raise ValueError(f"model has no site named {site!r}")
        path = []
        body = int(m.site_bodyid[site_id])
        while body != 0:
            path.append(body)
            body = int(m.body_parentid[body])
        path.reverse()

        path_joints = [
            j
            for b in path
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])
        ]
        path_names = tuple(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in path_joints)
        if joints is None:
            joints = path_names
        joints = tuple(joints)
        for name in joints:
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name) < 0:
                raise ValueError(f"model has no joint named {name!r}")
        if joints != path_names:
            raise ValueError(
                f"joints {joints} do not match the joints on the path from the world to site "
                f"{site!r}, which are (root to tip) {path_names}"
            )
        if not joints:
            raise ValueError(f"no joint between the world and site {site!r}")
        for j, name in zip(path_joints, path_names):
            if m.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE:
                raise ValueError(f"joint {name!r} is not a hinge (type {int(m.jnt_type[j])})")
        for b in path:
            if m.body_mocapid[b] >= 0:
                name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
                raise ValueError(f"body {name!r} on the path to {site!r} is a mocap body")

        fixed_pos, fixed_rot, axes = [], [], []
        acc_pos, acc_rot = np.zeros(3), np.eye(3)
        base_pos, base_rot = None, None

        def compose(pos, rot):
            nonlocal acc_pos, acc_rot
            acc_pos = acc_pos + acc_rot @ pos
            acc_rot = acc_rot @ rot

        for b in path:
            if base_pos is None and m.body_jntnum[b] > 0:
                base_pos, base_rot = acc_pos.copy(), acc_rot.copy()
            compose(m.body_pos[b], _np_quat_to_mat(m.body_quat[b]))
            for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]):
                anchor = np.array(m.jnt_pos[j], dtype=np.float64)
                axis = np.array(m.jnt_axis[j], dtype=np.float64)
                axis /= np.linalg.norm(axis)
                compose(anchor, np.eye(3))
                fixed_pos.append(acc_pos)
                fixed_rot.append(acc_rot)
                axes.append(axis)
                ref_rot = _np_axis_angle(axis, -m.qpos0[m.jnt_qposadr[j]])
                acc_pos, acc_rot = -ref_rot @ anchor, ref_rot
        compose(m.site_pos[site_id], _np_quat_to_mat(m.site_quat[site_id]))
        fixed_pos.append(acc_pos)
        fixed_rot.append(acc_rot)

        fixed_pos, fixed_rot, axes = np.array(fixed_pos), np.array(fixed_rot), np.array(axes)
        limited = np.asarray(m.jnt_limited[path_joints], dtype=bool)
        ranges = np.asarray(m.jnt_range[path_joints], dtype=np.float64)
        lower = np.where(limited, ranges[:, 0], -np.inf)
        upper = np.where(limited, ranges[:, 1], np.inf)
        shoulder = _shoulder(fixed_pos, fixed_rot, axes)
        reach = _reach(fixed_pos, fixed_rot, axes, lower, upper, shoulder)
        return cls(
            fixed_pos=fixed_pos,
            fixed_rot=fixed_rot,
            axes=axes,
            lower=lower,
            upper=upper,
            base_pos=base_pos,
            base_rot=base_rot,
            shoulder=shoulder,
            reach=np.asarray(reach),
            site=site,
            joints=joints,
            qpos_adr=tuple(int(m.jnt_qposadr[j]) for j in path_joints),
            dof_adr=tuple(int(m.jnt_dofadr[j]) for j in path_joints),
        )


def _shoulder(fixed_pos, fixed_rot, axes):
    """Point of joint 1's axis closest to joint 2's axis (joint 1's anchor if parallel)."""
    anchors, world_axes, _, _ = _forward(np, fixed_pos, fixed_rot, axes, np.zeros(len(axes)))
    p1, a1 = anchors[0], world_axes[0]
    if len(axes) < 2:
        return p1
    p2, a2 = anchors[1], world_axes[1]
    # Closest points of two lines p1 + s a1, p2 + t a2 (unit a1, a2).
    b = a1 @ a2
    denom = 1 - b * b
    if denom < 1e-12:
        return p1
    w = p1 - p2
    s = (b * (a2 @ w) - (a1 @ w)) / denom
    return p1 + s * a1


def _reach(fixed_pos, fixed_rot, axes, lower, upper, shoulder, n_samples=4096, n_keep=32,
           iters=400):
    """Largest site distance from the shoulder within the joint limits (m).

    Deterministic: the best ``n_keep`` of ``n_samples`` uniform samples (unlimited joints in
    [-pi, pi]) are refined by projected gradient ascent on the distance.
    """
    lo = np.where(np.isfinite(lower), lower, -np.pi)
    hi = np.where(np.isfinite(upper), upper, np.pi)
    rng = np.random.default_rng(0)
    q = rng.uniform(lo, hi, size=(n_samples, len(axes)))
    _, _, pos, _ = _forward(np, fixed_pos, fixed_rot, axes, q)
    dist = np.linalg.norm(pos - shoulder, axis=-1)
    q = q[np.argsort(dist)[-n_keep:]]
    for _ in range(iters):
        anchors, world_axes, pos, _ = _forward(np, fixed_pos, fixed_rot, axes, q)
        d = pos - shoulder
        jac_lin = np.cross(world_axes, pos[:, None, :] - anchors)  # [k, n, 3]
        grad = np.einsum("knj,kj->kn", jac_lin, d) / np.linalg.norm(d, axis=-1, keepdims=True)
        q = np.clip(q + grad, lo, hi)
    _, _, pos, _ = _forward(np, fixed_pos, fixed_rot, axes, q)
    return float(np.max(np.linalg.norm(pos - shoulder, axis=-1)))


# --------------------------------------------------------------------------------------------
# Forward kinematics and Jacobian


def _check_q(chain, q):
    q = jnp.asarray(q)
    if not jnp.issubdtype(q.dtype, jnp.floating):
        q = q.astype(jnp.float32)
    if q.shape != (chain.n_joints,):
        raise ValueError(
            f"q must have shape ({chain.n_joints},) for the chain to {chain.site!r}, got "
            f"{q.shape}; vmap over batches"
        )
    return q


def _frames(chain, q):
    q = _check_q(chain, q)
    arrays = (chain.fixed_pos, chain.fixed_rot, chain.axes)
    fixed_pos, fixed_rot, axes = (jnp.asarray(x, dtype=q.dtype) for x in arrays)
    return _forward(jnp, fixed_pos, fixed_rot, axes, q)


def fk(chain, q):
    """World pose of the chain's site. ``q`` [n] (rad) -> ``pos`` [3] (m), ``rot`` [3, 3].

    Equals MuJoCo's ``data.site_xpos`` / ``data.site_xmat`` after ``mj_kinematics``.
    """
    _, _, pos, rot = _frames(chain, q)
    return pos, rot


def fk_jacobian(chain, q):
    """Site pose and geometric Jacobian in one pass: ``(pos [3], rot [3, 3], jac [6, n])``.

    Column ``i`` of the Jacobian of hinge ``i`` with world axis ``z_i`` through the world
    point ``o_i`` is ``[z_i x (p - o_i); z_i]``: rows 0-2 are the site's linear velocity
    (m/s per rad/s), rows 3-5 its angular velocity, both in the world frame -- MuJoCo's
    ``mj_jacSite`` (``jacp`` over ``jacr``) restricted to the chain's dofs.
    """
    anchors, world_axes, pos, rot = _frames(chain, q)
    jac_lin = jnp.cross(world_axes, pos - anchors)
    jac = jnp.concatenate([jac_lin.T, world_axes.T], axis=0)
    return pos, rot, jac


def jacobian(chain, q):
    """Geometric Jacobian ``[6, n]`` of the site (see :func:`fk_jacobian`)."""
    return fk_jacobian(chain, q)[2]


# --------------------------------------------------------------------------------------------
# Failure codes


class IKFailure(enum.IntFlag):
    """Why an IK result should not be executed; codes are OR-ed bit flags (0: success).

    ``IKFailure(int(info.code))`` decodes a code, e.g. ``IKFailure.SINGULAR|JOINT_LIMIT``.
    """

    NONE = 0
    SINGULAR = 1
    """Smallest singular value of the Jacobian below the threshold: near a singularity."""
    JOINT_LIMIT = 2
    """A joint is at its limit and the command pushes it out, or would cross it within dt."""
    OUT_OF_REACH = 4
    """The (next) target position is farther from the shoulder than the chain's reach."""
    NOT_CONVERGED = 8
    """Iterative IK ended with a pose error above tolerance."""
    JOINT_JUMP = 16
    """LIN: a joint moved more than allowed between two waypoints (a configuration flip)."""


class _Flags:
    """Named views of the ``code`` bit field, usable inside jit."""

    @property
    def ok(self):
        return self.code == 0

    @property
    def singular(self):
        return (self.code & int(IKFailure.SINGULAR)) != 0

    @property
    def joint_limit(self):
        return (self.code & int(IKFailure.JOINT_LIMIT)) != 0

    @property
    def out_of_reach(self):
        return (self.code & int(IKFailure.OUT_OF_REACH)) != 0

    @property
    def not_converged(self):
        return (self.code & int(IKFailure.NOT_CONVERGED)) != 0

    @property
    def joint_jump(self):
        return (self.code & int(IKFailure.JOINT_JUMP)) != 0


def _flag(condition, flag):
    return jnp.where(condition, jnp.int32(int(flag)), jnp.int32(0))


def _limits(chain, joint_limits, dtype):
    if joint_limits is None:
        lower, upper = chain.lower, chain.upper
    else:
        limits = np.asarray(joint_limits, dtype=np.float64)
        if limits.shape != (chain.n_joints, 2):
            raise ValueError(
                f"joint_limits must be {chain.n_joints} (lower, upper) pairs, got shape "
                f"{limits.shape}"
            )
        lower, upper = limits[:, 0], limits[:, 1]
    return jnp.asarray(lower, dtype), jnp.asarray(upper, dtype)


def _out_of_reach(chain, target_pos, margin):
    dist = jnp.linalg.norm(target_pos - jnp.asarray(chain.shoulder, target_pos.dtype))
    return dist > jnp.asarray(chain.reach, target_pos.dtype) - margin


# --------------------------------------------------------------------------------------------
# Velocity IK


def _positive(name, value, allow_zero=False):
    values = np.atleast_1d(np.asarray(value, dtype=np.float64))
    bad = values < 0 if allow_zero else values <= 0
    if np.any(bad) or np.any(np.isnan(values)):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {value}")


@dataclasses.dataclass(frozen=True)
class IKConfig:
    """Settings of :func:`velocity_ik` (thesis Sec. 3.3.2 velocity control, Eq. 3-8).

    The defaults suit a UR5e stepped at the thesis' control period; the thresholds come from
    the UR5e's Jacobian (notes on each field).
    """

    damping: float = 0.02
    """Largest damping factor lambda of the damped least squares (m, the Jacobian's scale).
    Applied fully at a singularity and faded out as the smallest singular value rises to
    ``damping_onset``: ``lambda^2 = damping^2 (1 - (sigma_min / damping_onset)^2)``, zero
    above (Chiaverini's singular-region damping), so well-conditioned twists are tracked
    exactly. At a singularity a joint moves at most ``|twist| / (2 damping)``: 2.5 rad/s for a
    0.1 m/s or 0.1 rad/s command."""

    damping_onset: float = 0.04
    """Smallest singular value (m) below which damping starts; must be > 0."""

    min_singular_value: float = 0.01
    """``SINGULAR`` threshold on the Jacobian's smallest singular value (m). Measured on the
    UR5e (flange site, near q = (0.3, -1.2, 1.5, -1.0, wrist_2, 0.4)): sigma_min is about
    0.41 |wrist_2| near the wrist singularity and 0.16 |elbow| near the stretched elbow, so
    0.01 flags wrist_2 within 0.024 rad (1.4 deg) and the elbow within 0.06 rad (3.5 deg) of
    alignment. At the UR5e home pose (0, -pi/2, pi/2, -pi/2, -pi/2, 0) sigma_min is 0.22;
    12 % of uniformly random UR5e configurations (and 7 % of Panda ones) fall below 0.01."""

    joint_limits: tuple[tuple[float, float], ...] | None = None
    """(lower, upper) per joint (rad); None uses the chain's ``jnt_range``."""

    max_joint_speed: float | tuple[float, ...] = float(np.pi)
    """Joint speed limit (rad/s), one value or one per joint. Default pi: 180 deg/s for every
    UR5e joint (UR5e datasheet). A faster solution is scaled down uniformly (direction kept,
    ``info.speed_limited`` set); this alone is not a failure."""

    dt: float = 0.032
    """Control period (s) over which the twist is held: the joint-limit and reach checks look
    at ``q + qdot dt`` and ``pos + v dt``. Default: Webots' 32 ms basic time step (thesis
    Sec. 3.4.2, whose extracted text garbles the number as "4-11")."""

    reach_margin: float = 0.0
    """Safety margin (m) subtracted from the chain's reach in the out-of-reach test."""

    def __post_init__(self):
        _positive("damping", self.damping, allow_zero=True)
        _positive("damping_onset", self.damping_onset)
        _positive("min_singular_value", self.min_singular_value, allow_zero=True)
        _positive("max_joint_speed", self.max_joint_speed)
        _positive("dt", self.dt)
        _positive("reach_margin", self.reach_margin, allow_zero=True)


@struct.dataclass
class VelocityIKInfo(_Flags):
    """Diagnostics of :func:`velocity_ik`.

    Attributes:
      code: [] int32 :class:`IKFailure` bits (SINGULAR, JOINT_LIMIT, OUT_OF_REACH); 0 = ok.
      sigma_min: [] smallest singular value of the Jacobian (m).
      twist_error: [6] ``J qdot - twist`` of the returned qdot (m/s, rad/s): damping and speed
        scaling make it nonzero.
      speed_limited: [] bool, qdot was scaled down to respect ``max_joint_speed``.
    """

    code: jax.Array
    sigma_min: jax.Array
    twist_error: jax.Array
    speed_limited: jax.Array


def velocity_ik(chain, q, twist, config=IKConfig()):
    """Joint velocities that move the site with a Cartesian ``twist`` (thesis Eq. 3-8).

    Damped least squares through the SVD ``J = U S V^T``:
    ``qdot = V diag(s_i / (s_i^2 + lambda^2)) U^T twist`` with ``lambda`` from
    :class:`IKConfig` (zero away from singularities, so ``J qdot = twist`` exactly there; for a
    redundant arm this is the minimum-norm solution). Then, if a joint would exceed
    ``max_joint_speed``, qdot is scaled down as a whole.

    Failure criteria (bits of ``info.code``; ``ok`` is their absence):

    * ``SINGULAR``: ``sigma_min < config.min_singular_value``.
    * ``JOINT_LIMIT``: ``q + qdot dt`` leaves ``[lower, upper]`` for some joint -- a joint at
      its limit commanded outwards, or one that would cross it within ``dt``.
    * ``OUT_OF_REACH``: ``|pos + v dt - shoulder| > chain.reach - reach_margin``.

    The returned qdot is the damped, speed-limited solution whatever ``ok`` says; callers that
    must not violate a criterion (the environment ends the episode, Sec. 3.4.5) check ``ok``.

    Args:
      chain: the arm.
      q: [n] joint positions (rad).
      twist: [6] ``(vx, vy, vz, wx, wy, wz)`` of the site in the world frame (m/s, rad/s).
      config: :class:`IKConfig`.

    Returns:
      ``qdot`` [n] (rad/s), ``ok`` [] bool, ``info`` :class:`VelocityIKInfo`.
    """
    q = _check_q(chain, q)
    twist = jnp.asarray(twist, q.dtype)
    if twist.shape != (6,):
        raise ValueError(f"twist must have shape (6,), got {twist.shape}")
    n = chain.n_joints
    max_speed = np.asarray(config.max_joint_speed, np.float64)
    if max_speed.ndim == 0:
        max_speed = np.full(n, max_speed)
    elif max_speed.shape != (n,):
        raise ValueError(f"max_joint_speed needs 1 or {n} values, got {max_speed.shape[0]}")
    lower, upper = _limits(chain, config.joint_limits, q.dtype)

    pos, _, jac = fk_jacobian(chain, q)
    u, s, vt = jnp.linalg.svd(jac, full_matrices=False)
    sigma_min = s[-1]
    fade = jnp.clip(1 - (sigma_min / config.damping_onset) ** 2, 0.0, 1.0)
    lam2 = config.damping**2 * fade
    denom = s * s + lam2
    # With damping = 0 an exactly singular direction is dropped (truncated pseudo-inverse).
    gains = jnp.where(denom > 0, s / jnp.where(denom > 0, denom, 1.0), 0.0)
    qdot = vt.T @ (gains * (u.T @ twist))

    ratio = jnp.max(jnp.abs(qdot) / jnp.asarray(max_speed, q.dtype))
    speed_limited = ratio > 1
    qdot = qdot / jnp.maximum(ratio, 1.0)

    q_next = q + qdot * config.dt
    code = (
        _flag(sigma_min < config.min_singular_value, IKFailure.SINGULAR)
        | _flag(jnp.any((q_next < lower) | (q_next > upper)), IKFailure.JOINT_LIMIT)
        | _flag(
            _out_of_reach(chain, pos + twist[:3] * config.dt, config.reach_margin),
            IKFailure.OUT_OF_REACH,
        )
    )
    info = VelocityIKInfo(
        code=code,
        sigma_min=sigma_min,
        twist_error=jac @ qdot - twist,
        speed_limited=speed_limited,
    )
    return qdot, code == 0, info


# --------------------------------------------------------------------------------------------
# Position IK


@dataclasses.dataclass(frozen=True)
class SolveConfig:
    """Settings of :func:`solve_ik` (iterative damped least squares)."""

    max_iters: int = 100
    """Iteration bound of the ``lax.while_loop``; it stops earlier once within tolerance."""

    pos_tol: float = 1e-4
    """Position tolerance (m); 0.1 mm, far inside the 15 mm connector tolerance (thesis 3.3.3)."""

    rot_tol: float = 1e-3
    """Orientation tolerance (rad, geodesic angle)."""

    damping: float = 0.01
    """Damping floor lambda_0 (m) of each step ``dq = J^T (J J^T + lambda^2 I)^-1 e`` with
    ``lambda^2 = lambda_0^2 + |e|^2 / 2`` (Sugihara 2011, "Solvability-unconcerned inverse
    kinematics by the Levenberg-Marquardt method"): damped far from the target, nearly
    Gauss-Newton close to it."""

    max_step: float = 0.3
    """Largest change of any joint in one iteration (rad); larger steps are scaled down."""

    joint_limits: tuple[tuple[float, float], ...] | None = None
    """(lower, upper) per joint (rad) that iterates are clipped to; None: the chain's."""

    def __post_init__(self):
        if not isinstance(self.max_iters, int) or self.max_iters < 1:
            raise ValueError(f"max_iters must be a positive int, got {self.max_iters!r}")
        _positive("pos_tol", self.pos_tol)
        _positive("rot_tol", self.rot_tol)
        _positive("damping", self.damping)
        _positive("max_step", self.max_step)


@struct.dataclass
class SolveInfo(_Flags):
    """Diagnostics of :func:`solve_ik`.

    Attributes:
      code: [] int32 :class:`IKFailure` bits (OUT_OF_REACH, NOT_CONVERGED); 0 = success.
      pos_error: [] final position error (m).
      rot_error: [] final orientation error (rad; 0 for position-only IK).
      iterations: [] int32 iterations used.
    """

    code: jax.Array
    pos_error: jax.Array
    rot_error: jax.Array
    iterations: jax.Array


def _pose_residual(chain, q, target_pos, target_rot):
    pos, rot, jac = fk_jacobian(chain, q)
    err_pos = target_pos - pos
    if target_rot is None:
        return err_pos, jnp.zeros((), q.dtype), err_pos, jac[:3]
    err_rot = spatial.orientation_error(target_rot, rot)
    return err_pos, jnp.linalg.norm(err_rot), jnp.concatenate([err_pos, err_rot]), jac


def _converged(err_pos, rot_err, config):
    return (jnp.linalg.norm(err_pos) <= config.pos_tol) & (rot_err <= config.rot_tol)


def _solve(chain, q0, target_pos, target_rot, config, max_iters=None):
    """Bounded DLS iterations (at most ``max_iters``, a traced int allowed; None:
    ``config.max_iters``); returns ``(q, pos_error, rot_error, iterations, converged)``."""
    lower, upper = _limits(chain, config.joint_limits, q0.dtype)
    max_iters = config.max_iters if max_iters is None else max_iters

    def cond(state):
        i, _, err_pos, rot_err, _, _ = state
        return (i < max_iters) & ~_converged(err_pos, rot_err, config)

    def body(state):
        i, q, _, _, err, jac = state
        m = jac.shape[0]
        # Sugihara's error-dependent damping: large steps far away, Gauss-Newton close by.
        damp = config.damping**2 + 0.5 * jnp.dot(err, err)
        dq = jac.T @ jnp.linalg.solve(jac @ jac.T + damp * jnp.eye(m, dtype=q.dtype), err)
        dq = dq / jnp.maximum(jnp.max(jnp.abs(dq)) / config.max_step, 1.0)
        q = jnp.clip(q + dq, lower, upper)
        return (i + 1, q, *_pose_residual(chain, q, target_pos, target_rot))

    q0 = jnp.clip(q0, lower, upper)
    state = (jnp.int32(0), q0, *_pose_residual(chain, q0, target_pos, target_rot))
    i, q, err_pos, rot_err, _, _ = jax.lax.while_loop(cond, body, state)
    return q, jnp.linalg.norm(err_pos), rot_err, i, _converged(err_pos, rot_err, config)


def _check_target(target_pos, target_rot, dtype):
    target_pos = jnp.asarray(target_pos, dtype)
    if target_pos.shape != (3,):
        raise ValueError(f"target_pos must have shape (3,), got {target_pos.shape}")
    if target_rot is not None:
        target_rot = jnp.asarray(target_rot, dtype)
        if target_rot.shape != (3, 3):
            raise ValueError(f"target_rot must be a (3, 3) rotation matrix, got {target_rot.shape}")
    return target_pos, target_rot


def solve_ik(chain, q0, target_pos, target_rot=None, config=SolveConfig()):
    """Joint positions that put the site at a target pose (thesis Sec. 3.3.2, 3.4.2).

    Damped least squares (Levenberg-Marquardt) from ``q0``: with the pose error
    ``e = [p* - p; orientation_error(R*, R)]`` (m, rad) each iteration takes
    ``dq = J^T (J J^T + lambda^2 I)^-1 e`` (``lambda`` as in :class:`SolveConfig`), scales it
    so no joint moves more than ``max_step`` and clips to the joint limits, inside a
    ``lax.while_loop`` of at most ``max_iters`` iterations that stops once within tolerance.
    This is a local method: the solution is the one the iteration reaches from ``q0``; from a
    random start it finds about half of the reachable poses (UR5e, Panda), from 0.3 rad away
    98-99 %; :func:`solve_ik_multistart` covers the rest.

    Args:
      chain: the arm.
      q0: [n] initial joint positions (rad).
      target_pos: [3] world target position of the site (m).
      target_rot: [3, 3] world target orientation, or None for position only.
      config: :class:`SolveConfig`.

    Returns:
      ``q`` [n], ``ok`` [] bool, ``info`` :class:`SolveInfo`. Failure bits: ``OUT_OF_REACH``
      when the target is farther than ``chain.reach`` from the shoulder (then iterations still
      run and return the closest configuration found), ``NOT_CONVERGED`` when the final error
      exceeds ``pos_tol`` or ``rot_tol``.
    """
    # One call of the whole loop: solve_ik_steps with the bound max_iters.
    return solve_ik_steps(chain, q0, target_pos, target_rot, n_iters=config.max_iters, config=config)


def solve_ik_steps(chain, q, target_pos, target_rot=None, n_iters=1, budget=None,
                   config=SolveConfig()):
    """At most ``n_iters`` iterations of :func:`solve_ik` from ``q``, to spread a solve over calls.

    The loop of :func:`solve_ik` with the bound ``min(n_iters, budget)`` instead of
    ``config.max_iters``: continue from the returned ``q`` (the caller bounds the total with
    ``budget``). Under ``vmap`` an early-exit loop runs as many iterations as its slowest
    element, so a small ``n_iters`` bounds the cost of a call whatever the batch (on a GPU each
    iteration also waits for the host).

    Args:
      chain, target_pos, target_rot, config: as :func:`solve_ik`.
      q: [n] current iterate (rad).
      n_iters: static int >= 1, the most iterations of this call.
      budget: optional [] int, iterations allowed in this call, e.g. what is left of a total
        bound; None: ``n_iters``.

    Returns:
      ``q`` [n], ``ok`` [] bool and ``info`` :class:`SolveInfo` as :func:`solve_ik` (for the
      state after this call; ``iterations`` counts this call's iterations only).
    """
    if isinstance(n_iters, bool) or not isinstance(n_iters, int) or n_iters < 1:
        raise ValueError(f"n_iters must be a Python int >= 1, got {n_iters!r}")
    q = _check_q(chain, q)
    target_pos, target_rot = _check_target(target_pos, target_rot, q.dtype)
    limit = n_iters if budget is None else jnp.minimum(jnp.asarray(budget, jnp.int32), n_iters)
    q, pos_error, rot_error, iterations, converged = _solve(
        chain, q, target_pos, target_rot, config, max_iters=limit
    )
    code = _flag(_out_of_reach(chain, target_pos, 0.0), IKFailure.OUT_OF_REACH) | _flag(
        ~converged, IKFailure.NOT_CONVERGED
    )
    info = SolveInfo(code=code, pos_error=pos_error, rot_error=rot_error, iterations=iterations)
    return q, code == 0, info


def solve_ik_multistart(chain, key, q0, target_pos, target_rot=None, n_starts=8,
                        config=SolveConfig()):
    """:func:`solve_ik` from ``q0`` and ``n_starts - 1`` random starts; the best result wins.

    A local IK from one start misses reachable targets whose solution lies across a joint
    limit or a singular region; restarts find them. Starts after the first are uniform within
    the joint limits (``[-pi, pi]`` for unlimited joints). Among the successful solutions the
    one closest to ``q0`` (Euclidean in joint space) is returned; if none succeeded, the one
    with the smallest ``pos_error + rot_error``. All starts run in one vmap.

    Args:
      key: PRNG key for the random starts.
      n_starts: static int >= 1.
      Others as :func:`solve_ik`.

    Returns:
      ``q`` [n], ``ok`` [], ``info`` :class:`SolveInfo` of the chosen start.
    """
    if not isinstance(n_starts, int) or n_starts < 1:
        raise ValueError(f"n_starts must be a Python int >= 1, got {n_starts!r}")
    q0 = _check_q(chain, q0)
    lower, upper = _limits(chain, config.joint_limits, q0.dtype)
    lower = jnp.where(jnp.isfinite(lower), lower, -jnp.pi)
    upper = jnp.where(jnp.isfinite(upper), upper, jnp.pi)
    random = jax.random.uniform(key, (n_starts - 1, chain.n_joints), q0.dtype, lower, upper)
    starts = jnp.concatenate([q0[None], random], axis=0)
    solve = functools.partial(solve_ik, chain, target_pos=target_pos, target_rot=target_rot,
                              config=config)
    qs, oks, infos = jax.vmap(solve)(starts)
    distance = jnp.where(oks, jnp.linalg.norm(qs - q0, axis=-1), jnp.inf)
    error = infos.pos_error + infos.rot_error
    best = jnp.where(jnp.any(oks), jnp.argmin(distance), jnp.argmin(error))
    return jax.tree.map(lambda x: x[best], (qs, oks, infos))


# --------------------------------------------------------------------------------------------
# Motion generators


def _profile(t, profile, accel_fraction):
    """Normalised path parameter ``s(t)`` for ``t`` in [0, 1], with ``s(0) = 0``, ``s(1) = 1``."""
    if profile == "quintic":
        # Zero velocity and acceleration at both ends.
        return t**3 * (10 - 15 * t + 6 * t * t)
    if profile == "trapezoid":
        ta = accel_fraction
        peak = 1 / (1 - ta)  # peak velocity so that the area under the trapezoid is 1
        rising = 0.5 * peak / ta * t * t
        cruise = peak * (t - 0.5 * ta)
        falling = 1 - 0.5 * peak / ta * (1 - t) ** 2
        return jnp.where(t < ta, rising, jnp.where(t > 1 - ta, falling, cruise))
    raise ValueError(f"profile must be 'quintic' or 'trapezoid', got {profile!r}")


def _check_profile_args(n_steps, profile, accel_fraction):
    if not isinstance(n_steps, int) or n_steps < 2:
        raise ValueError(f"n_steps must be a Python int >= 2 (it fixes shapes), got {n_steps!r}")
    if profile not in ("quintic", "trapezoid"):
        raise ValueError(f"profile must be 'quintic' or 'trapezoid', got {profile!r}")
    if not 0 < accel_fraction <= 0.5:
        raise ValueError(f"accel_fraction must be in (0, 0.5], got {accel_fraction}")


def _path_parameter(n_steps, profile, accel_fraction, dtype):
    t = jnp.linspace(0.0, 1.0, n_steps, dtype=dtype)
    return _profile(t, profile, accel_fraction)


def ptp(q0, q1, n_steps, profile: Profile = "quintic", accel_fraction=0.25):
    """Point-to-point motion in joint space (thesis Sec. 3.3.2, Fig. 13).

    All joints follow the same normalised profile, ``q_k = q0 + s(t_k) (q1 - q0)`` with
    ``t_k = k / (n_steps - 1)``, so they start and stop together (synchronised PTP) and each
    moves the shortest way in joint space.

    Profiles:
      ``"quintic"``: ``s = 10 t^3 - 15 t^4 + 6 t^5`` (zero velocity and acceleration at both
        ends; peak speed 15/8 of the mean).
      ``"trapezoid"``: constant acceleration for ``accel_fraction`` of the time, cruise, and a
        symmetric deceleration; peak speed ``1 / (1 - accel_fraction)`` of the mean.

    Args:
      q0, q1: [n] start and goal joint positions (rad).
      n_steps: static int >= 2, number of waypoints including both ends.

    Returns:
      [n_steps, n] joint waypoints at equal time intervals; row 0 is ``q0``, row -1 is ``q1``.
    """
    _check_profile_args(n_steps, profile, accel_fraction)
    q0, q1 = jnp.asarray(q0), jnp.asarray(q1)
    if q0.shape != q1.shape or q0.ndim != 1:
        raise ValueError(f"q0 and q1 must be [n] arrays of one shape, got {q0.shape}, {q1.shape}")
    dtype = jnp.result_type(q0, q1, jnp.float32)
    s = _path_parameter(n_steps, profile, accel_fraction, dtype)
    return q0 + s[:, None] * (q1 - q0)


def min_duration(q0, q1, max_velocity, max_acceleration, profile: Profile = "quintic",
                 accel_fraction=0.25):
    """Shortest duration (s) of a synchronised :func:`ptp` that respects joint limits.

    For a joint moving ``d = |q1 - q0|`` in time ``T`` the quintic profile peaks at speed
    ``15/8 d/T`` and acceleration ``10/sqrt(3) d/T^2``; the trapezoid at ``d / ((1 - ta) T)``
    and ``d / (ta (1 - ta) T^2)``. The slowest joint decides.

    Args:
      q0, q1: [n] (rad). max_velocity, max_acceleration: scalars or [n] (rad/s, rad/s^2).

    Returns:
      [] duration (s).
    """
    _check_profile_args(2, profile, accel_fraction)
    d = jnp.abs(jnp.asarray(q1) - jnp.asarray(q0))
    if profile == "quintic":
        v_coef, a_coef = 15 / 8, 10 / np.sqrt(3)
    else:
        v_coef = 1 / (1 - accel_fraction)
        a_coef = 1 / (accel_fraction * (1 - accel_fraction))
    t_vel = v_coef * d / max_velocity
    t_acc = jnp.sqrt(a_coef * d / max_acceleration)
    return jnp.max(jnp.maximum(t_vel, t_acc))


@dataclasses.dataclass(frozen=True)
class LinConfig:
    """Settings of :func:`lin`."""

    profile: Profile = "quintic"
    """Time profile of the path parameter along the line (see :func:`ptp`)."""

    accel_fraction: float = 0.25
    """Acceleration share of the ``"trapezoid"`` profile."""

    solve: SolveConfig = SolveConfig(max_iters=20)
    """IK per waypoint, warm-started at the previous one (few iterations are needed)."""

    max_joint_step: float = 0.25
    """Largest change of any joint between two waypoints (rad) before the motion is flagged
    ``JOINT_JUMP`` (a configuration flip, e.g. the wrist spinning near alignment)."""

    min_singular_value: float = 0.01
    """``SINGULAR`` threshold on the Jacobian at every waypoint (m), as in :class:`IKConfig`."""

    def __post_init__(self):
        _check_profile_args(2, self.profile, self.accel_fraction)
        _positive("max_joint_step", self.max_joint_step)
        _positive("min_singular_value", self.min_singular_value, allow_zero=True)


@struct.dataclass
class LinInfo(_Flags):
    """Diagnostics of :func:`lin`.

    Attributes:
      code: [] int32 :class:`IKFailure` bits (OUT_OF_REACH, NOT_CONVERGED, SINGULAR,
        JOINT_JUMP); 0 = the whole line is executable.
      pos_error: [] largest distance of a waypoint's site position from its commanded point (m).
      rot_error: [] largest orientation error of a waypoint (rad).
      sigma_min: [] smallest singular value of the Jacobian along the way (m).
      joint_step: [] largest change of one joint between consecutive waypoints (rad).
    """

    code: jax.Array
    pos_error: jax.Array
    rot_error: jax.Array
    sigma_min: jax.Array
    joint_step: jax.Array


def lin(chain, q0, pose_target, n_steps, config=LinConfig()):
    """Linear motion: the site follows a straight line (thesis Sec. 3.3.2, Fig. 13).

    From the start pose ``(p0, R0) = fk(q0)`` to ``pose_target = (p1, R1)``, waypoint ``k``
    commands ``p_k = p0 + s_k (p1 - p0)`` and ``R_k = slerp(R0, R1, s_k)``, with ``s_k`` the
    time profile at ``t_k = k / (n_steps - 1)``; each is solved by :func:`solve_ik`'s iteration
    warm-started at waypoint ``k - 1`` (a ``lax.scan``).

    Args:
      chain: the arm.
      q0: [n] start joint positions (rad).
      pose_target: ``(pos [3], rot [3, 3])`` world target pose of the site.
      n_steps: static int >= 2, number of waypoints including the start.
      config: :class:`LinConfig`.

    Returns:
      ``q_traj`` [n_steps, n] (row 0 is ``q0``), ``ok`` [] bool, ``info`` :class:`LinInfo`.
    """
    _check_profile_args(n_steps, config.profile, config.accel_fraction)
    q0 = _check_q(chain, q0)
    target_pos, target_rot = pose_target
    target_pos, target_rot = _check_target(target_pos, target_rot, q0.dtype)
    if target_rot is None:
        raise ValueError("pose_target needs a rotation matrix")
    pos0, rot0 = fk(chain, q0)
    quat0, quat1 = spatial.mat_to_quat(rot0), spatial.mat_to_quat(target_rot)
    s = _path_parameter(n_steps, config.profile, config.accel_fraction, q0.dtype)[1:]

    def step(q_prev, s_k):
        p_k = pos0 + s_k * (target_pos - pos0)
        r_k = spatial.quat_to_mat(spatial.quat_slerp(quat0, quat1, s_k))
        q, pos_err, rot_err, _, converged = _solve(chain, q_prev, p_k, r_k, config.solve)
        sigma = jnp.linalg.svd(jacobian(chain, q), compute_uv=False)[-1]
        return q, (q, pos_err, rot_err, sigma, converged)

    _, (qs, pos_err, rot_err, sigma, converged) = jax.lax.scan(step, q0, s)
    q_traj = jnp.concatenate([q0[None], qs], axis=0)
    sigma = jnp.minimum(sigma.min(), jnp.linalg.svd(jacobian(chain, q0), compute_uv=False)[-1])
    joint_step = jnp.max(jnp.abs(jnp.diff(q_traj, axis=0)))
    code = (
        _flag(_out_of_reach(chain, target_pos, 0.0), IKFailure.OUT_OF_REACH)
        | _flag(~jnp.all(converged), IKFailure.NOT_CONVERGED)
        | _flag(sigma < config.min_singular_value, IKFailure.SINGULAR)
        | _flag(joint_step > config.max_joint_step, IKFailure.JOINT_JUMP)
    )
    info = LinInfo(
        code=code,
        pos_error=jnp.max(pos_err),
        rot_error=jnp.max(rot_err),
        sigma_min=sigma,
        joint_step=joint_step,
    )
    return q_traj, code == 0, info
