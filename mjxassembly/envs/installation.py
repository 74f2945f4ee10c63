"""The window-hardware installation task as a batched environment (thesis Sec. 3.4-3.5).

UR5e-1 (suction cup) must reach a handling point of the hardware -- any of its 29 connectors,
within 15 mm, full tolerance on rotation (Sec. 3.3.3) -- without touching UR5e-2, the window
frame or the hardware too fast, while UR5e-2 (screwdriver) moves to or holds its screw point.
:class:`InstallationEnv` is a ``brax.envs.Env`` (``reset(rng) -> State``,
``step(state, action) -> State``, one environment, vmap for batches) over
:mod:`mjxassembly.physics`, so the same code runs on MJX (GPU) and on MuJoCo C (CPU).

Episode (Sec. 3.4.2, 3.4.5, Figs. 19-20):

* **reset** draws the hardware and every initial condition from the *curriculum vector*
  ``state.info["curriculum"]`` (:mod:`mjxassembly.envs.installation_task`; layout in
  :func:`~mjxassembly.envs.installation_task.curriculum_slice`), solves the IK of both arms
  (:func:`mjxassembly.kinematics.solve_ik`) and checks the initial configuration for contacts
  with one physics forward pass, and that the hardware still rests on its frame member at the
  drawn ``hardware_z`` (not inside a jamb, not off the sill: ``_shift_range``, computed once
  from MuJoCo signed distances, since hardware and frame never collide in the simulation), and
  that both arms are clear of singularities and joint limits at rest (sigma_min at least
  ``start_singular_value``, so the first step's velocity IK can succeed).
  ``reset_candidates`` draws are evaluated at once (vmapped) and
  the first valid one is taken (rejection sampling with a bound: up to ``reset_rounds`` such
  rounds); ``metrics["reset_rejections"]`` counts the invalid draws before it, and
  ``metrics["reset_failed"]`` is 1 if no draw of any round was valid (the start is then an
  invalid draw, the last round's first: a curriculum that admits no valid start).
* **step** scales the action ``(Vx, Vy, Vz, Rx, Ry, Rz)`` in [-1, 1] (Eq. 3-8) to the speed
  limits, turns it into joint velocities by damped least squares
  (:func:`mjxassembly.kinematics.velocity_ik`), integrates them into the position-servo
  targets and runs ``substeps`` physics steps. UR5e-2 follows a scripted straight line (LIN)
  from its initial point to the target screw point from the first step on when the curriculum
  says it moves (``ur2_moves``), tracked by the same velocity IK; otherwise it holds its pose.
* **observation**: 39 x 6 rows of Table 3-3 flattened to 234 (:meth:`InstallationEnv.observe`).
* **reward**: R1, R2 or R3 (Eq. 3-10, 3-12, 3-13), ``InstallationConfig.reward``.
* **done**: success, collision, cup crash, no IK solution, 100 steps
  (:func:`~mjxassembly.envs.installation_task.termination`).

Auto-reset semantics (the env resets itself; ``InstallationEnv.auto_reset`` is True):

* After a terminal step the returned state is already the first state of a fresh episode
  (``data``, ``obs`` and the episode counters belong to it), while ``reward``, ``done``,
  ``metrics`` and ``info["truncation"]`` describe the transition that just ended.
* ``info["next_obs"]`` is always the observation the transition reached, before any reset:
  equal to ``obs`` when ``done`` is 0, the terminal observation when it is 1. A learner stores
  ``(obs_t, a_t, reward, info["next_obs"], done, info["truncation"])`` and bootstraps through
  ``next_obs`` on truncation (``truncation`` = 1: the 100-step limit, not a terminal state).
* ``info["valid"]`` is 0 for a transition that is not one: the simulation diverged (NaN/Inf or
  runaway acceleration, :attr:`mjxassembly.physics.PhysicsState.diverged`) or produced a
  non-finite observation. Such a step returns ``done = 1``, ``reward = 0``,
  ``next_obs`` = the last valid observation, ``metrics["diverged"] = 1``, and a fresh episode;
  drop it from the replay buffer.
* The fresh episode is *not* a cached first state: the env keeps ``candidates_per_step``
  initial-state draws from the current curriculum in progress (``state.task.draws``). Every
  step gives each ``ik_iterations_per_step`` more IK iterations and checks it with one physics
  forward pass (on MJX one extra substep of the step's physics loop,
  ``InstallationConfig.fuse_draw_check``); a draw is decided once its IK converged (then valid if it passes the checks above) or used
  ``ik_iterations`` (rejected) and is then replaced with a fresh draw. The first valid one
  becomes the next episode's start (the "pending" start in ``state.task``). Drawing ahead
  costs a few IK iterations and one forward pass per step instead of a bounded IK loop and
  ``reset_candidates`` forward passes at every reset (under vmap both branches of a reset
  would run every step). If an episode ends before any valid draw was found, the previous
  episode's start is reused and ``metrics["reset_reused"]`` is 1. Rejected draws are counted
  in ``metrics["reset_rejections"]`` of the episode they start. :meth:`InstallationEnv
  .set_curriculum` replaces the curriculum and discards the pending start and the draws.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env
from flax import struct

from mjxassembly import kinematics, physics, spatial
from mjxassembly.envs import installation_task as task
from mjxassembly.envs.installation_task import (
    CURRICULUM_SIZE,
    HARDWARE,
    MAX_SCREWS,
    N_CONNECTORS,
    OBS_ROWS,
    FailureCause,
    RewardConfig,
)

__all__ = [
    "Episode",
    "InstallationConfig",
    "InstallationEnv",
    "State",
    "TaskState",
    "default_config",
    "make_gymnasium_env",
]

ARM_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
"""UR5e joint names without the ``ur1_`` / ``ur2_`` prefix (scene naming contract)."""
UR2_OBS_SITES = ("ur2_tip",) + tuple(f"ur2_j{i}" for i in range(1, 7)) + ("ur2_plate",)
"""Table 3-3 rows 2-9: the UR5e-2 end point, its six joint centres and the connection plate."""

REWARDS = ("r1", "r2", "r3")
SHAPING_TARGETS = ("best", "nearest")
CONNECTOR_ORDERS = ("shuffle", "sorted", "fixed")


OBSERVATIONS = ("task", "thesis")
"""Observation encodings of :class:`InstallationConfig` ``observation``."""

FRAMES = ("world", "tool")
"""Axes of the action twist and relative positions, :class:`InstallationConfig` ``frame``."""

STEP_SCOPES = ("arm_ik", "draw_ik", "physics", "observe", "outcome", "settle_draws", "auto_reset")
"""The ``jax.named_scope`` blocks of :meth:`InstallationEnv.step`, in order (what a profile of
the step is split by, ``benchmarks/env_profile.py --trace``)."""

_HALF_TURN_X = np.diag([1.0, -1.0, -1.0])
"""Rx(pi): turns a frame whose +z points out of a surface into the frame of a tool facing it
(+z into the surface), and the world frame into that of a tool pointing straight down."""

@dataclasses.dataclass(frozen=True)
class InstallationConfig:
    """Settings of :class:`InstallationEnv`. Units: m, rad, s."""

    reward: str = "r3"
    """Reward version: ``"r1"`` (Eq. 3-10), ``"r2"`` (Eq. 3-12) or ``"r3"`` (Eq. 3-13, the one
    that trained best in the thesis, Sec. 4.1)."""
    reward_config: RewardConfig = RewardConfig()
    """Ranges of the thesis' ``normalize`` / ``exp_normalize`` (see :class:`RewardConfig`)."""
    shaping_target: str = "best"
    """Which connector ``m`` the reward's shaping terms (distance, axis angle, ``D_cs``) refer
    to. ``"nearest"``: Eq. (3-9) as printed, the connector nearest the tool. ``"best"``
    (default): the one whose shaping cost (distance term + angle term of the chosen reward,
    :func:`~mjxassembly.envs.installation_task.shaping_cost`) is lowest, so the shaping term is
    the best over all connectors and continuous in the state. Measured in the fixed setting
    of Sec. 4.1 with ``"nearest"``: four connectors on two faces of a ramp edge start 76 mm from
    the tool, and the first 0.5 mm of any motion makes one on the top face (90 deg from the cup
    axis) the nearest, so r_t drops from 1.47 to 0.67 per step and stays there along a straight
    approach down to the capture radius: moving towards the goal costs 0.8 a step and holding
    still pays most. Success is unaffected: any connector within ``success_distance``. What it
    does to learning is in benchmarks/RESULTS.md ("Seed dependence"): it did not make the fixed
    setting's failing seeds learn."""
    singularity_penalty: float = 0.0
    """Weight ``w`` of a per-step penalty for UR5e-1 near a singularity, subtracted from the
    reward (not the thesis: 0, off, by default): ``w clip(1 - sigma_min / singularity_onset,
    0, 1)`` with ``sigma_min`` the smallest singular value of UR5e-1's Jacobian at its new
    servo target, the one the next step's velocity IK checks against ``IKConfig
    .min_singular_value`` (0.01, below which the episode ends in ``NO_IK``). Why: in Task 1's
    last stage the remaining ``NO_IK`` endings (about 2 % of episodes, benchmarks/RESULTS.md,
    "the remaining IK failures") come 5-28 steps after a start with sigma_min 0.035-0.12, as
    the elbow folds on the approach to the ramp; the terminal failure is the only signal of
    that, and it comes in a few percent of episodes. The penalty gives the critic the gradient
    on every step inside ``singularity_onset``. At the default onset and ``w = 1`` it costs
    0.83 a step at sigma_min = 0.01, against R3's shaping of up to about 2 a step."""
    singularity_onset: float = 0.06
    """``sigma_min`` (m) below which :attr:`singularity_penalty` starts (it must exceed
    ``IKConfig.min_singular_value``, 0.01). Measured on Task 1's last stage with the scripted
    approach (RESULTS.md, eleventh session): starts at sigma_min 0.03-0.05 ended in ``NO_IK``
    in 4 of 12 episodes, at 0.05-0.1 in 5 of 49, at 0.1 and above in 3 of 96."""
    approach_penalty: float = 0.0
    """Weight ``w`` of a per-step penalty for approaching the hardware fast, subtracted from
    the reward (not the thesis: 0, off, by default): ``w clip(1 - d / approach_onset, 0, 1)
    clip((v - approach_safe_speed) / (crash_speed - approach_safe_speed), 0, 1)`` with ``d``
    the tool's distance (m) to the nearest connector of the episode's hardware (Eq. 3-9's
    ``min D_ec``, the one success is measured by) and ``v`` the tool speed over the control
    step (m/s), the one a cup crash is judged by
    (:func:`~mjxassembly.envs.installation_task.approach_penalty`). Why: the cup touching the
    hardware faster than ``crash_speed`` ends the episode, and that terminal failure is the
    only signal against it; in Task 2 seed 1's evaluation (RESULTS.md, "Twenty-fourth
    session") 5.5-5.7 % of the operator's episodes ended in cup crashes, its main failure
    (collisions with UR5e-2: 1.0 %). The penalty gives the critic a gradient on every fast
    step near the hardware, before the touch. At ``w = 1`` it costs at most 1 a step (at the
    connector, at ``crash_speed`` or faster), against R3's shaping of up to about 2 a step. The
    noiseless :meth:`InstallationEnv.scripted_action` at its defaults (0.15 m/s x d / 50 mm
    inside 50 mm, at least 0.0375 m/s) pays up to about 0.67 a step at ``w = 1``, at d = 17 mm
    where its speed falls to ``crash_speed``. Not yet measured in training."""
    approach_speed_limit: float = 0.0
    """Cap (m/s) on UR5e-1's commanded linear tool speed while the tool is within
    :attr:`approach_onset` of the nearest connector of the episode's hardware (at the start of
    the control step); 0: off, the thesis (not in it). Inside the onset the twist's linear part
    is scaled down to this norm when it is faster, its direction kept
    (:func:`~mjxassembly.envs.installation_task.limit_speed`), as an industrial cell slows a
    robot near contact; :attr:`approach_angular_limit` caps the angular part. Why: a cup crash
    is the cup touching the hardware faster than ``crash_speed``. The caps act on every
    caller's actions (policy, scripted exploration); ``evaluate.py --approach-speed-limit``
    applies them to a run that trained without them. Measured so on Task 2 seed 1's kept actor
    (RESULTS.md, Task 2, "Twenty-fifth session", 256 episodes each): the linear cap alone at
    0.04 m/s took the operator's cup crashes from 5.9 to 1.6 % but the hinge track from 95.7 to
    70.7 % (the cup swinging into the frame); with 0.3 rad/s on the angular part as well,
    crashes 0.4 %, hinge track / operator / ramp 87.5 / 94.5 / 96.5 % (95.7 / 93.8 / 98.4 %
    without caps), the loss mostly UR5e-2 reaching the slowed arm. Trained with once (Task 2
    seed 1 at 0.04 / 0.3, twenty-ninth session): the hinge track and operator passed stages
    1-5 (stage 6 at 384k env steps, 256k without caps), but the ramp, whose stage-6 starts
    lie inside the onset, never left its new-task exploration (uniformly random actions
    capped to 0.04 m/s reached it once in 4,353 episodes), so the curriculum stayed at
    stage 6; hence ``CurriculumConfig.new_task_explore_episodes``."""
    approach_angular_limit: float = 0.0
    """Cap (rad/s) on UR5e-1's commanded angular tool speed inside :attr:`approach_onset`, the
    same way as :attr:`approach_speed_limit` (0: no cap, the thesis; either cap works alone). Why:
    the twist turns the tool about its own centre, yet with the linear cap alone at 0.025 m/s
    the cup still hit the operator at 56-91 mm/s while the policy turned it at 0.74-1.26
    rad/s: 7 crashes in 256 operator episodes, 17 without caps; with 0.2 rad/s on the turn as
    well, none (``benchmarks/crash_steps.py``; RESULTS.md, Task 2, "Twenty-fifth session").
    The servos' lag behind the commanded joint motion is the likely cause: the wrist sits
    0.1-0.2 m from the cup, so a lagging turn moves the cup."""
    approach_onset: float = 0.05
    """Distance ``d`` (m) to the nearest connector inside which :attr:`approach_penalty`
    starts, rising linearly to its full weight at the connector, and inside which
    :attr:`approach_speed_limit` holds (it must be > 0). The default
    is the 50 mm inside which :meth:`InstallationEnv.scripted_action` slows down: 3.3 times the
    15 mm capture radius ``success_distance``, 31 steps at ``crash_speed``."""
    approach_safe_speed: float = 0.025
    """Tool speed (m/s) at and below which :attr:`approach_penalty` is 0 (it must be below
    ``crash_speed``); the penalty rises linearly from here to its full weight at
    ``crash_speed``. The default is half the crash speed: 0.8 mm per 32 ms step, so a policy
    may still close the last 15 mm in about 19 steps without paying."""
    engine: str | None = None
    """Physics engine ``"mjx"`` or ``"c"``; None: MJX on a GPU, C otherwise."""
    window_mm: tuple[float, float] = (850.0, 600.0)
    """Window width and height (mm) of the generated scene, ``mjxassembly.scene
    .load_installation(*window_mm)``; the thesis' target model is 850 x 600 (Sec. 3.2)."""
    scene: str | None = None
    """MJCF path of an installation scene to use instead of the generated one (its storage
    table must be that of ``window_mm``); None: generate it."""
    ur1_setback: float = 0.0
    """UR5e-1's base moved this far (m, 0 to ``scene.UR1_SETBACK_MAX``) from the frame in the
    generated scene (``mjxassembly.scene.installation_xml``); 0: the thesis's bases 1 m apart.
    Not the thesis: on Task 1's last stage the scripted approach ended without IK (UR5e-1's
    folded elbow) in 22 of 340 episodes at 0, 3 of 289 at 0.15 m (RESULTS.md, eighteenth
    session); a policy trained at 0.15 m passed 98 % there, where the thesis station's
    levelled at 95-96 % (nineteenth session)."""
    substeps: int = 16
    """Physics steps per control step: 16 x 2 ms = 32 ms, the Webots basic time step of the
    thesis (Sec. 3.4.2)."""
    max_steps: int = 100
    """Episode limit ``ep_max`` (Sec. 3.4.1)."""
    max_linear_speed: float = 0.15
    """Tool speed at ``|a| = 1`` per axis (m/s). The thesis gives none; 0.15 m/s moves 4.8 mm
    per 32 ms step (a third of the 15 mm capture radius) and 0.48 m per episode, more than the
    farthest initial offset of the curricula (about 0.37 m)."""
    max_angular_speed: float = 0.8
    """Tool angular speed at ``|a| = 1`` per axis (rad/s): 2.6 rad per episode, enough to undo
    the largest initial rotation of the curricula (90 deg)."""
    max_joint_speed: float = math.pi
    """UR5e joint speed limit (rad/s, 180 deg/s, UR5e datasheet); also the range of R3's
    MotorD normalisation (``max_joint_speed x control period`` per step)."""
    success_distance: float = 0.015
    """Connector capture radius (m), the Webots connector tolerance of Sec. 3.3.3."""
    crash_speed: float = 0.05
    """The suction cup touching the hardware faster than this (m/s, tool speed over the control
    step) is a crash; slower touching is allowed (Sec. 3.5.1: "the sucker crushed into the
    hardware")."""
    scripted_speed: float = 1.0
    """Approach speed of :meth:`InstallationEnv.scripted_action` (fraction of
    ``max_linear_speed``) farther than 50 mm from its connector; inside that it slows in
    proportion to the distance, down to a quarter (0.0375 m/s at the defaults, under
    ``crash_speed``)."""
    scripted_clearance: float = 0.02
    """Height (m) above a side-facing connector that :meth:`InstallationEnv.scripted_action`
    aims at (times ``1 - max(n_z, 0)`` of the connector's axis n: 0 for a top face). The
    default is the suction cup's radius. Measured with noise 0.3 at full speed, no turn (16 envs, 300
    steps): Task 1 stage 1 83 % of 332 episodes succeed, the fixed setting of Sec. 4.1 80 %,
    stage 8 39 %; aiming at the connector itself, 2 %, 38 % and 34 % (the cup hits the sill)."""
    scripted_turn: float = 0.35
    """Orientation error (rad) above which :meth:`InstallationEnv.scripted_action`'s angular
    part turns the tool at full angular speed back to its hardware's nominal approach
    orientation (cup axis into the approached face, as a start without rotation has,
    :meth:`InstallationEnv._tool_pose`); a smaller error turns proportionally slower. 0: no
    turn (the angular part is the noise only). Measured with noise 0.3 (16 envs, 300 steps, one
    draw of each Task 1 stage's starts): stage 5 56 % -> 81 % of its episodes succeed, stage 8
    (Ry up to 50 deg, Rz +-60 deg) 39 % -> 61 %, stage 1 (no rotation) 83 % -> 85 %; 0.2 and
    0.6 rad gave the same within a few points; fewer collisions, a few more IK failures."""
    scripted_noise: float = 0.3
    """Standard deviation of the Gaussian noise :meth:`InstallationEnv.scripted_action` adds to
    each of its six action entries (before clipping to [-1, 1])."""
    ur2_speed: float = 0.1
    """Speed of UR5e-2's scripted LIN motion to the target screw point (m/s)."""
    ur2_standoff: float = 0.003
    """Distance of the screwdriver tip from the screw point along the screw axis (m), so the
    bit rests on the hole instead of inside the hardware."""
    connector_order: str = "shuffle"
    """Order of the 29 connector rows of every observation. ``"shuffle"`` (the thesis, Sec.
    3.4.5): a fresh random permutation every step, drawn with the env's key; ``"sorted"``:
    nearest to the tool first (ties kept in the scene's order), so the rows are a function
    of the state, the same for every permutation of the set; ``"fixed"``: the scene's order.
    Measured on the shuffled rows (RESULTS.md, "Seed dependence"): the actors of the seeds that
    never learned moved their deterministic action by a standard deviation of 0.43-0.68 (of
    the [-1, 1] range) when only the order of one state's connector rows was redrawn, seed 0's
    learned policy by 0.06-0.14."""
    observation: str = "task"
    """Encoding of the 39 x 6 observation rows (see :meth:`InstallationEnv.observe`).
    ``"thesis"``: Eq. (3-5) as printed, relative positions divided by the full reach range and
    raw Euler angles of ``R_tool^T R_site``. ``"task"`` (default): relative positions as
    ``tanh(rel / relative_scale)`` and orientations against reference frames, so the state
    around the goal reads near 0 and no feature jumps between -1 and +1 there. Measured on
    Task 1 stage 1 with ``"thesis"``: the 3 cm the tool must travel changed the features by
    about 0.01 (reach range 3.3 x 2.4 x 1.4 m), and seven Euler columns sat on +-pi (a cup
    facing a connector is a half turn from the connector's outward frame) and flipped sign
    under tiny rotations."""
    frame: str = "world"
    """Axes of UR5e-1's action twist and of the observation's relative positions (rows 1-38).
    ``"world"`` (the thesis): the robot base's. ``"tool"``: the suction tool's own (x, y, z;
    +z out of the cup), the twist applied about the tool centre in those axes and each
    relative position read as ``R_tool^T (p - p_tool)``. Then the picture around a handling
    point is the same for every hardware, whichever way its connectors face (the thesis
    blamed the ramp's failure in Task 2 on its connector directions, Sec. 4.4)."""
    relative_scale: float = 0.25
    """Scale ``s`` [m] of ``tanh(rel / s)`` in the ``"task"`` observation: slope 1/s at 0 (a
    3 cm offset reads 0.12), 0.96 at 0.5 m, so far points (UR5e-2's joints) stay inside
    (-1, 1) without a hard clip."""
    reset_candidates: int = 8
    """Initial-state draws evaluated at once by :meth:`InstallationEnv.reset`."""
    reset_rounds: int = 4
    """Rounds of ``reset_candidates`` draws :meth:`InstallationEnv.reset` tries at most until
    one is valid (a ``lax.while_loop``: a batch runs as many rounds as its hardest env needs,
    mostly one). In the last stages most draws are rejected: at Task 2's stage 11 all 8 draws
    of one round were invalid for about 1 % of hinge-track resets (the arms' start poses
    interpenetrating by up to 44 mm), which one round handed on as the start."""
    candidates_per_step: int = 1
    """Draws in progress at once for the next episode's start (see the module docstring)."""
    ik_iterations: int = 30
    """Iteration bound of the IK of one initial-state draw (:func:`mjxassembly.kinematics
    .solve_ik`), warm-started at a per-hardware seed configuration."""
    ik_iterations_per_step: int = 5
    """IK iterations a drawn-ahead start gets per control step
    (:func:`mjxassembly.kinematics.solve_ik_steps`); a draw that has not converged
    continues at the next step until it has used ``ik_iterations``. From the seeds, draws of
    the first and middle curriculum stages converge within 5 iterations (99-100 %, 512 draws
    per task), those of the last stages of Tables 3-4/3-6 in 33-60 % (within 10: 80-94 %),
    so a start is found within one or two steps, without the 30-iteration loop of
    :meth:`~InstallationEnv.reset` in every step."""
    fuse_draw_check: bool | None = None
    """Check the drawn-ahead starts inside the step's physics loop (``True``: ``substeps + n``
    single substeps, the first ``n`` from the draws' configurations; one physics graph to
    compile) instead of with a separate forward pass (``False``: ``physics.step`` with
    ``substeps`` plus ``physics.reset`` per draw). Same results; the cost differs by engine:
    fused, the MJX step compiles about a third fewer ops (a forward pass is a step's size),
    while the C engine pays one host callback per substep instead of two per step (at batch
    4, 8.8 ms instead of 1.2 ms of physics a step). None: fused for ``"mjx"``, separate for
    ``"c"``."""
    ik_position_tolerance: float = 1e-3
    """Reset IK position tolerance (m)."""
    ik_rotation_tolerance: float = 1e-2
    """Reset IK orientation tolerance (rad)."""
    start_singular_value: float = 0.03
    """Smallest singular value of each arm's Jacobian a start may have (at least the step's
    ``IKConfig.min_singular_value``, 0.01, below which a step ends the episode in
    ``NO_IK``); starts nearer a singularity are rejected like colliding ones. Before this
    check, 2 of 96 Task 1 stage-5 and stage-8 episodes with UR5e-1 held still ended in
    ``NO_IK`` at their first step (UR5e-1 singular at its start, never UR5e-2). With the
    scripted approach in stage 8 (32 envs, 300 steps, 178 episodes), all 6 starts under 0.01
    failed so at step 0 and 10 of 15 in [0.01, 0.03) within 12 steps, against 12 of 157 at
    0.03 and above."""
    table_height: float = 0.0
    """z of the table/clamp plane (m); the lower bound of the reach box of Eq. (3-5)."""
    side_cup_margin: float = 0.005
    """Gap (m) between the suction cup and the surface a side-approached hardware (the ramp)
    is mounted on, at that hardware's reference point (see ``_hardware_frame``): the
    curricula's offsets are measured from there, so Task 1's first stage starts the cup this
    far above the sill. Measured on that stage (64 starts, C engine), a straight move along
    the cup axis at half speed with Gaussian noise (std 0.1 per action component) reached the
    ramp in 46 of 64 episodes at a 2 mm gap (the other 18 hit the sill) and in 64 of 64 at
    5 mm; with std 0.3, 22 and 44 of 64. Without noise both reach it in all 64. A learner's
    exploration noise is of that size, so at 2 mm even its best policy fails a third of its
    training episodes."""

    def __post_init__(self):
        if self.reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {self.reward!r}")
        if self.engine not in (None,) + physics.ENGINES:
            raise ValueError(f"engine must be None or one of {physics.ENGINES}, got {self.engine!r}")
        for name in ("substeps", "max_steps", "reset_candidates", "reset_rounds",
                     "candidates_per_step", "ik_iterations", "ik_iterations_per_step"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"InstallationConfig.{name} must be an int >= 1, got {value!r}")
        for name in ("max_linear_speed", "max_angular_speed", "max_joint_speed", "success_distance",
                     "crash_speed", "ur2_speed", "ik_position_tolerance", "ik_rotation_tolerance",
                     "relative_scale", "side_cup_margin", "start_singular_value", "approach_onset"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"InstallationConfig.{name} must be a positive number, got {value!r}")
        if not (isinstance(self.scripted_speed, (int, float)) and 0 < self.scripted_speed <= 1):
            raise ValueError(f"InstallationConfig.scripted_speed must be in (0, 1], got {self.scripted_speed!r}")
        if not (isinstance(self.scripted_clearance, (int, float)) and 0 <= self.scripted_clearance < 0.2):
            raise ValueError(f"InstallationConfig.scripted_clearance must be in [0, 0.2) m, got {self.scripted_clearance!r}")
        if not (isinstance(self.scripted_turn, (int, float)) and 0 <= self.scripted_turn <= math.pi):
            raise ValueError(f"InstallationConfig.scripted_turn must be in [0, pi] rad, got {self.scripted_turn!r}")
        if not (isinstance(self.scripted_noise, (int, float)) and math.isfinite(self.scripted_noise)
                and self.scripted_noise >= 0):
            raise ValueError(f"InstallationConfig.scripted_noise must be >= 0, got {self.scripted_noise!r}")
        if self.fuse_draw_check not in (None, True, False):
            raise ValueError(f"fuse_draw_check must be None or a bool, got {self.fuse_draw_check!r}")
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, got {self.observation!r}")
        if self.frame not in FRAMES:
            raise ValueError(f"frame must be one of {FRAMES}, got {self.frame!r}")
        if self.connector_order not in CONNECTOR_ORDERS:
            raise ValueError(
                f"connector_order must be one of {CONNECTOR_ORDERS}, got {self.connector_order!r}")
        if self.shaping_target not in SHAPING_TARGETS:
            raise ValueError(
                f"shaping_target must be one of {SHAPING_TARGETS}, got {self.shaping_target!r}")
        for name in ("singularity_penalty", "approach_penalty", "approach_speed_limit",
                     "approach_angular_limit"):  # 0: off
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"InstallationConfig.{name} must be a number >= 0 (0: off), got {value!r}")
        if not (isinstance(self.singularity_onset, (int, float)) and self.singularity_onset > 0.01):
            raise ValueError("InstallationConfig.singularity_onset must be > 0.01 m (the step's "
                             f"singular-value threshold), got {self.singularity_onset!r}")
        if not (isinstance(self.approach_safe_speed, (int, float)) and math.isfinite(self.approach_safe_speed)
                and 0 < self.approach_safe_speed < self.crash_speed):
            raise ValueError("InstallationConfig.approach_safe_speed must be > 0 and below crash_speed "
                             f"({self.crash_speed!r} m/s), got {self.approach_safe_speed!r}")
        if not self.ur2_standoff >= 0:
            raise ValueError(f"ur2_standoff must be >= 0, got {self.ur2_standoff!r}")
        from mjxassembly import scene

        scene.check_ur1_setback(self.ur1_setback)  # at construction, not first at scene build
        if self.ur1_setback and self.scene is not None:
            raise ValueError("ur1_setback moves UR5e-1 in the generated scene; with scene="
                             f"{self.scene!r} edit that file instead")


