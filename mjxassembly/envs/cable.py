"""Executes batches of cable-routing paths and returns the wrist-force series (paper Sec. III).

`CableExecutor` implements the GA's executor protocol (`mjxassembly.ga.protocol`): a path
``T = {P_s, P_w1, ..., P_wn, P_e}`` (Sec. II, Fig. 2) is run by the Panda as LIN motions
through its points at constant tool orientation ("the orientation of the robot's end-effector
is kept constant to maintain the gripping fingers orthogonal to the direction of cable exit
from the connector block and at the same time parallel to the clips", Sec. III-A), and the
force the F/T sensor between flange and gripper measures is sampled every control step.

Execution of one path, all of it pure JAX under jit/vmap on either physics engine:

1. Timing: the TCP moves along the polyline through the path points at a speed that follows
   a trapezoidal profile of the arc length over the fixed duration ``CableConfig.duration``
   (so every path yields the same number of samples ``n_k``; a longer path is driven faster).
   The samples are ``n_k = duration / control_dt``.
2. IK: each control step's TCP target (position on the polyline, fixed orientation
   `TOOL_ROT`) is solved by `mjxassembly.kinematics.solve_ik`, warm-started at the previous
   step. A path is *unreachable* if any step fails (out of reach, not converged), a joint
   would have to move faster than the Panda's velocity limit, or a point leaves the
   workspace box.
3. Physics: the joint targets drive the Panda's position servos for ``substeps`` physics
   steps per control step (``model.step`` inside ``lax.scan``), starting from the task's start
   state (`start_state`): for T1 the cable lies threaded through the gripper, settled, with
   the TCP at the T1 start point; for T2 it is the state after the taught T1 path, i.e. with
   the cable in clip 1.
4. Forces: ``F_k = R_ft f_ft - m_g g`` (N, world frame), the sensor reading ``f_ft``
   (``panda_ft_force``, the force the arm exerts on the gripper, in the sensor frame) rotated
   to the world frame by the sensor site's orientation ``R_ft``, minus the static weight of
   the gripper subtree (``m_g`` = 0.765 kg; ``g`` the gravity vector): the sensor tared with
   the gripper hanging free, as a real F/T sensor is before a task. What remains is the
   cable's and the clips' load on the gripper plus the gripper's inertial force
   (``m_g a``, under 0.5 N at the accelerations used here).

``reached`` is False if the start point is not the task's start (within ``start_tolerance``),
the path is unreachable (step 2) or the physics diverged.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjxassembly import kinematics, physics
from mjxassembly.envs import cable_scene

__all__ = [
    "ARM_JOINTS",
    "TOOL_ROT",
    "TASKS",
    "CableConfig",
    "CableExecutor",
    "Rollout",
    "taught_path",
    "workspace",
]

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
TASKS = ("T1", "T2")
"""T1: from the connector into clip 1; T2: from clip 1 into clip 2 (Sec. III-A)."""

TOOL_ROT = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""Constant TCP orientation (columns = TCP axes in the world): the cable runs along the TCP x
axis = world +y (the connector's exit direction and the clips' axis), the fingers point down
(TCP z = world -z), TCP y = world +x."""


