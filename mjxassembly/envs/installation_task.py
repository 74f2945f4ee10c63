"""Pure task logic of the screw-and-handle phase (thesis Sec. 3.4-3.5), free of any scene.

Everything here is a function of arrays (one environment, no batch axes; vmap for batches) and
is unit-tested with hand-computed values in ``tests/test_installation.py``. The environment in
:mod:`mjxassembly.envs.installation` wires these functions to the physics and the kinematics.

Contents:

* the curriculum parameter vector (:data:`CURRICULUM_SIZE` floats, layout below) and its
  in-jit sampler, the interface through which a curriculum (thesis Sec. 3.6, Tables 3-4 to 3-7)
  sets every initial condition of every environment;
* the observation normalisation of Eq. (3-5) and the 39 x 6 observation rows of Table 3-3;
* the rewards R1, R2 and R3 (Eq. 3-9 to 3-13) with the ``normalize`` / ``exp_normalize``
  the thesis leaves undefined;
* the termination rule (Sec. 3.4.5) and its failure codes.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjxassembly import spatial

__all__ = [
    "CONNECTOR_SET",
    "CURRICULUM_SIZE",
    "DIST_FIELDS",
    "APPROACH_AXIS",
    "HARDWARE",
    "MAX_SCREWS",
    "N_CONNECTORS",
    "OBS_ROWS",
    "FailureCause",
    "RewardConfig",
    "BLOCK_SIZE",
    "curriculum_slice",
    "default_curriculum",
    "euler_features",
    "exp_normalize",
    "hardware_block",
    "make_curriculum",
    "normalize",
    "normalize_position",
    "normalize_relative",
    "reward_r1",
    "reward_r2",
    "reward_r3",
    "sample_distribution",
    "sample_screws",
    "termination",
]

HARDWARE = ("ramp", "hinge_track", "operator")
"""Hardware ids: 0 ramp, 1 hinge track, 2 operator (the thesis' order of difficulty, 3.1.4)."""
N_CONNECTORS = 29
"""Connectors per hardware (thesis 3.3.3); the same for every hardware so they share one
observation space."""
MAX_SCREWS = 6
"""Screw slots in the curriculum vector: the operator has 6 screws (Eq. 3-3), the most of the
three."""
OBS_ROWS = 10 + N_CONNECTORS
"""Rows of the observation (Table 3-3): 1 + 1 + 6 + 1 + 1 + 29 = 39."""
CONNECTOR_SET = ((OBS_ROWS - N_CONNECTORS) * 6, N_CONNECTORS, 6)
"""``(start, count, width)`` of the connector rows in the flat observation: entries 60-233 are
29 rows of 6, in no meaningful order (``SACConfig.set_slice``)."""


class FailureCause(enum.IntEnum):
    """Why an episode ended (``metrics['failure_cause']``); ``NONE`` for success or running.

    The order is the precedence when several happen in one step: a diverged simulation
    overrides everything, a collision beats a cup crash, both beat a missing IK solution, and
    any failure beats success (a gripper that reaches a connector by crashing into the frame
    has crashed). Success beats the step limit.
    """

    NONE = 0
    DIVERGED = 1
    COLLISION = 2
    CUP_CRASH = 3
    NO_IK = 4
    TIMEOUT = 5


FAILURE_NAMES = {int(c): c.name.lower() for c in FailureCause if c != FailureCause.NONE}
"""Code -> log name of every end cause but success, for ``CurriculumHook(causes=...)``."""


# --------------------------------------------------------------------------------------------
# Curriculum parameter vector
# --------------------------------------------------------------------------------------------

DIST_FIELDS = (
    "hardware_z",
    "tool_x",
    "tool_y",
    "tool_z",
    "tool_rx",
    "tool_ry",
    "tool_rz",
    "ur2_x",
    "ur2_y",
    "ur2_z",
    "ur2_screw_z",
)
"""Per-hardware scalar parameters, each stored as a distribution triple ``(low, high, step)``.

Axes are those of the thesis' tables, Webots' y-up convention, attached to the hardware:
``X`` across the frame profile towards UR5e-1, ``Y`` up, ``Z`` along the frame member the
hardware is screwed to (in ``mjxassembly.scene``: the hardware body's y, z and x axes). Read
this way every table row is one field and the tables are consistent: the non-negative
"distance" of the first sub-curriculum is X for the ramp (``C_1`` / ``C_31``, approached from
UR5e-1's side) and Y for the hinge track and the operator (``C_11`` / ``C_21``, approached from
above), and the hardware slides along its member ("initial Z position"):

* ``hardware_z`` [m]: displacement of the hardware along Z from its final position
  ("ramp / hinge track initial Z position", ``C_6``, ``C_28``, ``C_36``).
* ``tool_x``, ``tool_y``, ``tool_z`` [m]: UR5e-1 tool position relative to the hardware's
  handling reference point, the centre of the face it approaches (``C_1``-``C_3``,
  ``C_11``-``C_13``, ``C_21``-``C_23``).
* ``tool_rx``, ``tool_ry``, ``tool_rz`` [rad]: rotations of the tool about X, Y, Z (applied
  in that order, about the fixed axes) from its nominal orientation, the cup axis pointing
  into the approached face (``C_4`` Rz, ``C_5`` Ry; ``C_14`` / ``C_24`` Rx, ``C_15`` / ``C_25``
  Rz).
* ``ur2_x``, ``ur2_y``, ``ur2_z`` [m]: UR5e-2's initial offset from its initial screw point
  ("pass outer space or not", ``C_17``, ``C_29``; "from offset [-0.1, 0, 0.2] move to the
  screw point", ``C_72``).
* ``ur2_screw_z`` [m]: an additional shift of UR5e-2's initial point along Z ("UR5e-2 initial
  screw point Z offset", ``C_27``), kept apart so that it adds to the outer-space offset.

Encoding of a triple: ``step > 0`` draws uniformly from the grid ``low, low + step, ..., high``
(the tables' ``[a, b, ..., c]`` lists); ``step == 0`` draws uniformly from ``[low, high]``
(``range(a, b)``); a fixed value is ``(v, v, 0)``.
"""

APPROACH_AXIS = {"ramp": 0, "hinge_track": 1, "operator": 1}
"""Axis (0 = X, 1 = Y, see :data:`DIST_FIELDS`) along which UR5e-1 approaches each hardware:
the non-negative distance column of the first sub-curriculum (Tables 3-4, 3-6)."""

_BLOCK_FIELDS = (
    tuple((name, 3) for name in DIST_FIELDS)
    + (("initial_screws", MAX_SCREWS), ("target_screws", MAX_SCREWS))
    + (("target_mode", 1), ("ur2_moves", 1))
)
_BLOCK_SIZE = sum(size for _, size in _BLOCK_FIELDS)
_BLOCK_OFFSETS = {}
_offset = 0
for _name, _size in _BLOCK_FIELDS:
    _BLOCK_OFFSETS[_name] = (_offset, _size)
    _offset += _size
del _offset, _name, _size

BLOCK_SIZE = _BLOCK_SIZE
"""Floats per hardware block of the curriculum vector (47)."""
CURRICULUM_SIZE = len(HARDWARE) + len(HARDWARE) * _BLOCK_SIZE
"""Length of the curriculum vector: 3 hardware weights + 3 blocks of 47 floats = 144."""


def hardware_block(curriculum: jax.Array, hardware: jax.Array) -> dict[str, jax.Array]:
    """The fields of one hardware's block of a curriculum vector, for a traced ``hardware``.

    ``curriculum`` [144], ``hardware`` [] int. Returns ``{"triples": [11, 3]`` (the
    :data:`DIST_FIELDS` in order), ``"initial_screws": [6], "target_screws": [6],
    "target_mode": [], "ur2_moves": []}``. jit/vmap-safe (a dynamic slice).
    """
    start = len(HARDWARE) + hardware * _BLOCK_SIZE
    block = jax.lax.dynamic_slice(curriculum, (start,), (_BLOCK_SIZE,))

    def field(name):
        offset, size = _BLOCK_OFFSETS[name]
        return block[offset:offset + size]

    return {
        "triples": block[: 3 * len(DIST_FIELDS)].reshape(len(DIST_FIELDS), 3),
        "initial_screws": field("initial_screws"),
        "target_screws": field("target_screws"),
        "target_mode": field("target_mode")[0],
        "ur2_moves": field("ur2_moves")[0],
    }


class TargetMode(enum.IntEnum):
    """How the target screw point is drawn (``target_mode`` slot; Table 3-6 ``C_16``, ``C_26``).

    ``SAME``: target = initial screw (``C_161``-``C_164``: UR5e-2 starts at the listed screw
    and that screw is the target). ``ANY``: target drawn from ``target_screws`` independently
    of the initial one (``C_166``: random(1..6) -> random(1..6)). ``SAME_TRIPLE``: target drawn
    from ``target_screws`` within the initial screw's triple ``{1,2,3}`` or ``{4,5,6}``
    (``C_165``).
    """

    SAME = 0
    ANY = 1
    SAME_TRIPLE = 2


def curriculum_slice(hardware: str | int | None, field: str) -> slice:
    """Where ``field`` of ``hardware`` lives in the curriculum vector.

    Layout (144 floats): ``[0:3]`` hardware weights (ramp, hinge track, operator; drawn with
    probability proportional to the weight), then one block of 47 floats per hardware in
    :data:`HARDWARE` order: the 11 :data:`DIST_FIELDS` triples (33 floats), ``initial_screws``
    (6 weights over screws 1..6), ``target_screws`` (6 weights), ``target_mode``
    (:class:`TargetMode`), ``ur2_moves`` (1: UR5e-2 moves from its initial point to the target
    screw point from the first step, scripted LIN; 0: it stays).

    ``hardware=None`` with ``field="hardware_weights"`` gives ``slice(0, 3)``.
    """
    if field == "hardware_weights":
        return slice(0, len(HARDWARE))
    if isinstance(hardware, str):
        if hardware not in HARDWARE:
            raise ValueError(f"unknown hardware {hardware!r}; expected one of {HARDWARE}")
        hardware = HARDWARE.index(hardware)
    if hardware is None or not 0 <= int(hardware) < len(HARDWARE):
        raise ValueError(f"hardware must be a name in {HARDWARE} or an index, got {hardware!r}")
    if field not in _BLOCK_OFFSETS:
        raise ValueError(
            f"unknown curriculum field {field!r}; expected 'hardware_weights' or one of "
            f"{tuple(_BLOCK_OFFSETS)}"
        )
    offset, size = _BLOCK_OFFSETS[field]
    start = len(HARDWARE) + int(hardware) * _BLOCK_SIZE + offset
    return slice(start, start + size)


def _encode_distribution(field: str, value) -> np.ndarray:
    """A scalar, ``(low, high)`` or ``(low, high, step)`` -> the ``(low, high, step)`` triple."""
    arr = np.atleast_1d(np.asarray(value, dtype=np.float64))
    if arr.ndim != 1 or arr.size not in (1, 2, 3):
        raise ValueError(
            f"{field}: expected a number, (low, high) or (low, high, step), got {value!r}"
        )
    if arr.size == 1:
        arr = np.array([arr[0], arr[0], 0.0])
    elif arr.size == 2:
        arr = np.array([arr[0], arr[1], 0.0])
    low, high, step = arr
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field}: values must be finite, got {value!r}")
    if high < low:
        raise ValueError(f"{field}: high {high} < low {low}")
    if step < 0:
        raise ValueError(f"{field}: step must be >= 0 (0 = continuous), got {step}")
    if step > 0:
        n = (high - low) / step
        if abs(n - round(n)) > 1e-6:
            raise ValueError(f"{field}: (high - low) = {high - low} is not a multiple of {step}")
    return arr