def default_config() -> InstallationConfig:
    """A fresh default :class:`InstallationConfig` (Playground style: beside the env)."""
    return InstallationConfig()


# --------------------------------------------------------------------------------------------
# State
# --------------------------------------------------------------------------------------------


@struct.dataclass
class Episode:
    """Per-episode bookkeeping of one environment (scalars unless noted).

    Attributes:
      hardware: int32 index into :data:`HARDWARE`.
      target_screw: int32 0-based index of the target screw point (the observed one).
      q_cmd: [12] servo targets of UR5e-1 then UR5e-2 (rad), integrated from the velocity IK.
      ur2_start, ur2_goal: [3] UR5e-2 tip start and goal of the scripted LIN (m, world).
      ur2_rot: [3, 3] UR5e-2 tip orientation held along the LIN.
      tool_pos: [3] UR5e-1 tool position after the last step (m), for the crash speed.
      step: int32 steps taken in this episode.
      ret: float32 return so far.
      rejections: float32 invalid draws rejected before this episode's start was found.
    """

    hardware: jax.Array
    target_screw: jax.Array
    q_cmd: jax.Array
    ur2_start: jax.Array
    ur2_goal: jax.Array
    ur2_rot: jax.Array
    tool_pos: jax.Array
    step: jax.Array
    ret: jax.Array
    rejections: jax.Array