@dataclasses.dataclass(frozen=True)
class CableConfig:
    """Settings of `CableExecutor`.

    Attributes:
      group: cable group, "SPC", "TPC" or "EPC" (`cable_scene.GROUPS`).
      task: "T1" or "T2" (`TASKS`).
      n_segments: cable capsules (`cable_scene.cable_xml`).
      layout: the cell geometry.
      duration: time to run one path, s.
      control_dt: control and force-sampling period, s (a multiple of the physics timestep).
      timestep: physics timestep, s.
      iterations, ls_iterations, cone: constraint solver settings of the scene
        (`cable_scene.cable_xml`); 6 Newton iterations are the fewest that stayed stable when a
        cable falls onto the table (4 blew up), and 8 line-search steps.
      accel_fraction: share of `duration` spent accelerating (and decelerating) along the path.
      settle_time: time the start state is left to settle before a task, s.
      start_tolerance: largest allowed distance of a path's first point from the task's start
        point, m.
      velocity_margin: a path is unreachable if a joint needs more than this fraction of its
        velocity limit.
      ik_iterations: IK iterations per control step (warm-started, so few are needed).
      ik_tolerance: IK position tolerance, m.
      randomise: half-widths of the uniform physics randomisation of `sample_params`, as
        relative changes: "friction" (guide pads, jaws, table), "cable_stiffness" (bending
        hinges), "clip_stiffness" (jaw springs).
    """

    group: str = "SPC"
    task: str = "T1"
    n_segments: int = 8
    layout: cable_scene.CellLayout = cable_scene.CellLayout()
    duration: float = 6.0
    control_dt: float = 0.02
    timestep: float = 0.002
    iterations: int = 6
    ls_iterations: int = 8
    cone: str = "elliptic"
    accel_fraction: float = 0.15
    settle_time: float = 0.6
    start_tolerance: float = 2e-3
    velocity_margin: float = 0.9
    ik_iterations: int = 8
    ik_tolerance: float = 5e-4
    randomise: tuple[tuple[str, float], ...] = (
        ("friction", 0.25),
        ("cable_stiffness", 0.25),
        ("clip_stiffness", 0.25),
    )

    def __post_init__(self):
        if self.group not in cable_scene.GROUPS:
            raise ValueError(f"unknown cable group {self.group!r}; choose one of {sorted(cable_scene.GROUPS)}")
        if self.task not in TASKS:
            raise ValueError(f"unknown task {self.task!r}; choose one of {TASKS}")
        ratio = self.control_dt / self.timestep
        if not (self.timestep > 0 and ratio >= 1 and abs(ratio - round(ratio)) < 1e-6):
            raise ValueError(
                f"control_dt {self.control_dt} must be a positive multiple of timestep {self.timestep}"
            )
        if not self.duration >= 10 * self.control_dt:
            raise ValueError(f"duration must be at least 10 control steps, got {self.duration} s")
        if not 0 < self.accel_fraction <= 0.5:
            raise ValueError(f"accel_fraction must be in (0, 0.5], got {self.accel_fraction}")
        if self.settle_time < 0 or self.start_tolerance <= 0 or not 0 < self.velocity_margin <= 1:
            raise ValueError("settle_time >= 0, start_tolerance > 0 and velocity_margin in (0, 1] required")
        known = {"friction", "cable_stiffness", "clip_stiffness"}
        for name, width in self.randomise:
            if name not in known or not 0 <= width < 1:
                raise ValueError(f"randomise: {name!r}={width}; names {sorted(known)}, widths in [0, 1)")

    @property
    def substeps(self) -> int:
        return int(round(self.control_dt / self.timestep))

    @property
    def n_k(self) -> int:
        return int(round(self.duration / self.control_dt))


def workspace(layout: cable_scene.CellLayout = cable_scene.CellLayout()):
    """The box path points must stay in: ``(low [3], high [3])`` m, world frame.

    It spans the cell from 5 cm behind the connector to 5 cm past the last clip, 10 cm to
    either side of the route, and from 5 mm under the table top (the TCP presses the cable
    down past a clip's jaws to the table; the fingers have no contact with the table) to 15 cm
    above it.
    """
    xy = np.array([layout.connector[:2], *layout.clips])
    low = np.array([xy[:, 0].min() - 0.10, xy[:, 1].min() - 0.05, -0.005])
    high = np.array([xy[:, 0].max() + 0.10, xy[:, 1].max() + 0.05, 0.15])
    return low, high