def _encode_screws(field: str, screws) -> np.ndarray:
    """Screw numbers 1..6 (the thesis counts from 1) -> 6 weights (1 for each listed screw)."""
    screws = np.atleast_1d(np.asarray(screws))
    if screws.size == 0:
        raise ValueError(f"{field}: at least one screw number is needed")
    if not np.all((screws >= 1) & (screws <= MAX_SCREWS)) or not np.all(screws == np.round(screws)):
        raise ValueError(f"{field}: screw numbers must be integers in 1..{MAX_SCREWS}, got {screws}")
    weights = np.zeros(MAX_SCREWS)
    weights[screws.astype(int) - 1] = 1.0
    return weights


def make_curriculum(
    hardware_weights: Sequence[float] = (1.0, 1.0, 1.0),
    base: np.ndarray | None = None,
    **per_hardware: Mapping[str, object],
) -> np.ndarray:
    """Build a curriculum vector ``[CURRICULUM_SIZE]`` (float32 numpy) from named values.

    ``make_curriculum((0, 1, 0), hinge_track={"tool_y": (0, 0.1, 0.01), "initial_screws": [3]})``
    starts from ``base`` (default :func:`default_curriculum`) and overrides the given fields.
    Distribution fields take a number, ``(low, high)`` or ``(low, high, step)`` (see
    :data:`DIST_FIELDS`); ``initial_screws`` / ``target_screws`` take 1-based screw numbers;
    ``target_mode`` a :class:`TargetMode`; ``ur2_moves`` a bool. Raises ``ValueError`` on unknown
    names or bad values. Host-side (numpy); the vector then travels into jit.
    """
    vec = np.array(default_curriculum() if base is None else base, dtype=np.float64)
    if vec.shape != (CURRICULUM_SIZE,):
        raise ValueError(f"base must have shape ({CURRICULUM_SIZE},), got {vec.shape}")
    weights = np.asarray(hardware_weights, dtype=np.float64)
    if weights.shape != (len(HARDWARE),) or np.any(weights < 0) or weights.sum() <= 0:
        raise ValueError(
            f"hardware_weights: expected {len(HARDWARE)} non-negative weights with a positive "
            f"sum, got {hardware_weights!r}"
        )
    vec[curriculum_slice(None, "hardware_weights")] = weights
    for hw, fields in per_hardware.items():
        if hw not in HARDWARE:
            raise ValueError(f"unknown hardware {hw!r}; expected one of {HARDWARE}")
        for field, value in fields.items():
            sl = curriculum_slice(hw, field)
            if field in DIST_FIELDS:
                vec[sl] = _encode_distribution(field, value)
            elif field in ("initial_screws", "target_screws"):
                vec[sl] = _encode_screws(field, value)
            elif field == "target_mode":
                vec[sl] = float(TargetMode(value))
            else:  # ur2_moves
                vec[sl] = float(bool(value))
    return vec.astype(np.float32)