@struct.dataclass
class Start:
    """A validated initial state: physics at the start configuration and its episode."""

    data: physics.PhysicsState
    episode: Episode


@struct.dataclass
class Draw:
    """One initial-state draw from the curriculum whose IK may still be in progress.

    Attributes:
      hardware: [] int32 index into :data:`HARDWARE`.
      target_screw: [] int32 target screw index.
      hw_pos: [3] hardware position (m, world).
      target_pos: [3, 3] IK targets: UR5e-1 tool, UR5e-2 tip start, UR5e-2 tip goal (m).
      target_rot: [3, 3, 3] their orientations.
      q: [3, 6] IK iterates of the three targets (rad), seeds until iterated.
      iterations: [] int32 IK iterations used so far.
    """

    hardware: jax.Array
    target_screw: jax.Array
    hw_pos: jax.Array
    target_pos: jax.Array
    target_rot: jax.Array
    q: jax.Array
    iterations: jax.Array


@struct.dataclass
class TaskState:
    """Task state beyond the physics: the running episode and the next episode's start.

    Attributes:
      episode: the running :class:`Episode`.
      pending: the start the next episode will use.
      pending_fresh: [] bool, ``pending`` was drawn after the running episode's start (False:
        it is the running episode's own start, kept as the fallback).
      pending_rejections: [] float32 invalid draws since the last valid one.
      draws: :class:`Draw` with a leading axis ``[candidates_per_step]``, the draws in
        progress.
    """

    episode: Episode
    pending: Start
    pending_fresh: jax.Array
    pending_rejections: jax.Array
    draws: Draw


@struct.dataclass
class Controls:
    """What one `InstallationEnv.step` commands before its physics (`InstallationEnv._controls`)."""

    q_cmd: jax.Array  # [12] joint targets of UR5e-1 then UR5e-2 after this step's velocity IK
    ok1: jax.Array  # [] UR5e-1's velocity IK succeeded
    ok2: jax.Array  # [] UR5e-2's (its scripted LIN) did
    ik_code: jax.Array  # [2] int32 `kinematics.IKFailure` codes of the two arms
    draws: Draw  # [n] the next episode's draws after this step's IK iterations
    decided: jax.Array  # [n] draws whose IK converged or ran out of iterations
    draw_ok: jax.Array  # [n] draws whose IK converged


@struct.dataclass
class State:
    """Environment state (MuJoCo Playground layout plus the typed task state).

    Attributes:
      data: :class:`mjxassembly.physics.PhysicsState`.
      obs: [234] observation in [-1, 1].
      reward, done: [] float32 of the last transition.
      metrics: dict of [] float32 (see :meth:`InstallationEnv.step`).
      info: ``curriculum`` [144], ``rng`` (PRNG key), ``next_obs`` [234], ``truncation`` [],
        ``valid`` [] (module docstring).
      task: :class:`TaskState`.
    """

    data: physics.PhysicsState
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict
    info: dict
    task: TaskState

    @property
    def pipeline_state(self) -> physics.PhysicsState:
        """Brax's name for the physics state."""
        return self.data


COLLISION_PAIRS = (("ur1", "ur2"), ("ur1", "hardware"), ("ur1", "world"), ("cup", "ur2"),
                   ("cup", "world"))
"""Contact-group pairs that end an episode as a collision, in the bit order of
``metrics["collision_pairs"]`` (``ur1``: UR5e-1's links, ``cup``: its suction cup, ``ur2``:
UR5e-2 with the screwdriver, ``world``: the frame, sill, table and the rest of the cell). The cup
touching the hardware is a cup crash only above ``crash_speed``."""

IK_ARM_SHIFT = 32
"""``metrics["ik_failure"] = code1 + IK_ARM_SHIFT * code2``: the velocity-IK
:class:`~mjxassembly.kinematics.IKFailure` codes (bits below 32) of both arms, packed."""


def ik_failure_codes(values) -> tuple[np.ndarray, np.ndarray]:
    """``(UR5e-1, UR5e-2)`` int arrays of :class:`~mjxassembly.kinematics.IKFailure` codes of
    ``metrics["ik_failure"]`` values (any shape; 0, 0 where a transition did not end in
    ``NO_IK``)."""
    v = np.asarray(values).astype(np.int64)
    return v % IK_ARM_SHIFT, v // IK_ARM_SHIFT


def split_ik_failure(value) -> tuple[kinematics.IKFailure, kinematics.IKFailure]:
    """:func:`ik_failure_codes` of one value, as flags."""
    ur1, ur2 = ik_failure_codes(value)
    return kinematics.IKFailure(int(ur1)), kinematics.IKFailure(int(ur2))


METRIC_NAMES = (
    ("success", "failure_cause", "episode_length", "episode_return", "hardware", "diverged",
     "reset_rejections", "reset_reused", "reset_failed", "collision_pairs", "ik_failure")
    + tuple(f"done_{h}" for h in HARDWARE)
    + tuple(f"success_{h}" for h in HARDWARE)
)
"""Keys of ``State.metrics``; see :meth:`InstallationEnv.step`."""