def taught_path(group: str = "SPC", task: str = "T1", layout: cable_scene.CellLayout = cable_scene.CellLayout()):
    """The default taught path of a task, n_T = 11 points as in the paper (Sec. III-A, Fig. 5).

    Like the paper's SPC T1 example: the start grips the cable near the connector (T1) or
    just past clip 1 (T2, where T1 ends); one user waypoint P_w5 in the middle says which way
    to go (1 cm above the cable's height at the connector for T1, lifting the cable off the
    table; 1 cm above the table for T2, so the cable is not pulled up out of clip 1); two
    fixed waypoints P_w8, P_w9 over the target clip, 3 cm and 1.2 cm above the table, line
    the cable up for the insertion; the end P_e presses it down 1 cm past the clip centre
    (the fingers beside the clip) to 3 mm below the cable's seated centre height, which snaps
    it under the jaws. Points 1-4 and 6-7 are linear interpolations.

    Returns:
      ``(points [11, 3] m, mutable [9] bool)``: mutable waypoints are P_w1..P_w7 (P_w5 is the
      user's, mutable as in the paper), P_w8 and P_w9 are fixed.
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose one of {TASKS}")
    radius = cable_scene.GROUPS[group].diameter / 2
    ex, ey, ez = layout.connector
    (c1x, c1y), (c2x, c2y) = layout.clips
    beyond = 0.01
    end1 = np.array([c1x, c1y + beyond, radius - 3e-3])
    if task == "T1":
        start = np.array([ex, ey + 0.06, ez + 0.015])
        cx, cy = c1x, c1y
    else:
        start = end1
        cx, cy = c2x, c2y
    end = np.array([cx, cy + beyond, radius - 3e-3])
    w8 = np.array([cx, cy + beyond - 0.01, 0.03])
    w9 = np.array([cx, cy + beyond, 0.012])
    w5 = 0.5 * (start + w8)
    w5[2] = (0.015 if task == "T1" else 0.0) + 2 * radius + 0.01
    points = np.stack(
        [start]
        + [start + (w5 - start) * t for t in (0.2, 0.4, 0.6, 0.8)]
        + [w5]
        + [w5 + (w8 - w5) * t for t in (1 / 3, 2 / 3)]
        + [w8, w9, end]
    )
    mutable = np.array([True] * 7 + [False, False])
    return points, mutable


@dataclasses.dataclass(frozen=True)
class Rollout:
    """Everything one batch of executions produced (leading axis B).

    Attributes:
      forces: [B, n_k, 3] tared wrist force, world frame, N (module docstring, step 4).
      reached: [B] bool, the path was executed (module docstring).
      ik_ok: [B] bool, the path is reachable (IK, velocity limits, workspace, start point).
      diverged: [B] bool, the physics blew up at some control step.
      tcp: [B, n_k, 3] measured TCP position, m.
      cable: [B, n_segments + 1, 3] cable polyline (segment starts and tip) at the end, m.
      inserted: [B, 2] bool, the cable lies under the jaws of clip 1 / clip 2 at the end.
    """

    forces: jax.Array
    reached: jax.Array
    ik_ok: jax.Array
    diverged: jax.Array
    tcp: jax.Array
    cable: jax.Array
    inserted: jax.Array


jax.tree_util.register_dataclass(
    Rollout, data_fields=[f.name for f in dataclasses.fields(Rollout)], meta_fields=[]
)


class CableExecutor:
    """Runs batches of paths in the cable cell (the GA executor protocol, `mjxassembly.ga.protocol`).

    Args:
      config: `CableConfig` (group, task, timing, randomisation).
      engine: physics engine, "mjx", "c" or None (`physics.default_engine`).
      nthread: C-engine threads (None: all).

    Attributes:
      n_k: force samples per path.
      config, model (`physics.Model`), mj_model, chain (`kinematics.Chain` to ``panda_tcp``).
      start_point: [3] the task's start TCP position (m).
    """

    def __init__(self, config: CableConfig = CableConfig(), engine: Optional[str] = None,
                 nthread: Optional[int] = None):
        self.config = config
        self.mj_model = cable_scene.load_cable(
            config.group, config.n_segments, config.layout, timestep=config.timestep,
            iterations=config.iterations, ls_iterations=config.ls_iterations, cone=config.cone)
        self.model = physics.make_model(self.mj_model, engine=engine, nthread=nthread)
        m = self.mj_model
        self.n_k = config.n_k
        self.chain = kinematics.Chain.from_model(m, site="panda_tcp", joints=ARM_JOINTS)
        self._arm_qpos = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        self._arm_act = np.array([m.actuator(j).id for j in ARM_JOINTS])
        if self.model.nu != len(ARM_JOINTS):
            raise ValueError(f"the cable scene must actuate exactly the arm joints, got nu={self.model.nu}")
        self._velocity_limit = np.asarray(m.numeric("panda_velocity_limits").data)
        self._ft_site = m.site("panda_ft").id
        self._tcp_site = m.site("panda_tcp").id
        self._force = self.model.sensor_slice("panda_ft_force")
        hand = m.body("panda_hand").id
        self._gripper_weight = float(m.body_subtreemass[hand]) * np.asarray(m.opt.gravity)
        self._cable_sites = np.array(
            [m.site(f"cable_s{i}").id for i in range(config.n_segments)] + [m.site("cable_tip").id]
        )
        self._ws_low, self._ws_high = workspace(config.layout)
        self._friction_geoms = np.array(
            [m.geom(n).id for n in ("panda_left_pad", "panda_right_pad", "panda_press_pad", "table")]
            + [m.geom(f"clip{k}_{s}").id for k in (1, 2) for s in ("left", "right")]
        )
        self._cable_joints = np.array([j for j in range(m.njnt) if m.joint(j).name.startswith("cable_j")])
        self._jaw_joints = np.array([m.joint(f"clip{k}_{s}").id for k in (1, 2) for s in ("left", "right")])
        self._start_qpos, self.start_point = _start_state(self, config)

    # --- the executor protocol ---------------------------------------------------------------

    def execute(self, waypoints: jax.Array, key: jax.Array, physics_params: Any = None):
        """Run a batch of paths.

        Args:
          waypoints: [B, n_T, 3] path points from start to end inclusive (m, world frame).
          key: PRNG key (unused: the execution is deterministic given the physics params).
          physics_params: None or `sample_params(key, B)`.

        Returns:
          ``forces [B, n_k, 3]`` (N, world frame, tared; module docstring) and ``reached [B]``.
        """
        out = self.rollout(waypoints, physics_params)
        return out.forces, out.reached

    def sample_params(self, key: jax.Array, batch: int) -> dict:
        """Randomised physics for `batch` executions (the redundancy of Sec. II-C).

        Each execution scales, independently and uniformly within ``1 +- width`` of
        `CableConfig.randomise`: the sliding friction of the guide pads, the table and the clip
        jaws (one factor per geom), the bending stiffness of the whole cable (one factor), and
        the spring stiffness of each jaw (one factor per jaw).

        Returns:
          ``{"geom_friction": [B, ngeom, 3], "jnt_stiffness": [B, njnt]}`` (physics params).
        """
        widths = dict(self.config.randomise)
        m = self.mj_model
        k_fr, k_cable, k_jaw = jax.random.split(key, 3)

        def factor(k, shape, width):
            return 1.0 + width * jax.random.uniform(k, shape, minval=-1.0, maxval=1.0)

        friction = jnp.broadcast_to(jnp.asarray(m.geom_friction, jnp.float32), (batch, m.ngeom, 3))
        scale = factor(k_fr, (batch, len(self._friction_geoms)), widths.get("friction", 0.0))
        friction = friction.at[:, self._friction_geoms, 0].multiply(scale)
        stiffness = jnp.broadcast_to(jnp.asarray(m.jnt_stiffness, jnp.float32), (batch, m.njnt))
        cable = factor(k_cable, (batch, 1), widths.get("cable_stiffness", 0.0))
        stiffness = stiffness.at[:, self._cable_joints].multiply(cable)
        jaw = factor(k_jaw, (batch, len(self._jaw_joints)), widths.get("clip_stiffness", 0.0))
        stiffness = stiffness.at[:, self._jaw_joints].multiply(jaw)
        return {"geom_friction": friction, "jnt_stiffness": stiffness}

    # --- details -------------------------------------------------------------------------------

    def rollout(self, waypoints: jax.Array, physics_params: Any = None) -> Rollout:
        """Like `execute`, with the diagnostics of `Rollout`. waypoints [B, n_T, 3]."""
        waypoints = jnp.asarray(waypoints, jnp.float32)
        if waypoints.ndim != 3 or waypoints.shape[-1] != 3 or waypoints.shape[1] < 2:
            raise ValueError(f"waypoints must be [B, n_T >= 2, 3], got shape {waypoints.shape}")
        batch = waypoints.shape[0]
        if physics_params is None:
            physics_params = {}
        for name, value in physics_params.items():
            if jnp.shape(value)[0] != batch:
                raise ValueError(f"physics_params[{name!r}] has leading axis {jnp.shape(value)[0]}, expected {batch}")
        return jax.vmap(self._one)(waypoints, physics_params)

    def plan(self, points: jax.Array):
        """Joint targets for one path: ``(q [n_k, 7] rad, ok [] bool)`` (module docstring, 1-2).

        points [n_T, 3] m. Pure and vmap-safe.
        """
        cfg = self.config
        targets = _polyline_samples(points, cfg.n_k, cfg.accel_fraction)
        solve = kinematics.SolveConfig(max_iters=cfg.ik_iterations, pos_tol=cfg.ik_tolerance, rot_tol=5e-3)
        rot = jnp.asarray(TOOL_ROT, jnp.float32)
        q_start = jnp.asarray(self._start_qpos[self._arm_qpos], jnp.float32)

        def step(q_prev, target):
            q, ok, _ = kinematics.solve_ik(self.chain, q_prev, target, rot, solve)
            return q, (q, ok)

        _, (q, ok) = jax.lax.scan(step, q_start, targets)
        dq = jnp.abs(jnp.diff(jnp.concatenate([q_start[None], q]), axis=0))
        fast = jnp.any(dq > cfg.velocity_margin * self._velocity_limit * cfg.control_dt)
        inside = jnp.all((points >= self._ws_low - 1e-6) & (points <= self._ws_high + 1e-6))
        at_start = jnp.linalg.norm(points[0] - self.start_point) <= cfg.start_tolerance
        return q, jnp.all(ok) & ~fast & inside & at_start

    def _one(self, points, params):
        cfg = self.config
        q_plan, ik_ok = self.plan(points)
        model = self.model
        state = model.reset(jnp.asarray(self._start_qpos, jnp.float32),
                            ctrl=jnp.asarray(self._start_qpos[self._arm_qpos], jnp.float32),
                            params=params or None)
        weight = jnp.asarray(self._gripper_weight, jnp.float32)

        def step(state, q_target):
            state = model.step(state, q_target, cfg.substeps)
            rot = state.site_xmat[self._ft_site]
            force = rot @ state.sensordata[self._force] + weight
            return state, (force, state.site_xpos[self._tcp_site], state.diverged)

        state, (forces, tcp, diverged) = jax.lax.scan(step, state, q_plan)
        diverged = jnp.any(diverged)
        forces = jnp.where(diverged, jnp.nan, forces)
        cable = state.site_xpos[self._cable_sites]
        return Rollout(
            forces=forces,
            reached=ik_ok & ~diverged,
            ik_ok=ik_ok,
            diverged=diverged,
            tcp=tcp,
            cable=cable,
            inserted=_inserted(cable, self.config),
        )


def _trapezoid(t, accel_fraction):
    """Path parameter s(t) in [0, 1] of a trapezoidal speed profile, t in [0, 1]."""
    ta = accel_fraction
    vmax = 1.0 / (1.0 - ta)
    acc = vmax / ta
    s_acc = 0.5 * acc * t**2
    s_cruise = 0.5 * acc * ta**2 + vmax * (t - ta)
    s_dec = 1.0 - 0.5 * acc * (1.0 - t) ** 2
    return jnp.where(t < ta, s_acc, jnp.where(t <= 1.0 - ta, s_cruise, s_dec))


def _polyline_samples(points, n_k, accel_fraction):
    """[n_k, 3] points along the polyline at times k / n_k (k = 1..n_k), trapezoid in arc length."""
    legs = jnp.linalg.norm(jnp.diff(points, axis=0), axis=-1)
    cum = jnp.concatenate([jnp.zeros(1, points.dtype), jnp.cumsum(legs)])
    total = cum[-1]
    t = jnp.arange(1, n_k + 1, dtype=points.dtype) / n_k
    s = _trapezoid(t, accel_fraction) * total
    leg = jnp.clip(jnp.searchsorted(cum, s, side="right") - 1, 0, points.shape[0] - 2)
    frac = jnp.where(legs[leg] > 0, (s - cum[leg]) / jnp.where(legs[leg] > 0, legs[leg], 1.0), 0.0)
    return points[leg] + jnp.clip(frac, 0.0, 1.0)[:, None] * (points[leg + 1] - points[leg])


def _inserted(cable, config: CableConfig):
    """[2] bool: the cable polyline [n + 1, 3] crosses each clip's plane y = y_clip under its jaws."""
    layout = config.layout
    diameter = cable_scene.GROUPS[config.group].diameter
    half_gap = layout.clip_gap * diameter / 2
    out = []
    for cx, cy in layout.clips:
        y = cable[:, 1]
        crosses = (y[:-1] - cy) * (y[1:] - cy) <= 0
        dy = jnp.where(jnp.abs(y[1:] - y[:-1]) > 1e-9, y[1:] - y[:-1], 1e-9)
        frac = jnp.clip((cy - y[:-1]) / dy, 0.0, 1.0)
        p = cable[:-1] + frac[:, None] * (cable[1:] - cable[:-1])
        under = (jnp.abs(p[:, 0] - cx) <= half_gap + layout.jaw_radius) & (p[:, 2] <= diameter)
        out.append(jnp.any(crosses & under))
    return jnp.stack(out)