def default_curriculum() -> np.ndarray:
    """The thesis' first sub-curricula for all three hardware, equally weighted. [144] float32.

    Ramp (Table 3-4 stage 1 = Table 3-6 ``C_3x1``): tool 0.03 m from the ramp along X
    (``C_11 = 0.03``), no Y/Z offset, no rotation, ramp at its final position, UR5e-2 at the
    (single) screw point without movement (``C_71``).
    Hinge track (Table 3-6 ``C_1x1``): tool 0.03 m above it (Y, ``C_111``), no X/Z offset or
    rotation, UR5e-2 at screw 3 (``C_161 = 3``), which is also the target, no outer space
    (``C_171``).
    Operator (``C_2x1``): as the hinge track, UR5e-2 at screw 2 or 3 (``C_261 = 2, 3``), no
    screw-point offset (``C_271``), operator at its final position (``C_281``; the table's
    "hinge track initial Z position" in the operator block is read as the operator's), no outer
    space (``C_291``).
    """
    vec = np.zeros(CURRICULUM_SIZE, dtype=np.float64)
    vec[curriculum_slice(None, "hardware_weights")] = 1.0
    first_screws = {"ramp": [1], "hinge_track": [3], "operator": [2, 3]}
    for hw in HARDWARE:
        distance = ("tool_x", "tool_y")[APPROACH_AXIS[hw]]
        vec[curriculum_slice(hw, distance)] = (0.03, 0.03, 0.0)
        vec[curriculum_slice(hw, "initial_screws")] = _encode_screws("initial_screws", first_screws[hw])
        vec[curriculum_slice(hw, "target_screws")] = _encode_screws("target_screws", first_screws[hw])
        vec[curriculum_slice(hw, "target_mode")] = float(TargetMode.SAME)
        vec[curriculum_slice(hw, "ur2_moves")] = 0.0
    return vec.astype(np.float32)