# --------------------------------------------------------------------------------------------
# Scene geometry, resolved once
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Geometry:
    """Ids and constant geometry resolved from the MJCF names once (numpy)."""

    tool_site: int
    ur2_obs_sites: np.ndarray  # [8]
    connector_sites: np.ndarray  # [3, 29]
    screw_sites: np.ndarray  # [3, 6] (padded with the last screw)
    n_screws: np.ndarray  # [3]
    connector_local: np.ndarray  # [3, 29, 3] in the hardware body frame
    screw_local: np.ndarray  # [3, 6, 3]
    screw_axis_local: np.ndarray  # [3, 6, 3] screw +z in the body frame
    approach_local: np.ndarray  # [3, 3] handling reference point in the body frame
    frame_local: np.ndarray  # [3, 3, 3] columns X, Y, Z (DIST_FIELDS axes) in the body frame
    approach_axis: np.ndarray  # [3] 0 = X, 1 = Y
    hw_mocap: np.ndarray  # [3] mocap ids of the hardware bodies
    final_pos: np.ndarray  # [3, 3]
    final_quat: np.ndarray  # [3, 4]
    storage_pos: np.ndarray  # [3, 3]
    storage_quat: np.ndarray  # [3, 4]
    mocap_pos0: np.ndarray  # [nmocap, 3]
    mocap_quat0: np.ndarray  # [nmocap, 4]
    ur1_qpos: np.ndarray  # [6]
    ur2_qpos: np.ndarray  # [6]
    ur1_ctrl: np.ndarray  # [6] actuator ids
    ur2_ctrl: np.ndarray  # [6]
    reach_mid: np.ndarray  # [3]
    reach_range: np.ndarray  # [3]
    shift_axis: np.ndarray  # [3, 3] world direction of ``hardware_z`` (the hardware's Z)
    shift_range: np.ndarray  # [3, 2] valid ``hardware_z`` (m) per hardware, see `_shift_range`


def _site_ids(mj_model, names):
    ids = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, n) for n in names]
    missing = [n for n, i in zip(names, ids) if i < 0]
    if missing:
        raise ValueError(f"the installation scene lacks the sites {missing}")
    return np.asarray(ids, np.int32)


def _hardware_frame(connector_pos, connector_axis, approach_axis, cup_clearance):
    """Handling reference point and frame ``(X, Y, Z)`` of one hardware, in its body frame.

    ``mjxassembly.scene`` gives every hardware body x along the sill, y towards the room (and
    UR5e-1), z up, so the thesis' Webots axes (:data:`~mjxassembly.envs.installation_task
    .DIST_FIELDS`) are X = body y, Y = body z, Z = body x. The reference point is the centre of
    the connectors on the outermost face UR5e-1 approaches (``approach_axis``, 0 = X, 1 = Y):
    the connectors whose normal is within 25 deg of that axis and that lie within 1 mm of the
    farthest one along it (the ramp's room-side face, the hinge track's rail top, the
    operator's gear-housing top). For a side approach (X) the point is raised along Y until a
    cup held at it clears the face the hardware is mounted on (body z = 0) by
    ``cup_clearance`` (cup radius + :attr:`InstallationConfig.side_cup_margin`): the ramp's
    side face is 16 mm high, the cup 40 mm wide, so at the default 5 mm margin its centre
    sits 17 mm above the face centre and 9 mm above the top face, within the 15 mm connector
    tolerance of the top face's room-side row once the cup reaches the side face.
    """
    frame = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]).T  # columns X, Y, Z
    axis = frame[:, approach_axis]
    facing = connector_axis @ axis >= np.cos(np.deg2rad(25.0))
    if not facing.any():
        raise ValueError(f"no connector faces the approach axis {axis}")
    along = connector_pos @ axis
    top = facing & (along >= along[facing].max() - 1e-3)
    point = connector_pos[top].mean(axis=0)
    if approach_axis == 0:
        point = point + max(0.0, cup_clearance - point[2]) * frame[:, 1]
    return point, frame


def _shift_range(m, d, body, mocap, axis, tol=1e-3, step=1e-3, limit=1.0):
    """The interval of displacements ``hardware_z`` (m) along ``axis`` (world) over which the
    hardware body keeps resting on the frame: no hardware geom penetrates a frame geom deeper
    than ``tol`` and at least one touches one (signed distance <= ``tol``), found by walking out
    from the final pose (0) in ``step``s, both ways, up to ``limit``.

    The hardware and the frame never collide in the simulation (their geoms are filtered), so
    without this bound a curriculum draw can push the hardware into a jamb or off the end of its
    member, starts no physical station has (Task 1's ramp: the lock-side jamb begins 84 mm
    along +Z, the tables draw up to +0.2 m). ``d`` is left at the final pose.
    """
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or "" for g in range(m.ngeom)]
    frame = [g for g, n in enumerate(names) if n.startswith("frame_")]
    own = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body]
    if not frame or not own:
        raise ValueError("the installation scene needs 'frame_*' geoms and hardware geoms")
    pos0 = d.mocap_pos[mocap].copy()

    def resting(shift):  # the closest pair touches: none penetrates, at least one within tol
        d.mocap_pos[mocap] = pos0 + shift * axis
        mujoco.mj_kinematics(m, d)
        dist = min(mujoco.mj_geomDistance(m, d, a, b, 10 * tol, None) for a in own for b in frame)
        return -tol <= dist <= tol

    try:
        if not resting(0.0):
            raise ValueError(f"hardware body {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)!r} "
                             "does not rest on the frame at its final pose")
        bounds = []
        for sign in (-1.0, 1.0):
            k = 0
            while (k + 1) * step <= limit and resting(sign * (k + 1) * step):
                k += 1
            bounds.append(sign * k * step)
    finally:
        d.mocap_pos[mocap] = pos0
        mujoco.mj_kinematics(m, d)
    return np.asarray(bounds)