def _thread_cable(mj_model, config: CableConfig, tcp):
    """Cable hinge angles of a cable straight from the connector through `tcp` [3], then along +y."""
    layout = config.layout
    seg = layout.cable_length / config.n_segments
    exit_ = np.asarray(layout.connector, float)
    d = tcp - exit_
    dist = np.linalg.norm(d)
    d = d / dist
    qpos = {}
    # segment 0 frame: Rz(90 deg) Rz(yaw) Ry(pitch); its x axis is (cos(90+yaw) cos p, sin(90+yaw) cos p, -sin p)
    yaw = np.arctan2(d[1], d[0]) - np.pi / 2
    pitch = -np.arcsin(d[2])
    qpos["cable_j0_yaw"], qpos["cable_j0_pitch"] = yaw, pitch
    # the first segment whose start lies past the TCP turns back to horizontal +y
    turn = int(np.floor(dist / seg)) + 1
    if turn < config.n_segments:
        rz = lambda a: np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        ry = lambda a: np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
        r = rz(np.pi / 2) @ rz(yaw) @ ry(pitch)
        v = r.T @ np.array([0.0, 1.0, 0.0])
        qpos[f"cable_j{turn}_yaw"] = np.arctan2(v[1], v[0])
        qpos[f"cable_j{turn}_pitch"] = -np.arcsin(np.clip(v[2], -1, 1))
    return qpos