def sample_distribution(key: jax.Array, triple: jax.Array) -> jax.Array:
    """One draw from a ``(low, high, step)`` triple (see :data:`DIST_FIELDS`). [3] -> [].

    ``step > 0``: uniform over the ``round((high - low) / step) + 1`` grid points;
    ``step == 0``: uniform on ``[low, high]`` (exactly ``low`` when ``low == high``).
    """
    low, high, step = triple[0], triple[1], triple[2]
    u = jax.random.uniform(key, (), dtype=jnp.float32)
    safe_step = jnp.where(step > 0, step, 1.0)
    n_points = jnp.round((high - low) / safe_step) + 1.0
    index = jnp.minimum(jnp.floor(u * n_points), n_points - 1.0)
    return jnp.where(step > 0, low + index * safe_step, low + u * (high - low))


def sample_screws(
    key: jax.Array,
    initial_weights: jax.Array,
    target_weights: jax.Array,
    target_mode: jax.Array,
    n_screws: jax.Array,
) -> tuple[jax.Array, jax.Array]:
    """Draw the initial and target screw indices (0-based) of one episode.

    ``initial_weights``, ``target_weights``: [6] weights over screws 1..6; slots at or beyond the
    hardware's ``n_screws`` are ignored. If no listed screw exists on the hardware (all weights
    masked), screw index ``n_screws - 1`` is used, so a table entry such as ``C_164 = 1..6`` on a
    four-screw hinge track means "any of its screws". ``target_mode``: :class:`TargetMode`.
    Returns int32 ``(initial, target)``.
    """
    key_initial, key_target = jax.random.split(key)
    slots = jnp.arange(MAX_SCREWS)
    exists = slots < n_screws

    def draw(k, weights):
        w = jnp.where(exists, jnp.maximum(weights, 0.0), 0.0)
        fallback = jnp.where(slots == n_screws - 1, 1.0, 0.0)
        w = jnp.where(jnp.sum(w) > 0, w, fallback)
        return jax.random.categorical(k, jnp.log(w)).astype(jnp.int32)

    initial = draw(key_initial, initial_weights)
    same_triple = (slots // 3) == (initial // 3)
    target_any = draw(key_target, target_weights)
    target_triple = draw(key_target, jnp.where(same_triple, target_weights, 0.0))
    target = jnp.select(
        [target_mode == TargetMode.ANY, target_mode == TargetMode.SAME_TRIPLE],
        [target_any, target_triple],
        initial,
    )
    return initial, target


# --------------------------------------------------------------------------------------------
# Observation (Sec. 3.4.3, Table 3-3, Eq. 3-5)
# --------------------------------------------------------------------------------------------


def normalize_position(pos: jax.Array, midpoint: jax.Array, max_range: jax.Array) -> jax.Array:
    """Eq. (3-5): ``(pos - midpoint) / (max_range / 2)`` per axis, clipped to [-1, 1]. [..., 3].

    ``midpoint``, ``max_range`` [3]: centre and extent of the combined reach of both arms. The
    clip keeps the observation inside the Box even when a point leaves the reach box (a joint
    centre of a folded arm below the table plane, say).
    """
    return jnp.clip((pos - midpoint) / (max_range / 2), -1.0, 1.0)


def normalize_relative(rel: jax.Array, max_range: jax.Array) -> jax.Array:
    """Eq. (3-5) for a difference of two positions, clipped to [-1, 1]. [..., 3].

    Two points inside the reach box differ by at most ``max_range`` per axis, so a relative
    position spans ``[-max_range, max_range]``: midpoint 0 and half-range ``max_range`` in Eq.
    (3-5), i.e. ``rel / max_range``.
    """
    return jnp.clip(rel / max_range, -1.0, 1.0)


def euler_features(rot: jax.Array) -> jax.Array:
    """Extrinsic x-y-z Euler angles of ``rot`` scaled to [-1, 1]. [3, 3] -> [3].

    ``alpha, gamma`` in ``(-pi, pi]`` are divided by pi, ``beta`` in ``[-pi/2, pi/2]`` by pi/2
    (the thesis scales every observation entry to [-1, 1], Sec. 3.4.3).
    """
    euler = spatial.mat_to_euler_xyz(rot)
    scale = jnp.array([math.pi, math.pi / 2, math.pi], dtype=euler.dtype)
    return jnp.clip(euler / scale, -1.0, 1.0)


# --------------------------------------------------------------------------------------------
# Rewards (Sec. 3.5.1, Eq. 3-9 to 3-13)
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Ranges that give the thesis' ``normalize`` and ``exp_normalize`` a meaning.

    The thesis writes ``normalize(x)`` and ``exp_normalize(x)`` without defining them. Here,
    for a non-negative quantity ``x`` with a chosen range ``x_max`` or scale ``lam``:

    * ``normalize(x) = clip(x / x_max, 0, 1)``: linear, 0 at ``x = 0``, 1 from ``x_max`` on;
    * ``exp_normalize(x) = 1 - exp(-x / lam)``: 0 at ``x = 0``, tends to 1, slope ``1 / lam`` at
      0, so it is most sensitive near the goal ("to make the agent more sensitive to the
      distance", Sec. 3.5.1).

    Each field below is the range or scale of one quantity.
    """

    distance_range: float = 0.5
    """``x_max`` [m] of ``normalize(min_i D_ec_i)`` in R1. The farthest initial tool offset of
    the curricula is about |(0.3, 0.15, 0.15)| = 0.37 m."""
    angle_range: float = math.pi
    """``x_max`` [rad] of ``normalize(eulerD_ec_m)`` in R1: the largest angle between two
    axes."""
    screw_distance_range: float = 0.5
    """``x_max`` [m] of ``normalize(D_cs)`` (connector to target screw point) in R1-R3; the
    hinge track, the longest hardware, is about 0.33 m long (Eq. 3-1)."""
    exp_distance_scale: float = 0.1
    """``lam`` [m] of ``exp_normalize(min_i D_ec_i)`` in r_t (Eq. 3-11)."""
    exp_angle_scale: float = 1.0
    """``lam`` [rad] of ``exp_normalize(eulerD_ec_m)`` in r_t (Eq. 3-11)."""
    failure_penalty: float = 10.0
    """R1's failure penalty (Eq. 3-10: ``-Failure x 10``)."""
    success_bonus: float = 10.0
    """R1's success bonus (Eq. 3-10: ``Success x (10 + ...)``)."""
    failure_discount: float = 0.99
    """Discount of the remaining steps' rewards that R2/R3 pay at once on a failure
    (Eq. 3-12's ``r_t x ep_remain`` becomes ``r_t x sum_{k=1..ep_remain} gamma^k``); set it
    to the learner's discount (the thesis': 0.99), or 1 for the thesis' undiscounted sum.
    The thesis means a failure to be worth ``ep_max`` less than living on at ``r_t`` (Sec.
    3.5.1); a learner maximising the *discounted* return sees the undiscounted lump instead as
    a gift: failing at step 5 with r_t = 1.65 pays -100 + 1.65 x 95 = +57 at once, more than
    the critic values living on early in training (measured: SAC on Task 1 stage 1 learned
    to crash within 7 steps, entropy -19, after 3,000 steps). Discounted, the lump is
    -100 + 1.65 x 60.9 = +0.5 and the failure costs exactly ``ep_max`` of discounted value."""
    success_scale: float = 1.0
    """Factor on R2's and R3's success term ``2 ep_max (1 - normalize(D_cs))`` (1: the thesis).
    Not the thesis; for experiments on how much succeeding must be worth. On Task 1 stage 1
    (every start 34.5 mm from the connector, r_t = 1.708) a critic that bootstraps through the
    time limit values standing still at 1.708 / (1 - 0.99) = 170.8 and the straight approach
    at 194.2 (13 steps, the success step paying 197.1): at 1, succeeding is worth only about
    14 % more than doing nothing (RESULTS.md, "Thirty-ninth session: what the final policies
    do")."""

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"RewardConfig.{field.name} must be a positive number, got {value!r}")
        if self.failure_discount > 1:
            raise ValueError(f"RewardConfig.failure_discount must be in (0, 1], got {self.failure_discount!r}")


def normalize(x: jax.Array, x_max: float) -> jax.Array:
    """``clip(x / x_max, 0, 1)``: the thesis' ``normalize`` for a non-negative quantity."""
    return jnp.clip(x / x_max, 0.0, 1.0)


def exp_normalize(x: jax.Array, scale: float) -> jax.Array:
    """``1 - exp(-x / scale)``: the thesis' ``exp_normalize``, in [0, 1) for ``x >= 0``."""
    return 1.0 - jnp.exp(-jnp.maximum(x, 0.0) / scale)


def shaping_cost(distance, axis_angle, reward: str, cfg: RewardConfig):
    """Shaping cost of each connector for ``reward`` (``"r1"``, ``"r2"``, ``"r3"``): the
    distance and angle terms the reward subtracts from 2, ``normalize(D) + normalize(angle)``
    for R1 (Eq. 3-10) and ``exp_normalize(D) + exp_normalize(angle)`` for R2/R3 (r_t, Eq.
    3-11). ``distance`` [m] and ``axis_angle`` [rad] of the same shape; returns that shape. Its
    argmin over the connectors is the ``m`` of ``InstallationConfig.shaping_target="best"``,
    with which the shaping term is the best over all connectors and continuous in the state."""
    if reward == "r1":
        return normalize(distance, cfg.distance_range) + normalize(axis_angle, cfg.angle_range)
    return (exp_normalize(distance, cfg.exp_distance_scale)
            + exp_normalize(axis_angle, cfg.exp_angle_scale))


def reward_r1(min_distance, axis_angle, screw_distance, success, failure, cfg: RewardConfig):
    """R1, Eq. (3-10) with m from Eq. (3-9). All arguments scalars; returns [].

    ``min_distance`` = min_i D_ec_i [m] (tool to nearest connector), ``axis_angle`` =
    eulerD_ec_m [rad] (angle between the cup axis and the inward normal of that connector: the
    thesis' "eular distance" cannot be the Euclidean one, which would repeat the first term),
    ``screw_distance`` = D_cs [m] (that connector to the target screw point), ``success`` and
    ``failure`` in {0, 1}.

    ``R1 = -10 Failure + Success (10 + (1 - normalize(D_cs))) + 2 - normalize(min D_ec)
    - normalize(eulerD_ec_m)``. Two readings of the garbled print: the closing parenthesis is
    taken after the first ``normalize`` (so the shaping term lies in [0, 2]), and the printed
    ``+ D_cs`` becomes ``+ (1 - normalize(D_cs))`` because the text says the agent "earn[s] more
    points when it connected the hardware closer to the force point", as R2 does. Range:
    ``[-10, 13]``.

    As printed, R1 rewards not succeeding: the shaping is paid on every step and the success
    (about 13) ends the episode, so with the discount 0.99 staying near a connector at about
    1.9 per step for a 100-step limit is worth about 120, a success after 10 steps about 29,
    after 99 steps 118. SAC learns to hover, and its episodes run to the limit (RESULTS.md,
    exp. 3).
    """
    shaping = 2.0 - normalize(min_distance, cfg.distance_range) - normalize(axis_angle, cfg.angle_range)
    bonus = cfg.success_bonus + 1.0 - normalize(screw_distance, cfg.screw_distance_range)
    return -cfg.failure_penalty * failure + success * bonus + shaping


def step_reward_rt(min_distance, axis_angle, cfg: RewardConfig):
    """r_t, Eq. (3-11): ``2 - exp_normalize(min D_ec) - exp_normalize(eulerD_ec_m)`` in (0, 2]."""
    return (
        2.0
        - exp_normalize(min_distance, cfg.exp_distance_scale)
        - exp_normalize(axis_angle, cfg.exp_angle_scale)
    )


def reward_r2(min_distance, axis_angle, screw_distance, success, failure, steps_remaining,
              max_steps, cfg: RewardConfig):
    """R2, Eq. (3-12). Scalars; returns [].

    ``R2 = Failure (-ep_max + r_t ep_remain) + Success (2 ep_max (1 - normalize(D_cs))) + r_t``
    (the success term times ``cfg.success_scale``, 1 as printed) with ``ep_max = max_steps``
    (100) and ``ep_remain = steps_remaining`` (steps left after this one): a failure costs
    ``ep_max`` but is paid the current r_t for every step it will not take, so failing near a
    connector is still worth more than failing far away. The steps not
    taken are discounted by ``cfg.failure_discount`` gamma (``ep_remain`` becomes
    ``sum_{k=1..ep_remain} gamma^k = gamma (1 - gamma^ep_remain) / (1 - gamma)``; gamma = 1 is
    the printed formula), see :class:`RewardConfig`. Range: ``[-ep_max, (2 + r_t) ep_max]``,
    i.e. [-100, 202] at ``ep_max = 100``.
    """
    rt = step_reward_rt(min_distance, axis_angle, cfg)
    g = cfg.failure_discount
    n = jnp.asarray(steps_remaining, jnp.float32)
    remaining = n if g == 1.0 else g * (1.0 - g ** n) / (1.0 - g)
    return (
        failure * (-max_steps + rt * remaining)
        + success * (cfg.success_scale * 2.0 * max_steps
                     * (1.0 - normalize(screw_distance, cfg.screw_distance_range)))
        + rt
    )


def reward_r3(min_distance, axis_angle, screw_distance, success, failure, steps_remaining,
              max_steps, linear_speed_fraction, joint_step_fraction, cfg: RewardConfig):
    """R3, Eq. (3-13). Scalars; returns [].

    ``R3 = R2 + Success (1 - normalize(max(|Vx|, |Vy|, |Vz|))) - normalize(max_j MotorD_j)``.
    ``linear_speed_fraction`` = max(|Vx|, |Vy|, |Vz|) / max linear speed, i.e. max |a_0..2| of
    the clipped action (normalize's range is the speed limit); ``joint_step_fraction`` =
    max_j |dq_j| / (max joint speed x control period): UR5e-1's largest joint motion this step as
    a fraction of what the joint speed limit allows. Both are clipped to [0, 1]. Range: R2's
    range widened by [-1, +1].
    """
    r2 = reward_r2(min_distance, axis_angle, screw_distance, success, failure, steps_remaining,
                   max_steps, cfg)
    return (
        r2
        + success * (1.0 - normalize(linear_speed_fraction, 1.0))
        - normalize(joint_step_fraction, 1.0)
    )


def singularity_penalty(sigma_min, onset, weight):
    """``weight * clip(1 - sigma_min / onset, 0, 1)``: 0 at and above ``onset``, rising linearly
    to ``weight`` at a singular Jacobian (``InstallationConfig.singularity_penalty``; not in
    the thesis). Scalars; returns []."""
    return weight * jnp.clip(1.0 - sigma_min / onset, 0.0, 1.0)


def approach_penalty(distance, speed, onset, safe_speed, crash_speed, weight):
    """``weight * clip(1 - distance / onset, 0, 1) * clip((speed - safe_speed) / (crash_speed -
    safe_speed), 0, 1)`` (``InstallationConfig.approach_penalty``; not in the thesis): 0 farther
    than ``onset`` from the nearest connector or at and below ``safe_speed``, ``weight`` at the
    connector at ``crash_speed`` or faster, bilinear in between. ``distance`` (m): the tool to
    the nearest connector of the episode's hardware; ``speed`` (m/s): the tool speed over the
    control step, the one a cup crash compares with ``crash_speed``. Scalars; returns [].

    Why: a cup crash (the cup touching the hardware faster than ``crash_speed``) is the
    operator's main failure in Task 2 (5.7 % of its episodes, RESULTS.md "Twenty-fourth
    session"), and its only signal is the terminal failure. This one comes on every fast step
    near the hardware. Scale: at ``weight = 1`` at most 1 a step, against R3's shaping of up
    to about 2 a step (r_t, Eq. 3-11) and the failure's ``ep_max`` (100) of discounted value;
    0.5 at the connector at 0.0375 m/s with the defaults (onset 0.05 m, safe speed 0.025 m/s,
    crash speed 0.05 m/s)."""
    proximity = jnp.clip(1.0 - distance / onset, 0.0, 1.0)
    excess = jnp.clip((speed - safe_speed) / (crash_speed - safe_speed), 0.0, 1.0)
    return weight * proximity * excess


def limit_speed(velocity, distance, onset, limit):
    """``velocity`` [3] scaled down to norm ``limit`` where it is faster and ``distance <
    onset``, else unchanged (``InstallationConfig.approach_speed_limit``; not in the thesis):
    the direction is kept. ``distance`` and ``onset`` in m, ``limit`` in the units of
    ``velocity``; returns [3]."""
    speed = jnp.linalg.norm(velocity)
    scale = jnp.minimum(1.0, limit / jnp.maximum(speed, 1e-12))
    return velocity * jnp.where(distance < onset, scale, 1.0)


# --------------------------------------------------------------------------------------------
# Termination (Sec. 3.4.5)
# --------------------------------------------------------------------------------------------


def termination(diverged, collision, cup_crash, no_ik, success, step, max_steps):
    """Done flag and cause of one transition (Sec. 3.4.5). Scalars; returns ``(done, cause,
    success)`` with ``cause`` an int32 :class:`FailureCause` and ``success`` the effective
    success (False when a failure happened in the same step).

    ``step`` is the number of steps taken including this one; the episode times out when it
    reaches ``max_steps`` (100 in the thesis) without success or failure.
    """
    timeout = step >= max_steps
    failure_cause = jnp.select(
        [diverged, collision, cup_crash, no_ik],
        [FailureCause.DIVERGED, FailureCause.COLLISION, FailureCause.CUP_CRASH, FailureCause.NO_IK],
        FailureCause.NONE,
    )
    failed = failure_cause != FailureCause.NONE
    success = jnp.logical_and(success, ~failed)
    cause = jnp.where(
        ~failed & ~success & timeout, FailureCause.TIMEOUT, failure_cause
    ).astype(jnp.int32)
    done = failed | success | timeout
    return done, cause, success