def _geometry(mj_model, chain1, chain2, storage, table_height, cup_margin) -> _Geometry:
    m = mj_model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    conn = np.stack([_site_ids(m, [f"{h}_c{i:02d}" for i in range(N_CONNECTORS)]) for h in HARDWARE])
    screws, n_screws = [], []
    for h in HARDWARE:
        names = []
        for i in range(MAX_SCREWS):
            name = f"{h}_s{i}"
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name) >= 0:
                names.append(name)
        if not names:
            raise ValueError(f"the installation scene has no screw site {h}_s0")
        n_screws.append(len(names))
        ids = list(_site_ids(m, names))
        screws.append(ids + [ids[-1]] * (MAX_SCREWS - len(ids)))
    screws = np.asarray(screws, np.int32)

    hw_bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, h) for h in HARDWARE]
    if min(hw_bodies) < 0 or np.any(m.body_mocapid[hw_bodies] < 0):
        raise ValueError(f"the installation scene needs mocap bodies named {HARDWARE}")
    hw_mocap = m.body_mocapid[hw_bodies].astype(np.int32)

    cup = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "ur1_cup")
    if cup < 0:
        raise ValueError("the installation scene has no geom 'ur1_cup'")
    cup_clearance = float(m.geom_size[cup, 0]) + cup_margin
    conn_local, screw_local, screw_axis, approach, frames = [], [], [], [], []
    shift_axis, shift_range = [], []
    for k, b in enumerate(hw_bodies):
        pos, rot = d.xpos[b], d.xmat[b].reshape(3, 3)
        to_local = lambda p: (p - pos) @ rot  # rot^T (p - pos), row-wise  # noqa: E731
        cl = to_local(d.site_xpos[conn[k]])
        ca = d.site_xmat[conn[k]].reshape(-1, 3, 3)[:, :, 2] @ rot
        sl = to_local(d.site_xpos[screws[k]])
        sa = d.site_xmat[screws[k]].reshape(-1, 3, 3)[:, :, 2] @ rot
        a, f = _hardware_frame(cl, ca, task.APPROACH_AXIS[HARDWARE[k]], cup_clearance)
        shift_axis.append(rot @ f[:, 2])
        shift_range.append(_shift_range(m, d, b, hw_mocap[k], shift_axis[-1]))
        conn_local.append(cl)
        screw_local.append(sl)
        screw_axis.append(sa)
        approach.append(a)
        frames.append(f)

    lo = np.minimum(chain1.shoulder - chain1.reach, chain2.shoulder - chain2.reach)
    hi = np.maximum(chain1.shoulder + chain1.reach, chain2.shoulder + chain2.reach)
    lo[2] = max(lo[2], table_height)
    act = lambda arm: np.asarray(  # noqa: E731
        [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{arm}_{j}") for j in ARM_JOINTS], np.int32)
    ur1_ctrl, ur2_ctrl = act("ur1"), act("ur2")
    if min(ur1_ctrl.min(), ur2_ctrl.min()) < 0:
        raise ValueError("the installation scene needs actuators named like the arm joints")
    storage_pos = np.asarray([storage[h][0] for h in HARDWARE], np.float64)
    storage_quat = np.asarray([storage[h][1] for h in HARDWARE], np.float64)
    return _Geometry(
        tool_site=int(_site_ids(m, ["ur1_tool"])[0]),
        ur2_obs_sites=_site_ids(m, UR2_OBS_SITES),
        connector_sites=conn,
        screw_sites=screws,
        n_screws=np.asarray(n_screws, np.int32),
        connector_local=np.asarray(conn_local),
        screw_local=np.asarray(screw_local),
        screw_axis_local=np.asarray(screw_axis),
        approach_local=np.asarray(approach),
        frame_local=np.asarray(frames),
        approach_axis=np.asarray([task.APPROACH_AXIS[h] for h in HARDWARE], np.int32),
        hw_mocap=hw_mocap,
        final_pos=np.asarray(d.mocap_pos[hw_mocap]),
        final_quat=np.asarray(d.mocap_quat[hw_mocap]),
        storage_pos=storage_pos,
        storage_quat=storage_quat,
        mocap_pos0=np.asarray(d.mocap_pos),
        mocap_quat0=np.asarray(d.mocap_quat),
        ur1_qpos=np.asarray(chain1.qpos_adr, np.int32),
        ur2_qpos=np.asarray(chain2.qpos_adr, np.int32),
        ur1_ctrl=ur1_ctrl,
        ur2_ctrl=ur2_ctrl,
        reach_mid=(lo + hi) / 2,
        reach_range=hi - lo,
        shift_axis=np.asarray(shift_axis),
        shift_range=np.asarray(shift_range),
    )


def _contact_groups(mj_model) -> dict[str, list[int]]:
    """Geom ids per contact group: UR5e-1 links, its cup, UR5e-2, hardware, everything else."""
    groups = {"ur1": [], "cup": [], "ur2": [], "hardware": [], "world": []}
    hw_prefixes = tuple(f"{h}_" for h in HARDWARE)
    for g in range(mj_model.ngeom):
        if mj_model.geom_contype[g] == 0 and mj_model.geom_conaffinity[g] == 0:
            continue  # visual only
        name = mj_model.geom(g).name
        if name == "ur1_cup":
            groups["cup"].append(g)
        elif name.startswith("ur1_"):
            groups["ur1"].append(g)
        elif name.startswith("ur2_"):
            groups["ur2"].append(g)
        elif name.startswith(hw_prefixes):
            groups["hardware"].append(g)
        else:
            groups["world"].append(g)
    empty = [k for k, v in groups.items() if not v and k != "world"]
    if empty:
        raise ValueError(f"the installation scene has no collision geoms for the groups {empty}")
    return groups


# --------------------------------------------------------------------------------------------
# The environment
# --------------------------------------------------------------------------------------------


class InstallationEnv(Env):
    """Screw-and-handle task of the thesis (Sec. 3.4-3.5) as a ``brax.envs.Env``.

    ``observation_size`` 234 (39 x 6, Table 3-3), ``action_size`` 6 (Eq. 3-8), actions in
    [-1, 1]. One environment per call; ``jax.vmap(env.reset)`` / ``jax.vmap(env.step)`` batch
    it. The env resets itself (``auto_reset = True``; module docstring).

    Args:
      config: :class:`InstallationConfig` (None: defaults).
      mj_model: an already loaded installation ``mujoco.MjModel`` (overrides
        ``config.scene``), e.g. to share one compiled scene between envs.
      storage_poses: ``{hardware: (pos [3], quat [4])}`` where inactive hardware is parked;
        None takes the storage table of :func:`mjxassembly.scene.station_layout` for
        ``config.window_mm``.
    """

    auto_reset = True

    def __init__(self, config: InstallationConfig | None = None, mj_model=None, storage_poses=None):
        self.config = config if config is not None else default_config()
        cfg = self.config
        if mj_model is None:
            mj_model = _load_scene(cfg.scene, cfg.window_mm, cfg.ur1_setback)
        if storage_poses is None:
            from mjxassembly import scene

            layout = scene.station_layout(*cfg.window_mm)
            storage_poses = {h: (hw.storage_pos, hw.storage_quat) for h, hw in layout.hardware.items()}
        self.mj_model = mj_model
        self.physics = physics.make_model(mj_model, engine=cfg.engine, contact_groups=_contact_groups(mj_model))
        self.chain1 = kinematics.Chain.from_model(mj_model, "ur1_tool", tuple(f"ur1_{j}" for j in ARM_JOINTS))
        self.chain2 = kinematics.Chain.from_model(mj_model, "ur2_tip", tuple(f"ur2_{j}" for j in ARM_JOINTS))
        self._geo = _geometry(mj_model, self.chain1, self.chain2, storage_poses, cfg.table_height,
                              cfg.side_cup_margin)
        self.dt = cfg.substeps * float(mj_model.opt.timestep)
        self._ik_step = kinematics.IKConfig(max_joint_speed=cfg.max_joint_speed, dt=self.dt)
        self._ik_start = dataclasses.replace(self._ik_step, min_singular_value=max(
            cfg.start_singular_value, self._ik_step.min_singular_value))
        self._ik_solve = kinematics.SolveConfig(
            max_iters=cfg.ik_iterations, pos_tol=cfg.ik_position_tolerance, rot_tol=cfg.ik_rotation_tolerance
        )
        self._fuse_draw_check = (self.physics.engine == "mjx" if cfg.fuse_draw_check is None
                                 else bool(cfg.fuse_draw_check))
        if self._fuse_draw_check and self.physics.nhistory:
            raise ValueError("fuse_draw_check needs a scene without actuator delays (nhistory = "
                             f"{self.physics.nhistory}): its drawn-ahead starts are built without "
                             "a physics reset")
        g = self.physics.group_id
        self._g = {name: g(name) for name in self.physics.group_names}
        # One vmapped IK over stacked chains instead of one IK per arm: a third of the compile
        # time and one loop at run time (UR5e-2 renamed so the two share a pytree structure).
        twin = self.chain2.replace(site=self.chain1.site, joints=self.chain1.joints,
                                   qpos_adr=self.chain1.qpos_adr, dof_adr=self.chain1.dof_adr)
        self._chains_reset = jax.tree.map(lambda a, b: np.stack([a, b, b]), self.chain1, twin)
        self._chains_step = jax.tree.map(lambda a, b: np.stack([a, b]), self.chain1, twin)
        self._seeds1, self._seeds2 = self._seed_configurations()

    # --- sizes -----------------------------------------------------------------------------

    @property
    def observation_size(self) -> int:
        return OBS_ROWS * 6

    @property
    def action_size(self) -> int:
        return 6

    @property
    def backend(self) -> str:
        return self.physics.engine

    # --- seeds -----------------------------------------------------------------------------

    def _seed_configurations(self):
        """Per-hardware IK seeds: UR5e-1 at the nominal approach pose, UR5e-2 at each screw.

        Solved once on the host from a few elbow-up "tool down" guesses, the scene's home
        configuration first (the UR5e's eight IK branches make a local solver depend on its
        start; joint angles are relative to each arm's base, which the scene turns to face the
        other arm); the reset IK then starts from the seed of its hardware (and screw) and
        converges in a few iterations.
        """
        from mjxassembly import scene

        guesses = np.array([
            scene.HOME_Q,
            [0.0, -1.2, 1.6, -1.97, -1.57, 0.0],
            [0.0, -1.57, 1.57, -1.57, -1.57, 0.0],
            [0.5, -1.2, 1.6, -1.97, -1.57, 0.0],
            [-0.5, -1.2, 1.6, -1.97, -1.57, 0.0],
            [0.0, -2.0, 2.0, -1.57, -1.57, 0.0],
            [0.0, -0.8, 1.2, -1.97, -1.57, 0.0],
        ])
        solve = jax.jit(jax.vmap(
            lambda chain, q0, p, r: kinematics.solve_ik(chain, q0, p, r, kinematics.SolveConfig(max_iters=200)),
            (None, 0, None, None)))
        seeds1, seeds2 = [], []
        for h in range(len(HARDWARE)):
            hw_pos, hw_rot = self._hardware_pose(jnp.int32(h), 0.0)
            offset = jnp.zeros(3).at[task.APPROACH_AXIS[HARDWARE[h]]].set(0.03)
            tool_pos, tool_rot = self._tool_pose(jnp.int32(h), hw_pos, hw_rot, offset, jnp.zeros(3))
            seeds1.append(self._best_seed(solve, self.chain1, guesses, tool_pos, tool_rot))
            row = []
            for s in range(MAX_SCREWS):
                p, r = self._screw_pose(jnp.int32(h), jnp.int32(s), hw_pos, hw_rot)
                row.append(self._best_seed(solve, self.chain2, guesses, p, r))
            seeds2.append(row)
        return np.asarray(seeds1, np.float32), np.asarray(seeds2, np.float32)

    @staticmethod
    def _best_seed(solve, chain, guesses, pos, rot):
        q, ok, info = solve(chain, jnp.asarray(guesses, jnp.float32), pos, rot)
        q, ok = np.asarray(q), np.asarray(ok)
        err = np.asarray(info.pos_error) + np.asarray(info.rot_error)
        # prefer converged solutions, then the one closest to its guess (least joint motion)
        score = np.where(ok, 0.0, 1e3) + err + 1e-3 * np.abs(q - guesses).sum(axis=1)
        return q[int(np.argmin(score))]

    # --- initial conditions ----------------------------------------------------------------

    def _hardware_pose(self, hw, shift):
        """World pose of hardware ``hw`` displaced by ``shift`` along its Z axis."""
        geo = self._geo
        rot = spatial.quat_to_mat(jnp.asarray(geo.final_quat, jnp.float32)[hw])
        axis = jnp.asarray(geo.shift_axis, jnp.float32)[hw]
        return jnp.asarray(geo.final_pos, jnp.float32)[hw] + shift * axis, rot

    def _tool_pose(self, hw, hw_pos, hw_rot, offset_xyz, rot_xyz):
        """UR5e-1 tool pose from the curriculum's offset and rotations (DIST_FIELDS).

        Nominal orientation: cup axis (tool +z) into the approached face (minus its approach
        axis), tool x along Z; then rotated about the fixed X, Y, Z axes by ``rot_xyz``.
        """
        geo = self._geo
        frame = hw_rot @ jnp.asarray(geo.frame_local, jnp.float32)[hw]  # columns X, Y, Z (world)
        point = hw_pos + hw_rot @ jnp.asarray(geo.approach_local, jnp.float32)[hw]
        pos = point + frame @ offset_xyz
        approach = frame[:, jnp.asarray(geo.approach_axis)[hw]]
        z_tool = -approach
        x_tool = frame[:, 2]
        nominal = jnp.stack([x_tool, jnp.cross(z_tool, x_tool), z_tool], axis=1)
        turn = (
            spatial.axis_angle_to_mat(frame[:, 2], rot_xyz[2])
            @ spatial.axis_angle_to_mat(frame[:, 1], rot_xyz[1])
            @ spatial.axis_angle_to_mat(frame[:, 0], rot_xyz[0])
        )
        return pos, turn @ nominal

    def _screw_pose(self, hw, screw, hw_pos, hw_rot):
        """UR5e-2 tip pose at a screw: ``ur2_standoff`` out along the screw axis, bit along
        ``-axis``, tip x along the hardware's Z."""
        geo = self._geo
        axis = hw_rot @ jnp.asarray(geo.screw_axis_local, jnp.float32)[hw, screw]
        pos = hw_pos + hw_rot @ jnp.asarray(geo.screw_local, jnp.float32)[hw, screw]
        pos = pos + self.config.ur2_standoff * axis
        along = hw_rot @ jnp.asarray(geo.frame_local, jnp.float32)[hw][:, 2]
        z = -axis
        x = along - jnp.dot(along, z) * z
        x = x / jnp.linalg.norm(x)
        return pos, jnp.stack([x, jnp.cross(z, x), z], axis=1)

    def _draw(self, key, curriculum):
        """One draw of the initial conditions from the curriculum, IK not yet run: a
        :class:`Draw` at the seed configurations."""
        geo = self._geo
        key_hw, key_dist, key_screw = jax.random.split(key, 3)
        weights = jnp.maximum(curriculum[task.curriculum_slice(None, "hardware_weights")], 0.0)
        hw = jax.random.categorical(key_hw, jnp.log(weights)).astype(jnp.int32)
        block = task.hardware_block(curriculum, hw)
        draws = jax.vmap(task.sample_distribution)(
            jax.random.split(key_dist, len(task.DIST_FIELDS)), block["triples"])
        value = dict(zip(task.DIST_FIELDS, draws))
        init, target = task.sample_screws(
            key_screw, block["initial_screws"], block["target_screws"], block["target_mode"],
            jnp.asarray(geo.n_screws)[hw])
        moves = block["ur2_moves"] > 0.5

        hw_pos, hw_rot = self._hardware_pose(hw, value["hardware_z"])
        tool_pos, tool_rot = self._tool_pose(
            hw, hw_pos, hw_rot,
            jnp.stack([value["tool_x"], value["tool_y"], value["tool_z"]]),
            jnp.stack([value["tool_rx"], value["tool_ry"], value["tool_rz"]]))
        screw_pos, ur2_rot = self._screw_pose(hw, init, hw_pos, hw_rot)
        frame = hw_rot @ jnp.asarray(geo.frame_local, jnp.float32)[hw]
        ur2_start = screw_pos + frame @ jnp.stack(
            [value["ur2_x"], value["ur2_y"], value["ur2_z"] + value["ur2_screw_z"]])
        goal_pos, _ = self._screw_pose(hw, target, hw_pos, hw_rot)
        ur2_goal = jnp.where(moves, goal_pos, ur2_start)
        # UR5e-1 start, UR5e-2 start and UR5e-2 goal, solved together (one vmapped IK)
        seeds = jnp.stack([jnp.asarray(self._seeds1)[hw], jnp.asarray(self._seeds2)[hw, init],
                           jnp.asarray(self._seeds2)[hw, target]])
        return Draw(
            hardware=hw,
            target_screw=target,
            hw_pos=hw_pos,
            target_pos=jnp.stack([tool_pos, ur2_start, ur2_goal]),
            target_rot=jnp.stack([tool_rot, ur2_rot, ur2_rot]),
            q=seeds,
            iterations=jnp.zeros((), jnp.int32),
        )

    def _start_inputs(self, draw):
        """``(qpos, ctrl, mocap_pos, mocap_quat)`` of a draw at its IK iterate."""
        geo = self._geo
        hw = draw.hardware
        q1, q2 = draw.q[0], draw.q[1]
        mocap_pos = jnp.asarray(geo.mocap_pos0, jnp.float32)
        mocap_quat = jnp.asarray(geo.mocap_quat0, jnp.float32)
        active = jnp.arange(len(HARDWARE)) == hw
        hw_quat = jnp.asarray(geo.final_quat, jnp.float32)[hw]
        mocap_pos = mocap_pos.at[geo.hw_mocap].set(
            jnp.where(active[:, None], draw.hw_pos, jnp.asarray(geo.storage_pos, jnp.float32)))
        mocap_quat = mocap_quat.at[geo.hw_mocap].set(
            jnp.where(active[:, None], hw_quat, jnp.asarray(geo.storage_quat, jnp.float32)))
        qpos = jnp.zeros(self.physics.nq).at[geo.ur1_qpos].set(q1).at[geo.ur2_qpos].set(q2)
        return qpos, self._ctrl(jnp.concatenate([q1, q2])), mocap_pos, mocap_quat

    def _finish(self, draw, ik_ok, data):
        """The collision check of a draw (thesis Fig. 19) and its episode: ``(Start, valid)``.

        ``ik_ok`` [3] bool are the three IK results, ``data`` the physics state at the draw's
        configuration with observables of that configuration (a forward pass)."""
        geo = self._geo
        c = data.contacts
        gi = self._g
        robot1 = jnp.stack([gi["ur1"], gi["cup"]])
        others1 = jnp.stack([gi["ur2"], gi["hardware"], gi["world"]])
        contact = jnp.any(c[robot1][:, others1]) | c[gi["ur2"], gi["world"]]
        # the hardware rests on its frame member (hardware and frame never collide in the
        # simulation, so a draw could otherwise sit inside a jamb; see `_shift_range`)
        hw = draw.hardware
        shift = jnp.dot(draw.hw_pos - jnp.asarray(geo.final_pos, jnp.float32)[hw],
                        jnp.asarray(geo.shift_axis, jnp.float32)[hw])
        bounds = jnp.asarray(geo.shift_range, jnp.float32)[hw]
        placed = (shift >= bounds[0] - 1e-5) & (shift <= bounds[1] + 1e-5)
        valid = jnp.all(ik_ok) & self._clear_at_rest(draw.q[:2]) & ~contact & ~data.diverged & placed
        episode = Episode(
            hardware=draw.hardware,
            target_screw=draw.target_screw,
            q_cmd=draw.q[:2].reshape(-1),
            ur2_start=draw.target_pos[1],
            ur2_goal=draw.target_pos[2],
            ur2_rot=draw.target_rot[1],
            tool_pos=data.site_xpos[geo.tool_site],
            step=jnp.zeros((), jnp.int32),
            ret=jnp.zeros(()),
            rejections=jnp.zeros(()),
        )
        return Start(data=data, episode=episode), valid

    def _clear_at_rest(self, q):
        """Whether both arms at ``q`` [2, 6] (UR5e-1, UR5e-2) pass the step's velocity-IK
        criteria with zero twist and ``start_singular_value`` as the singular-value bound:
        inside their joint limits and reach, and clear of singularities, so the first step
        can succeed."""
        _, ok, _ = jax.vmap(functools.partial(kinematics.velocity_ik, config=self._ik_start))(
            self._chains_step, q, jnp.zeros((2, 6), q.dtype))
        return jnp.all(ok)

    def _candidate(self, key, curriculum):
        """One draw of the initial state with its whole IK (``ik_iterations``):
        ``(Start, valid)``."""
        draw = self._draw(key, curriculum)
        q, ok, _ = jax.vmap(functools.partial(kinematics.solve_ik, config=self._ik_solve))(
            self._chains_reset, draw.q, draw.target_pos, draw.target_rot)
        draw = draw.replace(q=q)
        return self._finish(draw, ok, self._forward(draw))

    def _forward(self, draw):
        """``physics.reset`` at a draw's configuration (one forward pass)."""
        qpos, ctrl, mocap_pos, mocap_quat = self._start_inputs(draw)
        return self.physics.reset(qpos, ctrl=ctrl, mocap_pos=mocap_pos, mocap_quat=mocap_quat)

    def _advance(self, draw):
        """``ik_iterations_per_step`` more IK iterations of a :class:`Draw`; returns the draw,
        whether it is decided (converged or out of iterations) and the three IK results."""
        cfg = self.config
        solve = functools.partial(kinematics.solve_ik_steps, n_iters=cfg.ik_iterations_per_step,
                                  budget=cfg.ik_iterations - draw.iterations, config=self._ik_solve)
        q, ok, info = jax.vmap(solve)(self._chains_reset, draw.q, draw.target_pos, draw.target_rot)
        iterations = draw.iterations + jnp.max(info.iterations)
        decided = jnp.all(ok) | (iterations >= cfg.ik_iterations)
        return draw.replace(q=q, iterations=iterations), decided, ok

    def _fresh_draws(self, key, curriculum):
        keys = jax.random.split(key, self.config.candidates_per_step)
        return jax.vmap(self._draw, (0, None))(keys, curriculum)

    def _ctrl(self, q_cmd):
        geo = self._geo
        return (jnp.zeros(self.physics.nu).at[geo.ur1_ctrl].set(q_cmd[:6]).at[geo.ur2_ctrl].set(q_cmd[6:]))

    def _candidates(self, key, curriculum, n):
        """``n`` draws at once; returns (first valid Start, its rejections, second valid Start,
        whether a second exists, whether any is valid)."""
        starts, valid = jax.vmap(self._candidate, (0, None))(jax.random.split(key, n), curriculum)
        idx = jnp.arange(n)
        first = jnp.argmax(valid)
        any_valid = jnp.any(valid)
        later = valid & (idx > first)
        second = jnp.argmax(later)
        pick = lambda i: jax.tree.map(lambda x: x[i], starts)  # noqa: E731
        rejections = jnp.where(any_valid, first, n).astype(jnp.float32)
        return pick(first), rejections, pick(second), jnp.any(later), any_valid

    def _candidate_rounds(self, key, curriculum):
        """`_candidates` in up to ``reset_rounds`` rounds (round 0 with ``key`` itself, round r
        with ``fold_in(key, r)``) until one draw is valid; same returns, ``rejections``
        counting the invalid draws of every round before (``reset_rounds x reset_candidates``
        and the last round's first draw when none was valid). One copy of the draws in the
        program: the loop runs round 0 too."""
        n, rounds = self.config.reset_candidates, self.config.reset_rounds
        shapes = jax.eval_shape(lambda k, c: self._candidates(k, c, n), key, curriculum)
        init = (jnp.int32(0), jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes))

        def body(carry):
            r, _ = carry
            k = jnp.where(r == 0, key, jax.random.fold_in(key, r))
            start, rejections, second, has_second, any_valid = self._candidates(k, curriculum, n)
            return r + 1, (start, rejections + (r * n).astype(jnp.float32), second, has_second,
                           any_valid)

        _, out = jax.lax.while_loop(lambda c: (c[0] < rounds) & ~c[1][4], body, init)
        return out

    def _unforwarded(self, draws, data):
        """Physics states ``[n]`` of the draws' configurations as :meth:`physics.Model.reset`
        builds them before its forward pass (zero velocity, time, activations and warm start),
        with the running env's ``data`` as the template (its per-env ``params``; the scene has
        no actuator delay history, checked in ``__init__``)."""
        qpos, ctrl, mocap_pos, mocap_quat = jax.vmap(self._start_inputs)(draws)
        z = jnp.zeros_like
        one = data.replace(qvel=z(data.qvel), time=z(data.time), act=z(data.act),
                           qacc_warmstart=z(data.qacc_warmstart))
        stacked = jax.tree.map(lambda x: jnp.broadcast_to(x, (qpos.shape[0],) + x.shape), one)
        return stacked.replace(qpos=qpos, ctrl=ctrl, mocap_pos=mocap_pos, mocap_quat=mocap_quat)

    def _physics_with_draws(self, data, ctrl, draws_data):
        """``substeps`` physics steps of the running env and the forward pass of the draws in
        one loop of ``substeps + n`` single substeps (one physics graph to compile, not a
        step and a forward).

        Substep ``i < n`` steps draw ``i`` once from its configuration: the observables that
        step returns (site poses, contacts, sensors) come from the forward pass at its start
        (:mod:`mjxassembly.physics`), i.e. those of ``physics.reset`` at the configuration;
        its integrated ``qpos``/``qvel`` are dropped. The other substeps step the running env;
        their contacts are OR-ed as one ``physics.step(data, ctrl, substeps)`` does.

        Returns the running env's state after ``substeps`` and the draws' states ``[n]`` at
        their configurations with those observables.
        """
        n = jax.tree.leaves(draws_data)[0].shape[0]
        # Only these observables of a draw's substep are kept (not its whole engine data).
        fields = ("site_xpos", "site_xmat", "sensordata", "contacts", "diverged")

        def body(i, carry):
            run, seen, contacts = carry
            is_draw = i < n
            k = jnp.minimum(i, n - 1)
            x = _select(is_draw, jax.tree.map(lambda a: a[k], draws_data), run)
            y = self.physics.step(x, jnp.where(is_draw, draws_data.ctrl[k], ctrl), 1)
            seen = {f: jnp.where(is_draw, seen[f].at[k].set(getattr(y, f)), seen[f]) for f in fields}
            return _select(is_draw, run, y), seen, contacts | (y.contacts & ~is_draw)

        seen0 = {f: getattr(draws_data, f) for f in fields}
        run, seen, contacts = jax.lax.fori_loop(
            0, self.config.substeps + n, body, (data, seen0, jnp.zeros_like(data.contacts)))
        return run.replace(contacts=contacts), draws_data.replace(**seen)

    def _settle_draws(self, draws, decided, ok, draws_data, key, curriculum):
        """Draws after their check: ``(first valid Start, rejections before it (all rejections
        this step if none is valid), whether one is valid, the next draws)``. Decided draws
        (converged or out of IK iterations) are replaced with fresh ones from ``curriculum``,
        the others continue."""
        starts, valid = jax.vmap(self._finish)(draws, ok, draws_data)
        rejected = decided & ~valid
        first = jnp.argmax(valid)
        any_valid = jnp.any(valid)
        before = jnp.where(any_valid, jnp.arange(valid.shape[0]) < first, True)
        rejections = jnp.sum(rejected & before).astype(jnp.float32)
        fresh = self._fresh_draws(key, curriculum)
        draws = jax.tree.map(
            lambda a, b: jnp.where(decided.reshape((-1,) + (1,) * (a.ndim - 1)), a, b), fresh, draws)
        return jax.tree.map(lambda x: x[first], starts), rejections, any_valid, draws

    # --- observation -----------------------------------------------------------------------

    def observe(self, data: physics.PhysicsState, episode: Episode, key: jax.Array) -> jax.Array:
        """Observation of Table 3-3, flattened: [234] = 39 rows x (x, y, z, alpha, beta, gamma).

        Rows: 0 UR5e-1 tool (absolute); 1 UR5e-2 tip; 2-7 UR5e-2 joint centres j1..j6; 8 UR5e-2
        connection plate; 9 the target screw point; 10-38 the 29 connectors of the active
        hardware (in ``config.connector_order``: shuffled with ``key``, nearest first, or
        fixed). Rows 1-38 are relative to
        the tool: position ``p - p_tool`` (world axes) and orientation ``R_tool^T R``.
        Positions are normalised by Eq. (3-5) over the combined reach box of both arms (each
        shoulder +- its reach, z from the table plane up): absolute ones with the box midpoint
        and half range, relative ones with midpoint 0 and half range = the full range
        (:func:`~mjxassembly.envs.installation_task.normalize_relative`); angles are extrinsic
        x-y-z Euler angles scaled to [-1, 1]. Everything is clipped to [-1, 1]. That is the
        ``"thesis"`` encoding; the default ``"task"`` one differs in three places (see
        ``InstallationConfig.observation`` for why): relative positions are ``tanh(rel / s)``
        with ``s = relative_scale``; row 0's orientation is that of the tool against one
        pointing straight down (``Rx(pi)^T R_tool``); the connector rows' orientation is that of
        the connector's suction frame ``R_c Rx(pi)`` (its +z into the surface), so a cup aligned
        with a connector reads (0, 0, yaw). :meth:`decode_observation` inverts both encodings.
        """
        geo = self._geo
        hw = episode.hardware
        connectors = jnp.asarray(geo.connector_sites)[hw]
        p_tool = data.site_xpos[geo.tool_site]
        if self.config.connector_order == "shuffle":
            connectors = jax.random.permutation(key, connectors)
        elif self.config.connector_order == "sorted":
            dist = jnp.linalg.norm(data.site_xpos[connectors] - p_tool, axis=1)
            connectors = connectors[jnp.argsort(dist, stable=True)]
        ids = jnp.concatenate([
            jnp.asarray(geo.ur2_obs_sites),
            jnp.asarray(geo.screw_sites)[hw, episode.target_screw][None],
            connectors,
        ])
        r_tool = data.site_xmat[geo.tool_site]
        mid = jnp.asarray(geo.reach_mid, jnp.float32)
        rng = jnp.asarray(geo.reach_range, jnp.float32)
        rel = data.site_xpos[ids] - p_tool
        if self.config.frame == "tool":
            rel = rel @ r_tool  # R_tool^T (p - p_tool) per row
        r_sites = data.site_xmat[ids]
        if self.config.observation == "thesis":
            rel_pos = task.normalize_relative(rel, rng)
            r_row0 = r_tool
        else:
            rel_pos = jnp.tanh(rel / self.config.relative_scale)
            turn = jnp.asarray(_HALF_TURN_X, r_tool.dtype)
            n = connectors.shape[0]
            r_sites = r_sites.at[-n:].set(r_sites[-n:] @ turn)  # suction frames of the connectors
            r_row0 = turn @ r_tool  # against a tool pointing straight down
        row0 = jnp.concatenate([task.normalize_position(p_tool, mid, rng), task.euler_features(r_row0)])
        rel_rot = jax.vmap(task.euler_features)(jnp.einsum("ji,njk->nik", r_tool, r_sites))
        rows = jnp.concatenate([row0[None], jnp.concatenate([rel_pos, rel_rot], axis=1)], axis=0)
        return rows.reshape(-1)

    def decode_observation(self, obs) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of :meth:`observe` for analysis and tests (numpy, host side).

        Args:
            obs: [..., 234] observations.
        Returns:
            ``(pos, rot)``: [..., 39, 3] positions [m] (row 0 the tool in the world, rows 1-38
            relative to it in world axes, whatever ``frame``) and [..., 39, 3, 3] rotations
            (row 0 ``R_tool``, rows 1-38 ``R_tool^T R_site`` of the sites themselves). Positions clipped by the encoding
            (``"thesis"``) or beyond float32's tanh resolution (``"task"``, about 2 m) do not
            come back.
        """
        geo = self._geo
        rows = np.asarray(obs, np.float64).reshape(np.shape(obs)[:-1] + (OBS_ROWS, 6))
        scale = np.array([math.pi, math.pi / 2, math.pi])
        rot = np.asarray(jax.vmap(spatial.euler_xyz_to_mat)(
            jnp.asarray((rows[..., 3:] * scale).reshape(-1, 3))), np.float64).reshape(rows.shape[:-1] + (3, 3))
        pos = np.empty(rows.shape[:-1] + (3,))
        pos[..., 0, :] = np.asarray(geo.reach_mid) + rows[..., 0, :3] * np.asarray(geo.reach_range) / 2
        if self.config.observation == "thesis":
            pos[..., 1:, :] = rows[..., 1:, :3] * np.asarray(geo.reach_range)
        else:
            pos[..., 1:, :] = np.arctanh(np.clip(rows[..., 1:, :3], -1 + 1e-7, 1 - 1e-7)) * self.config.relative_scale
            rot[..., 0, :, :] = _HALF_TURN_X @ rot[..., 0, :, :]
            rot[..., -N_CONNECTORS:, :, :] = rot[..., -N_CONNECTORS:, :, :] @ _HALF_TURN_X
        if self.config.frame == "tool":  # back to world axes: R_tool (R_tool^T rel)
            pos[..., 1:, :] = np.einsum("...ij,...nj->...ni", rot[..., 0, :, :], pos[..., 1:, :])
        return pos, rot

    def connector_distance(self, state: State) -> jax.Array:
        """[] m: distance of UR5e-1's tool centre to the nearest connector of the episode's
        hardware in ``state`` (the ``D_ec`` of Eq. 3-9; success below
        ``config.success_distance``). For analysis, e.g. how close a collision came to success."""
        return jnp.min(self.connector_distances(state.data, state.task.episode)[1])

    # --- reset -----------------------------------------------------------------------------

    def reset(self, rng: jax.Array, curriculum: jax.Array | None = None) -> State:
        """First state of an episode drawn from ``curriculum`` ([144]; None: the default,
        :func:`~mjxassembly.envs.installation_task.default_curriculum`)."""
        curriculum = self._check_curriculum(curriculum)
        key_cand, key_obs, key_next, key_draw = jax.random.split(rng, 4)
        start, rejections, second, has_second, any_valid = self._candidate_rounds(key_cand, curriculum)
        start = start.replace(episode=start.episode.replace(rejections=rejections))
        second = _select(has_second, second, start)
        obs = self.observe(start.data, start.episode, key_obs)
        metrics = {k: jnp.zeros(()) for k in METRIC_NAMES}
        metrics["hardware"] = start.episode.hardware.astype(jnp.float32)
        metrics["reset_rejections"] = rejections
        metrics["reset_failed"] = (~any_valid).astype(jnp.float32)
        return State(
            data=start.data,
            obs=obs,
            reward=jnp.zeros(()),
            done=jnp.zeros(()),
            metrics=metrics,
            info={
                "curriculum": curriculum,
                "rng": key_next,
                "next_obs": obs,
                "truncation": jnp.zeros(()),
                "valid": jnp.ones(()),
            },
            task=TaskState(
                episode=start.episode,
                pending=second,
                pending_fresh=has_second,
                pending_rejections=jnp.zeros(()),
                draws=self._fresh_draws(key_draw, curriculum),
            ),
        )

    def set_curriculum(self, state: State, curriculum: jax.Array) -> State:
        """Replace the curriculum vector of one environment (jit/vmap-safe).

        The running episode continues; the pending start and the draws in progress (from the
        old curriculum) are discarded, so the next episode starts from a draw of the new one
        (or, if no valid draw came before it ends, from the running episode's start, counted
        in ``reset_reused``).
        """
        curriculum = self._check_curriculum(curriculum)
        draws = self._fresh_draws(jax.random.fold_in(state.info["rng"], 1), curriculum)
        return state.replace(
            info={**state.info, "curriculum": curriculum},
            task=state.task.replace(pending_fresh=jnp.zeros((), bool), pending_rejections=jnp.zeros(()),
                                    draws=draws),
        )

    @staticmethod
    def _check_curriculum(curriculum):
        if curriculum is None:
            return jnp.asarray(task.default_curriculum())
        curriculum = jnp.asarray(curriculum, jnp.float32)
        if curriculum.shape != (CURRICULUM_SIZE,):
            raise ValueError(
                f"curriculum must have shape ({CURRICULUM_SIZE},) per environment (vmap for "
                f"batches), got {curriculum.shape}")
        return curriculum

    # --- step ------------------------------------------------------------------------------

    def step(self, state: State, action: jax.Array) -> State:
        """One control step (Sec. 3.4.5, Fig. 20) with auto-reset (module docstring).

        Args:
          state: :class:`State` of one environment.
          action: [6] ``(Vx, Vy, Vz, Rx, Ry, Rz)`` in [-1, 1] (clipped; NaN counts as 0).

        Returns:
          The next :class:`State`. ``metrics`` (all [] float32): ``success`` 1 on a successful
          terminal transition; ``failure_cause`` the :class:`FailureCause` code of a terminal
          transition (0 otherwise); ``episode_length`` and ``episode_return`` of the episode
          this transition belongs to (so far, or final when ``done``); ``hardware`` its
          hardware id; ``done_<hw>`` / ``success_<hw>`` 1 on its terminal transition, per
          hardware (success rate of a hardware = sum success_h / sum done_h);
          ``diverged`` 1 on an invalid transition; ``reset_rejections`` the rejected draws
          behind the new episode's start and ``reset_reused`` 1 if it reuses the previous start
          (both only when ``done``); ``reset_failed`` 0 (see :meth:`reset`);
          ``collision_pairs`` on a transition that ends in a collision, the pairs of
          :data:`COLLISION_PAIRS` in contact as bits (bit k: pair k), else 0; ``ik_failure`` on
          a transition that ends in ``NO_IK``, ``code1 + IK_ARM_SHIFT * code2`` with the
          :class:`~mjxassembly.kinematics.IKFailure` codes of UR5e-1 (policy) and UR5e-2
          (scripted LIN), else 0 (:func:`ik_failure_codes` decodes it).
        """
        cfg, geo = self.config, self._geo
        key_next, key_obs, key_cand = jax.random.split(state.info["rng"], 3)
        ep = state.task.episode
        action = jnp.asarray(action, jnp.float32)
        if action.shape != (6,):
            raise ValueError(f"action must have shape (6,) per environment, got {action.shape}")
        action = jnp.clip(jnp.where(jnp.isfinite(action), action, 0.0), -1.0, 1.0)

        step_n = ep.step + 1
        q1 = ep.q_cmd[:6]
        ctl = self._controls(state, action)
        q_cmd, ok1, ok2, ik_code, draws = ctl.q_cmd, ctl.ok1, ctl.ok2, ctl.ik_code, ctl.draws
        q1_new = q_cmd[:6]
        ts = state.task
        with jax.named_scope("physics"):
            data, draws_data = self._step_physics(state.data, self._ctrl(q_cmd), draws)

        # Outcome of the transition.
        with jax.named_scope("observe"):
            obs_next = self.observe(data, ep, key_obs)
        with jax.named_scope("outcome"):
            tool_pos = data.site_xpos[geo.tool_site]
            diverged = data.diverged | ~jnp.all(jnp.isfinite(obs_next)) | ~jnp.all(jnp.isfinite(tool_pos))
            c, gi = data.contacts, self._g
            touching = jnp.stack([c[gi[a], gi[b]] for a, b in COLLISION_PAIRS])
            collision = jnp.any(touching)
            speed = jnp.linalg.norm(tool_pos - ep.tool_pos) / self.dt
            cup_crash = c[gi["cup"], gi["hardware"]] & (speed > cfg.crash_speed)
            no_ik = ~ok1 | ~ok2

            terms = self._reward_terms(data, ep)
            success = terms["min_distance"] < cfg.success_distance
            done, cause, success = task.termination(
                diverged, collision, cup_crash, no_ik, success, step_n, cfg.max_steps)
            failure = (cause != FailureCause.NONE) & (cause != FailureCause.TIMEOUT)
            reward = self._reward(terms, success, failure, step_n, action, q1_new - q1)
            if cfg.singularity_penalty > 0:
                sigma1 = jnp.linalg.svd(kinematics.jacobian(self.chain1, q1_new), compute_uv=False)
                reward = reward - task.singularity_penalty(
                    sigma1[-1], cfg.singularity_onset, cfg.singularity_penalty)
            if cfg.approach_penalty > 0:
                reward = reward - task.approach_penalty(
                    terms["min_distance"], speed, cfg.approach_onset, cfg.approach_safe_speed,
                    cfg.crash_speed, cfg.approach_penalty)
            reward = jnp.where(diverged, 0.0, reward)
            ret = ep.ret + reward

        # Auto-reset: the next episode's start (drawn ahead, see the module docstring).
        with jax.named_scope("settle_draws"):
            cand, cand_rejections, cand_valid, draws = self._settle_draws(
                draws, ctl.decided, ctl.draw_ok, draws_data, key_cand, state.info["curriculum"])
        with jax.named_scope("auto_reset"):
            fresh, acc = ts.pending_fresh, ts.pending_rejections
            with_rejections = lambda start, n: start.replace(  # noqa: E731
                episode=start.episode.replace(rejections=jnp.asarray(n, jnp.float32)))
            cand_late = with_rejections(cand, acc + cand_rejections)  # found after acc failures
            # not done: fill an empty (stale) pending slot with a valid draw, else keep it
            pending_nd = _select(fresh | ~cand_valid, ts.pending, cand_late)
            acc_nd = jnp.where(fresh, acc, jnp.where(cand_valid, 0.0, acc + cand_rejections))
            # done: start from the fresh pending, else this step's draw, else reuse the stale one
            new_start = _select(fresh, ts.pending, _select(
                cand_valid, cand_late, with_rejections(ts.pending, acc + cand_rejections)))
            reused = ~fresh & ~cand_valid
            pending_d = _select(fresh & cand_valid, with_rejections(cand, cand_rejections), new_start)
            acc_d = jnp.where(fresh & ~cand_valid, cand_rejections, 0.0)
            pending = _select(done, pending_d, pending_nd)
            pending_fresh = jnp.where(done, fresh & cand_valid, fresh | cand_valid)
            acc_next = jnp.where(done, acc_d, acc_nd)

            running = ep.replace(q_cmd=q_cmd, tool_pos=tool_pos, step=step_n, ret=ret)
            next_episode = _select(done, new_start.episode, running)
            next_data = _select(done, new_start.data, data)
            obs_reset = self.observe(new_start.data, new_start.episode, key_obs)
            obs = jnp.where(done, obs_reset, obs_next)
            next_obs = jnp.where(diverged, state.obs, obs_next)

        hw_onehot = (jnp.arange(len(HARDWARE)) == ep.hardware) & done
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        metrics = {
            "success": f32(success),
            "failure_cause": f32(jnp.where(done, cause, FailureCause.NONE)),
            "episode_length": f32(step_n),
            "episode_return": f32(ret),
            "hardware": f32(ep.hardware),
            "diverged": f32(diverged),
            "reset_rejections": f32(jnp.where(done, new_start.episode.rejections, 0.0)),
            "reset_reused": f32(done & reused),
            "reset_failed": jnp.zeros(()),
            "collision_pairs": f32(jnp.where(
                done & (cause == FailureCause.COLLISION),
                jnp.sum(touching * (2 ** jnp.arange(len(COLLISION_PAIRS)))), 0)),
            "ik_failure": f32(jnp.where(done & (cause == FailureCause.NO_IK),
                                        ik_code[0] + IK_ARM_SHIFT * ik_code[1], 0)),
        }
        for k, h in enumerate(HARDWARE):
            metrics[f"done_{h}"] = f32(hw_onehot[k])
            metrics[f"success_{h}"] = f32(hw_onehot[k] & success)
        info = {
            **state.info,
            "rng": key_next,
            "next_obs": next_obs,
            "truncation": f32(cause == FailureCause.TIMEOUT),
            "valid": f32(~diverged),
        }
        return state.replace(
            data=next_data,
            obs=obs,
            reward=f32(reward),
            done=f32(done),
            metrics=metrics,
            info=info,
            task=TaskState(episode=next_episode, pending=pending, pending_fresh=pending_fresh,
                           pending_rejections=acc_next, draws=draws),
        )

    def _controls(self, state: State, action: jax.Array) -> Controls:
        """What a `step` commands before its physics, from the clipped ``action``."""
        cfg, geo, ep = self.config, self._geo, state.task.episode
        with jax.named_scope("arm_ik"):
            # UR5e-1: velocity control (Eq. 3-8) through damped least squares.
            twist1 = jnp.concatenate([action[:3] * cfg.max_linear_speed, action[3:] * cfg.max_angular_speed])
            if cfg.frame == "tool":  # tool axes -> world axes, about the tool centre either way
                r_tool = state.data.site_xmat[geo.tool_site]
                twist1 = jnp.concatenate([r_tool @ twist1[:3], r_tool @ twist1[3:]])
            if cfg.approach_speed_limit > 0 or cfg.approach_angular_limit > 0:  # slow near the hardware
                d = jnp.min(self.connector_distances(state.data, ep)[1])
                linear, angular = twist1[:3], twist1[3:]
                if cfg.approach_speed_limit > 0:
                    linear = task.limit_speed(linear, d, cfg.approach_onset, cfg.approach_speed_limit)
                if cfg.approach_angular_limit > 0:
                    angular = task.limit_speed(angular, d, cfg.approach_onset, cfg.approach_angular_limit)
                twist1 = jnp.concatenate([linear, angular])
            q2 = ep.q_cmd[6:]
            # UR5e-2: scripted LIN to the goal, tracked by the same IK (pose error over one step).
            step_n = ep.step + 1
            length = jnp.linalg.norm(ep.ur2_goal - ep.ur2_start)
            progress = jnp.clip(step_n * self.dt * cfg.ur2_speed / jnp.maximum(length, 1e-9), 0.0, 1.0)
            target2 = ep.ur2_start + progress * (ep.ur2_goal - ep.ur2_start)
            pos2, rot2 = kinematics.fk(self.chain2, q2)
            twist2 = jnp.concatenate([target2 - pos2, spatial.orientation_error(ep.ur2_rot, rot2)]) / self.dt
            qdot, ok, ik_info = jax.vmap(functools.partial(kinematics.velocity_ik, config=self._ik_step))(
                self._chains_step, ep.q_cmd.reshape(2, 6), jnp.stack([twist1, twist2]))
            q_cmd = ep.q_cmd + qdot.reshape(-1) * self.dt
        with jax.named_scope("draw_ik"):
            # The draws in progress get their IK iterations, then their check rides along in the
            # physics loop (the next episode's start, see the module docstring).
            draws, decided, draw_ok = jax.vmap(self._advance)(state.task.draws)
        return Controls(q_cmd=q_cmd, ok1=ok[0], ok2=ok[1], ik_code=ik_info.code.astype(jnp.int32),
                        draws=draws, decided=decided, draw_ok=draw_ok)

    def _step_physics(self, data: physics.PhysicsState, ctrl: jax.Array, draws):
        """All the physics of one `step`: ``substeps`` substeps of the running env holding
        ``ctrl``, and the forward pass of each draw at its configuration (the next episode's
        start check). Returns ``(the env's physics state after the substeps, the draws'
        physics states)``. ``benchmarks/env_throughput.py`` replays it alone on a rollout's
        recorded inputs: the physics the env does, without the task logic."""
        if self._fuse_draw_check:
            return self._physics_with_draws(data, ctrl, self._unforwarded(draws, data))
        return self.physics.step(data, ctrl, self.config.substeps), jax.vmap(self._forward)(draws)

    # --- reward ----------------------------------------------------------------------------

    def connector_distances(self, data: physics.PhysicsState, ep: Episode):
        """``(sites [K], dist [K])``: the connector sites of the episode's hardware and their
        distances (m) to UR5e-1's tool centre in ``data``."""
        geo = self._geo
        conn = jnp.asarray(geo.connector_sites)[ep.hardware]
        return conn, jnp.linalg.norm(data.site_xpos[conn] - data.site_xpos[geo.tool_site], axis=1)

    def _shaping_connector(self, data, ep):
        """``(sites [K], dist [K], angle [K], m [])``: the episode's connector sites, their
        distances to the tool and axis angles, and the index of the one the shaping refers to
        (``config.shaping_target``)."""
        geo, cfg = self._geo, self.config
        conn, dist = self.connector_distances(data, ep)
        z_tool = data.site_xmat[geo.tool_site][:, 2]
        z_conn = data.site_xmat[conn][:, :, 2]
        angle = jnp.arccos(jnp.clip(-z_conn @ z_tool, -1.0, 1.0))
        if cfg.shaping_target == "nearest":
            m = jnp.argmin(dist)
        else:
            m = jnp.argmin(task.shaping_cost(dist, angle, cfg.reward, cfg.reward_config))
        return conn, dist, angle, m

    def scripted_action(self, state: State, key: jax.Array, noise: float | None = None) -> jax.Array:
        """A noisy straight approach, for exploration (``SACConfig.scripted_fraction``).

        The linear part points from the tool centre at the nearest connector (Eq. 3-9's, whatever
        ``config.shaping_target``), raised by ``config.scripted_clearance`` where the connector
        faces sideways, at ``config.scripted_speed`` of the speed limit, slowing inside 50 mm
        (see the field); the angular part turns the tool back to the nominal approach
        orientation of its hardware (``config.scripted_turn``; zero if that is 0). Gaussian noise of
        ``config.scripted_noise`` is added to all six entries and the result clipped to
        [-1, 1]. Not the thesis (its SAC explores with uniform random actions); uniform actions
        hardly move the tool and reach no connector (RESULTS.md), and this puts successful
        approaches (and collisions near the hardware) into the replay buffer.

        Args:
          state: :class:`State` of one environment.
          key: PRNG key of the noise.
          noise: the noise's standard deviation; None: ``config.scripted_noise``.

        Returns:
          ``[6]`` action, as :meth:`step` takes it (in ``config.frame``'s axes).
        """
        cfg, data = self.config, state.data
        conn, dist, _, _ = self._shaping_connector(data, state.task.episode)
        target = conn[jnp.argmin(dist)]
        v = data.site_xpos[target] - data.site_xpos[self._geo.tool_site]
        # Aim above a connector on a side face (scripted_clearance; none on a top face): the
        # 40 mm cup reaches the 15 mm capture radius of the ramp's front connectors only from
        # above, its rim clear of the sill 8 mm below them; aimed lower, it lands on the sill.
        n_z = data.site_xmat[target][2, 2]
        v = v.at[2].add(cfg.scripted_clearance * (1.0 - jnp.clip(n_z, 0.0, 1.0)))
        if cfg.frame == "tool":  # world -> tool axes, as step() maps them back
            v = data.site_xmat[self._geo.tool_site].T @ v
        d = jnp.linalg.norm(v)
        speed = cfg.scripted_speed * jnp.clip(d / 0.05, 0.25, 1.0)
        lin = speed * v / jnp.maximum(d, 1e-9)
        ang = jnp.zeros(3, lin.dtype)
        if cfg.scripted_turn > 0:
            hw = state.task.episode.hardware
            hw_pos, hw_rot = self._hardware_pose(hw, 0.0)  # the orientation does not depend on Z
            _, nominal = self._tool_pose(hw, hw_pos, hw_rot, jnp.zeros(3), jnp.zeros(3))
            r_tool = data.site_xmat[self._geo.tool_site]
            err = spatial.orientation_error(nominal, r_tool)  # world axes
            if cfg.frame == "tool":
                err = r_tool.T @ err
            e = jnp.linalg.norm(err)
            ang = err / jnp.maximum(e, cfg.scripted_turn)
        action = jnp.concatenate([lin, ang])
        noise = cfg.scripted_noise if noise is None else noise
        action = action + noise * jax.random.normal(key, (6,), lin.dtype)
        return jnp.clip(action, -1.0, 1.0)

    def _reward_terms(self, data, ep):
        """Terms of Eq. (3-9): the distance to the nearest connector (success), and the
        distance, axis angle and distance to the target screw of the connector ``m`` the shaping
        refers to (``config.shaping_target``)."""
        geo = self._geo
        conn, dist, angle, m = self._shaping_connector(data, ep)
        screw = data.site_xpos[jnp.asarray(geo.screw_sites)[ep.hardware, ep.target_screw]]
        return {
            "min_distance": jnp.min(dist),
            "distance": dist[m],
            "axis_angle": angle[m],
            "screw_distance": jnp.linalg.norm(data.site_xpos[conn[m]] - screw),
        }

    def _reward(self, terms, success, failure, step_n, action, dq1):
        cfg = self.config
        rc = cfg.reward_config
        s, f = success.astype(jnp.float32), failure.astype(jnp.float32)
        args = (terms["distance"], terms["axis_angle"], terms["screw_distance"], s, f)
        if cfg.reward == "r1":
            return task.reward_r1(*args, rc)
        remaining = (cfg.max_steps - step_n).astype(jnp.float32)
        if cfg.reward == "r2":
            return task.reward_r2(*args, remaining, cfg.max_steps, rc)
        speed_fraction = jnp.max(jnp.abs(action[:3]))
        joint_fraction = jnp.max(jnp.abs(dq1)) / (cfg.max_joint_speed * self.dt)
        return task.reward_r3(*args, remaining, cfg.max_steps, speed_fraction, joint_fraction, rc)


def _select(pred, on_true, on_false):
    """``jnp.where`` over two pytrees of one structure with a scalar predicate."""
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)