def _host_ik(mj_model, kin, arm_qpos, arm_dof, site, q0, target_pos, target_rot, iters=200, tol=1e-6):
    """Damped least squares on MuJoCo's own kinematics (float64, host): q [7] or None."""
    q = np.array(q0, float)
    jp, jr = np.zeros((3, mj_model.nv)), np.zeros((3, mj_model.nv))
    lower, upper = mj_model.jnt_range[[mj_model.jnt_qposadr.tolist().index(a) for a in arm_qpos]].T
    for _ in range(iters):
        kin.qpos[arm_qpos] = q
        mujoco.mj_kinematics(mj_model, kin)
        mujoco.mj_comPos(mj_model, kin)
        rot = kin.site_xmat[site].reshape(3, 3)
        err_rot = 0.5 * (np.cross(rot[:, 0], target_rot[:, 0]) + np.cross(rot[:, 1], target_rot[:, 1])
                         + np.cross(rot[:, 2], target_rot[:, 2]))
        err = np.concatenate([target_pos - kin.site_xpos[site], err_rot])
        if np.linalg.norm(err) < tol:
            return q
        mujoco.mj_jacSite(mj_model, kin, jp, jr, site)
        jac = np.vstack([jp, jr])[:, arm_dof]
        dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
        q = np.clip(q + dq / max(1.0, np.abs(dq).max() / 0.2), lower, upper)
    return None