def _load_scene(path, window_mm, ur1_setback=0.0):
    if path is None:
        from mjxassembly import scene

        return scene.load_installation(*window_mm, ur1_setback=ur1_setback)
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"installation scene {str(path)!r} does not exist")
    return mujoco.MjModel.from_xml_path(str(path))


# --------------------------------------------------------------------------------------------
# Gymnasium
# --------------------------------------------------------------------------------------------


def make_gymnasium_env(config: InstallationConfig | None = None, render_mode: str | None = None, **kwargs: Any):
    """One :class:`InstallationEnv` as a ``gymnasium.Env`` (numpy in and out).

    ``reset(seed=..., options={"curriculum": vec})`` draws an episode; ``step`` returns the
    observation the transition reached (the env's ``info["next_obs"]``), ``terminated`` for
    success and failures, ``truncated`` for the step limit, and the env's metrics in ``info``.
    ``render_mode="rgb_array"`` renders the scene with ``mujoco.Renderer``. Passes
    ``gymnasium.utils.env_checker.check_env``, so Gymnasium-based agents (the thesis used
    Stable-Baselines3) train it unchanged.
    """
    from mjxassembly.envs._gym import InstallationGymEnv

    return InstallationGymEnv(InstallationEnv(config, **kwargs), render_mode=render_mode)