def _start_state(executor: CableExecutor, config: CableConfig):
    """(qpos [nq], start TCP position [3]) of the task, computed once with MuJoCo C (float64).

    T1: the arm at the taught T1 start (IK from the Panda's home pose), the cable straight
    from the connector through the TCP and then along +y (`_thread_cable`), the press pad at
    its upper stop, left to settle for `settle_time`. T2: that state after the taught T1 path,
    run on the host at `CableExecutor.plan`'s timing (the same polyline samples) with the
    float64 host IK `_host_ik` warm-started at each sample, settled again.
    """
    m = executor.mj_model
    data, kin = mujoco.MjData(m), mujoco.MjData(m)
    arm_qpos = executor._arm_qpos
    arm_dof = np.array([m.joint(j).dofadr[0] for j in ARM_JOINTS])
    site = executor._tcp_site
    t1_points, _ = taught_path(config.group, "T1", config.layout)
    start = t1_points[0]
    home = np.asarray(m.numeric("panda_home").data, float)
    q_arm = _host_ik(m, kin, arm_qpos, arm_dof, site, home, start, TOOL_ROT)
    if q_arm is None:
        raise ValueError(f"the T1 start point {start} is not reachable with the tool orientation")
    data.qpos[arm_qpos] = q_arm
    data.qpos[m.joint("panda_press").qposadr[0]] = m.jnt_range[m.joint("panda_press").id][0]
    for name, value in _thread_cable(m, config, start).items():
        data.qpos[m.joint(name).qposadr[0]] = value
    data.ctrl[executor._arm_act] = q_arm
    settle = max(int(round(config.settle_time / config.timestep)), 1)
    mujoco.mj_step(m, data, nstep=settle)
    if config.task == "T2":
        targets = np.asarray(_polyline_samples(jnp.asarray(t1_points), config.n_k, config.accel_fraction))
        q = q_arm
        for target in targets:
            q = _host_ik(m, kin, arm_qpos, arm_dof, site, q, target, TOOL_ROT, iters=20, tol=1e-7)
            if q is None:
                raise ValueError("the taught T1 path is not executable; cannot build the T2 start state")
            data.ctrl[executor._arm_act] = q
            mujoco.mj_step(m, data, nstep=config.substeps)
        mujoco.mj_step(m, data, nstep=settle)
        start = taught_path(config.group, "T2", config.layout)[0][0]
    if not np.all(np.isfinite(data.qpos)) or data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number:
        raise ValueError("the start state diverged while settling")
    return data.qpos.copy(), np.asarray(start, np.float32)
