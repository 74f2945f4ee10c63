"""One physics interface, two engines: MJX (`mujoco.mjx`) and MuJoCo C on all CPU cores.

Task code is written once against :class:`Model` and :class:`PhysicsState` and never branches
on the engine::

    model = make_model("scenes/installation.xml", contact_groups={"ur1": ["ur1_"], ...})
    state = jax.vmap(model.reset)(qpos0)                    # [B, nq] -> batched PhysicsState
    state = jax.vmap(lambda s, u: model.step(s, u, 10))(state, ctrl)   # 10 substeps

* ``engine="mjx"``: `mujoco.mjx` (JAX implementation). `step` runs ``substeps`` x
  ``mjx.step`` in a ``lax.fori_loop``; vmapping it batches the environments on the device.
* ``engine="c"``: MuJoCo C behind ``jax.pure_callback(..., vmap_method="broadcast_all")``, so
  a vmapped (even nested-vmapped) call reaches the host as *one* callback holding the whole
  batch, which ``mujoco.batch.Batch`` steps on all cores in C++ threads (the substeps of
  every env in one call, no Python per env or per substep, the GIL released). On a 2-core CPU this is three orders of magnitude
  faster than MJX (DESIGN.md, "Physics": MJX 83-368 steps/s at batch 64, MuJoCo C 185,000
  steps/s on one thread).

Conventions shared by both engines (they are what makes them agree):

* The state is complete: ``qpos, qvel, act, history, ctrl, mocap_pos, mocap_quat, time,
  qacc_warmstart`` and the per-environment model ``params``. Every call rebuilds the
  simulator data from these fields alone, so a ``lax.scan`` over the C engine is
  deterministic and a saved state continues exactly; the public fields are the truth
  (editing ``state.qpos`` edits the simulation).
* Observables follow ``mj_step``: after `step`, ``qpos``, ``qvel`` and ``time`` are the
  integrated state, while ``site_xpos``, ``site_xmat``, ``sensordata`` and the contacts were
  computed by the forward pass at the start of each substep, i.e. the site poses and sensors
  lag the returned ``qpos`` by one substep (``opt.timestep``). `reset` runs ``mj_forward``,
  so there they describe ``qpos`` itself.
* ``contacts[i, j]`` is True if any contact with ``dist < 0`` (penetration) joined a geom of
  group ``i`` and a geom of group ``j`` in any substep of the call; it is symmetric, and a
  geom may belong to several groups.
* ``diverged`` is True if, after the call, ``qpos``, ``qvel`` or the last substep's ``qacc``
  hold a NaN/Inf, ``|qpos|`` or ``|qvel|`` exceed MuJoCo's ``mjMAXVAL`` (1e10, the bound of
  ``mj_checkPos``/``mj_checkVel``), or ``|qacc|`` exceeds ``qacc_limit`` (a runaway
  acceleration; default 1e6 rad/s^2 or m/s^2, about 1e5 g, far above any contact transient
  of a well-posed robot scene). NaN persists once it appears, so checking at the end of the
  call catches a NaN in any substep. MuJoCo's automatic reset on a bad state
  (``mjDSBL_AUTORESET``) is disabled in the C engine so both engines hand the bad state back
  and let the task reset the environment; environments never share state, so a diverged one
  cannot poison the others.

MJX computes in float32 (JAX's default), the C engine in float64 and hands back float32
(float64 under ``jax_enable_x64``); tests/test_physics.py gives the resulting tolerances.

Known engine difference (MuJoCo 3.17): with ``implicitfast``, MuJoCo C drops the velocity
derivative of an actuator whose force is clamped by its ``forcerange``, MJX keeps it. While a
servo saturates, the implicit damping term differs and so do the trajectories (measured on the
test scene: 0.45 rad/s after one 2 ms step with saturated servos, 7e-7 without forcerange);
unsaturated, the engines agree to float32 precision.
"""

from __future__ import annotations

import copy
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence, Union

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct

__all__ = [
    "ENGINES",
    "MJMAXVAL",
    "PARAM_FIELDS",
    "Model",
    "PhysicsState",
    "default_engine",
    "make_model",
]

ENGINES = ("mjx", "c")
"""Engine names accepted by `make_model`."""

MJMAXVAL = 1e10
"""MuJoCo's ``mjMAXVAL``: ``mj_checkPos``/``mj_checkVel`` treat larger values as a bad state."""

PARAM_FIELDS = (
    "geom_friction",
    "jnt_stiffness",
    "dof_damping",
    "dof_armature",
    "body_mass",
    "actuator_gainprm",
    "actuator_biasprm",
)
"""Model fields that may be overridden per environment through ``params``.

Each is an ``MjModel`` array used directly by the dynamics of both engines (shapes as in
``MjModel``: ``geom_friction [ngeom, 3]``, ``jnt_stiffness [njnt]``, ``dof_damping [nv]``,
``dof_armature [nv]``, ``body_mass [nbody]``, ``actuator_gainprm / actuator_biasprm [nu, 10]``).
Constants that ``mj_setConst`` derives from them at compile time (``body_subtreemass``,
``dof_invweight0``, ...) keep their compiled values in both engines. ``dof_frictionloss`` is
deliberately absent: MJX sizes its friction-loss constraint rows from the compiled model, so
overriding a zero friction loss would silently differ between engines.
"""

SourceLike = Union[str, os.PathLike, mujoco.MjModel]


@struct.dataclass
class PhysicsState:
    """State and observables of one environment (add leading batch dims by vmapping).

    Shapes are per environment; ``G`` is the number of contact groups.

    Attributes:
      qpos: joint positions ``[nq]`` (rad, m; quaternions for free/ball joints).
      qvel: joint velocities ``[nv]`` (rad/s, m/s).
      ctrl: actuator controls applied during the last call ``[nu]``.
      mocap_pos: mocap body positions ``[nmocap, 3]`` (m, world frame).
      mocap_quat: mocap body orientations ``[nmocap, 4]`` (w, x, y, z).
      time: simulation time ``[]`` (s).
      site_xpos: site positions ``[nsite, 3]`` (m, world frame).
      site_xmat: site orientations ``[nsite, 3, 3]`` (columns are the site axes in world).
      sensordata: sensor outputs ``[nsensordata]``.
      contacts: ``[G, G]`` bool, any penetrating contact between two groups (symmetric).
      diverged: ``[]`` bool, the simulation blew up (see the module docstring).
      act: actuator activations ``[na]`` (engine state).
      history: actuator delay buffer ``[nhistory]`` (engine state).
      qacc_warmstart: solver warm start, the last substep's ``qacc`` ``[nv]`` (engine state).
      params: per-environment model overrides, ``{field: array}`` with fields from
        `PARAM_FIELDS` (empty dict: the compiled model).
    """

    qpos: jax.Array
    qvel: jax.Array
    ctrl: jax.Array
    mocap_pos: jax.Array
    mocap_quat: jax.Array
    time: jax.Array
    site_xpos: jax.Array
    site_xmat: jax.Array
    sensordata: jax.Array
    contacts: jax.Array
    diverged: jax.Array
    act: jax.Array
    history: jax.Array
    qacc_warmstart: jax.Array
    params: dict


def default_engine() -> str:
    """``"mjx"`` when JAX's default backend is a GPU, else ``"c"``."""
    return "mjx" if jax.default_backend() == "gpu" else "c"


def make_model(
    source: SourceLike,
    engine: Optional[str] = None,
    contact_groups: Optional[Mapping[str, Sequence[Union[str, int]]]] = None,
    nthread: Optional[int] = None,
    qacc_limit: float = 1e6,
) -> "Model":
    """Build a physics `Model` for one scene.

    Args:
      source: path to an MJCF file, an MJCF XML string, or a ``mujoco.MjModel`` (used as is;
        the model is copied, later edits to it are not seen).
      engine: ``"mjx"``, ``"c"`` or None for `default_engine`.
      contact_groups: ordered mapping ``group name -> geom-name prefixes or geom ids``
        defining the groups of the contact matrix; None gives a ``[0, 0]`` matrix.
      nthread: C-engine worker threads (None: the CPUs this process may use).
      qacc_limit: ``|qacc|`` above this marks an environment as diverged (rad/s^2, m/s^2).

    Returns:
      The model.

    Raises:
      ValueError: unknown engine, unreadable source, a group prefix or id that matches no
        geom, a non-positive ``nthread`` or ``qacc_limit``.
    """
    engine = default_engine() if engine is None else engine
    if engine not in ENGINES:
        raise ValueError(f"unknown physics engine {engine!r}; expected one of {ENGINES}")
    mj_model = _load(source)
    if nthread is None:
        nthread = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if int(nthread) < 1:
        raise ValueError(f"nthread must be >= 1, got {nthread}")
    if not qacc_limit > 0:
        raise ValueError(f"qacc_limit must be > 0, got {qacc_limit}")
    return Model(mj_model, engine, contact_groups or {}, int(nthread), float(qacc_limit))


def _load(source: SourceLike) -> mujoco.MjModel:
    if isinstance(source, mujoco.MjModel):
        return copy.copy(source)
    if isinstance(source, os.PathLike) or (
        isinstance(source, str) and not source.lstrip().startswith("<")
    ):
        path = Path(source)
        if not path.is_file():
            raise ValueError(f"MJCF file {str(path)!r} does not exist")
        return mujoco.MjModel.from_xml_path(str(path))
    if isinstance(source, str):
        return mujoco.MjModel.from_xml_string(source)
    raise ValueError(
        f"source must be an MJCF path, an MJCF XML string or a mujoco.MjModel, got {type(source)}"
    )


def _group_membership(
    mj_model: mujoco.MjModel, contact_groups: Mapping[str, Sequence[Union[str, int]]]
) -> np.ndarray:
    """``[ngeom, G]`` bool: geom g belongs to group i."""
    names = [mj_model.geom(g).name for g in range(mj_model.ngeom)]
    member = np.zeros((mj_model.ngeom, len(contact_groups)), bool)
    for i, (group, entries) in enumerate(contact_groups.items()):
        if isinstance(entries, (str, int)):
            raise ValueError(
                f"contact group {group!r} must be a sequence of geom-name prefixes or ids, "
                f"got {entries!r}"
            )
        for entry in entries:
            if isinstance(entry, (int, np.integer)) and not isinstance(entry, bool):
                if not 0 <= entry < mj_model.ngeom:
                    raise ValueError(
                        f"contact group {group!r}: geom id {entry} outside [0, {mj_model.ngeom})"
                    )
                member[entry, i] = True
            elif isinstance(entry, str) and entry:
                hits = [g for g, n in enumerate(names) if n.startswith(entry)]
                if not hits:
                    raise ValueError(
                        f"contact group {group!r}: prefix {entry!r} matches no geom name"
                    )
                member[hits, i] = True
            else:
                raise ValueError(
                    f"contact group {group!r}: entries must be non-empty geom-name prefixes "
                    f"or geom ids, got {entry!r}"
                )
    return member


class Model:
    """A scene ready to simulate with one engine. Build it with `make_model`.

    Attributes:
      engine: ``"mjx"`` or ``"c"``.
      mj_model: the compiled ``mujoco.MjModel`` (do not edit; build a new model instead).
      nq, nv, nu, na, nsite, nmocap, nsensordata, ngeom, nbody, njnt: model sizes.
      group_names: contact-group names, the order of the ``contacts`` axes.
      qacc_limit: divergence threshold on ``|qacc|``.
    """

    def __init__(
        self,
        mj_model: mujoco.MjModel,
        engine: str,
        contact_groups: Mapping[str, Sequence[Union[str, int]]],
        nthread: int,
        qacc_limit: float,
    ):
        self.engine = engine
        self.mj_model = mj_model
        m = mj_model
        self.nq, self.nv, self.nu, self.na = m.nq, m.nv, m.nu, m.na
        self.nsite, self.nmocap, self.nsensordata = m.nsite, m.nmocap, m.nsensordata
        self.ngeom, self.nbody, self.njnt = m.ngeom, m.nbody, m.njnt
        self.nhistory = int(getattr(m, "nhistory", 0))
        self.group_names = tuple(contact_groups)
        self.qacc_limit = qacc_limit
        self._membership = _group_membership(m, contact_groups)
        self._dtype = jnp.zeros(()).dtype  # float32, or float64 under jax_enable_x64
        mocap_bodies = np.flatnonzero(m.body_mocapid >= 0)
        order = np.argsort(m.body_mocapid[mocap_bodies])
        self._mocap_pos0 = np.asarray(m.body_pos[mocap_bodies[order]])
        self._mocap_quat0 = np.asarray(m.body_quat[mocap_bodies[order]])
        self._history0 = np.array(mujoco.MjData(m).history)
        self._param_shapes = {name: tuple(getattr(m, name).shape) for name in PARAM_FIELDS}
        if engine == "mjx":
            self._impl = _MjxEngine(self)
        else:
            self._impl = _CEngine(self, nthread)

    def __repr__(self) -> str:
        return (
            f"Model(engine={self.engine!r}, nq={self.nq}, nv={self.nv}, nu={self.nu}, "
            f"nsite={self.nsite}, nmocap={self.nmocap}, groups={self.group_names})"
        )

    @property
    def ngroups(self) -> int:
        return len(self.group_names)

    def site_id(self, name: str) -> int:
        """Id of the site called ``name``; ValueError if there is none."""
        return self._id(mujoco.mjtObj.mjOBJ_SITE, name, "site")

    def body_id(self, name: str) -> int:
        """Id of the body called ``name``; ValueError if there is none."""
        return self._id(mujoco.mjtObj.mjOBJ_BODY, name, "body")

    def joint_qpos_adr(self, name: str) -> int:
        """Address in ``qpos`` of the joint called ``name``; ValueError if there is none."""
        return int(self.mj_model.jnt_qposadr[self._id(mujoco.mjtObj.mjOBJ_JOINT, name, "joint")])

    def actuator_id(self, name: str) -> int:
        """Id (index into ``ctrl``) of the actuator called ``name``; ValueError if none."""
        return self._id(mujoco.mjtObj.mjOBJ_ACTUATOR, name, "actuator")

    def sensor_slice(self, name: str) -> slice:
        """``sensordata[sensor_slice(name)]`` is the output of the sensor called ``name``."""
        i = self._id(mujoco.mjtObj.mjOBJ_SENSOR, name, "sensor")
        adr = int(self.mj_model.sensor_adr[i])
        return slice(adr, adr + int(self.mj_model.sensor_dim[i]))

    def group_id(self, name: str) -> int:
        """Index of contact group ``name`` in the ``contacts`` matrix."""
        if name not in self.group_names:
            raise ValueError(f"unknown contact group {name!r}; groups are {self.group_names}")
        return self.group_names.index(name)

    def _id(self, obj: mujoco.mjtObj, name: str, kind: str) -> int:
        i = mujoco.mj_name2id(self.mj_model, obj, name)
        if i < 0:
            raise ValueError(f"the model has no {kind} called {name!r}")
        return int(i)

    # --- the interface --------------------------------------------------------------------

    def reset(
        self,
        qpos: jax.Array,
        qvel: Optional[jax.Array] = None,
        ctrl: Optional[jax.Array] = None,
        mocap_pos: Optional[jax.Array] = None,
        mocap_quat: Optional[jax.Array] = None,
        params: Optional[Mapping[str, jax.Array]] = None,
    ) -> PhysicsState:
        """State of one environment at ``qpos`` with valid observables (runs ``mj_forward``).

        Pure and jit/vmap-safe; vmap it for a batch.

        Args:
          qpos: ``[nq]``. qvel: ``[nv]`` (default 0). ctrl: ``[nu]`` (default 0).
          mocap_pos: ``[nmocap, 3]``, mocap_quat: ``[nmocap, 4]`` (default: the MJCF poses).
          params: optional per-environment overrides ``{field: array}`` of `PARAM_FIELDS`,
            kept in the state and used by every later `step`.

        Returns:
          The `PhysicsState` (time 0, zero activations and warm start).
        """
        dt = self._dtype
        qpos = self._check("qpos", qpos, (self.nq,))
        qvel = self._check("qvel", qvel, (self.nv,), default=np.zeros(self.nv))
        ctrl = self._check("ctrl", ctrl, (self.nu,), default=np.zeros(self.nu))
        mocap_pos = self._check("mocap_pos", mocap_pos, (self.nmocap, 3), default=self._mocap_pos0)
        mocap_quat = self._check(
            "mocap_quat", mocap_quat, (self.nmocap, 4), default=self._mocap_quat0
        )
        params = self._check_params(params)
        state = PhysicsState(
            qpos=qpos,
            qvel=qvel,
            ctrl=ctrl,
            mocap_pos=mocap_pos,
            mocap_quat=mocap_quat,
            time=jnp.zeros((), dt),
            site_xpos=jnp.zeros((self.nsite, 3), dt),
            site_xmat=jnp.zeros((self.nsite, 3, 3), dt),
            sensordata=jnp.zeros((self.nsensordata,), dt),
            contacts=jnp.zeros((self.ngroups, self.ngroups), bool),
            diverged=jnp.zeros((), bool),
            act=jnp.zeros((self.na,), dt),
            history=jnp.asarray(self._history0, dt),
            qacc_warmstart=jnp.zeros((self.nv,), dt),
            params=params,
        )
        return self._impl.run(state, 0)

    def step(self, state: PhysicsState, ctrl: jax.Array, substeps: int) -> PhysicsState:
        """Advance one environment by ``substeps`` x ``mj_step`` holding ``ctrl``.

        Pure and jit/vmap/scan-safe; ``substeps`` is static.

        Args:
          state: the `PhysicsState`.
          ctrl: ``[nu]`` actuator controls, held over the substeps.
          substeps: number of physics steps (int >= 1).

        Returns:
          The new state; observables as described in the module docstring.
        """
        if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps must be a static int >= 1, got {substeps!r}")
        self._check_state(state)
        ctrl = self._check("ctrl", ctrl, (self.nu,))
        return self._impl.run(state.replace(ctrl=ctrl), int(substeps))

    def replace_mocap(
        self,
        state: PhysicsState,
        mocap_pos: Optional[jax.Array] = None,
        mocap_quat: Optional[jax.Array] = None,
    ) -> PhysicsState:
        """Set the kinematic (mocap) bodies; None keeps the current value.

        Site poses on mocap bodies follow at the next `step` (or `reset`).

        Args:
          mocap_pos: ``[nmocap, 3]`` (m). mocap_quat: ``[nmocap, 4]`` (w, x, y, z).
        """
        if mocap_pos is not None:
            state = state.replace(
                mocap_pos=self._check("mocap_pos", mocap_pos, (self.nmocap, 3))
            )
        if mocap_quat is not None:
            state = state.replace(
                mocap_quat=self._check("mocap_quat", mocap_quat, (self.nmocap, 4))
            )
        return state

    # --- validation -----------------------------------------------------------------------

    def _check(self, name, value, shape, default=None) -> jax.Array:
        if value is None:
            if default is None:
                raise ValueError(f"{name} is required")
            value = default
        value = jnp.asarray(value, self._dtype)
        if value.shape != shape:
            raise ValueError(
                f"{name} must have shape {shape} per environment (vmap for batches), "
                f"got {value.shape}"
            )
        return value

    def _check_params(self, params) -> dict:
        if not params:
            return {}
        out = {}
        for name in sorted(params):
            if name not in self._param_shapes:
                raise ValueError(
                    f"params: {name!r} cannot be overridden; allowed fields are {PARAM_FIELDS}"
                )
            out[name] = self._check(f"params[{name!r}]", params[name], self._param_shapes[name])
        return out

    def _check_state(self, state: PhysicsState) -> None:
        if not isinstance(state, PhysicsState):
            raise ValueError(f"state must be a PhysicsState, got {type(state)}")
        for name, shape in (
            ("qpos", (self.nq,)),
            ("qvel", (self.nv,)),
            ("act", (self.na,)),
            ("qacc_warmstart", (self.nv,)),
            ("mocap_pos", (self.nmocap, 3)),
            ("mocap_quat", (self.nmocap, 4)),
        ):
            got = jnp.shape(getattr(state, name))
            if got != shape:
                raise ValueError(
                    f"state.{name} must have shape {shape} per environment, got {got}; "
                    "was the state made by another model, or is step called without vmap "
                    "on a batched state?"
                )

    def _diverged(self, qpos, qvel, qacc) -> jax.Array:
        """The divergence rule of the module docstring, one environment."""
        finite = (
            jnp.all(jnp.isfinite(qpos)) & jnp.all(jnp.isfinite(qvel)) & jnp.all(jnp.isfinite(qacc))
        )
        bounded = (
            jnp.all(jnp.abs(qpos) <= MJMAXVAL)
            & jnp.all(jnp.abs(qvel) <= MJMAXVAL)
            & jnp.all(jnp.abs(qacc) <= self.qacc_limit)
        )
        return ~(finite & bounded)


class _MjxEngine:
    """``mujoco.mjx`` (JAX implementation); everything traced, vmapped by the caller."""

    def __init__(self, model: Model):
        from mujoco import mjx  # imported here: the C engine needs no MJX

        self._mjx = mjx
        self._model = model
        self._mjx_model = mjx.put_model(model.mj_model, impl="jax")
        self._template = mjx.make_data(self._mjx_model, impl="jax")
        self._membership = jnp.asarray(model._membership, jnp.float32)

    def run(self, state: PhysicsState, substeps: int) -> PhysicsState:
        mjx = self._mjx
        m = self._mjx_model
        if state.params:
            m = m.replace(**{k: v.astype(getattr(m, k).dtype) for k, v in state.params.items()})
        d = self._template.replace(
            qpos=state.qpos,
            qvel=state.qvel,
            act=state.act,
            history=state.history.astype(self._template.history.dtype),
            ctrl=state.ctrl,
            mocap_pos=state.mocap_pos,
            mocap_quat=state.mocap_quat,
            time=state.time,
            qacc_warmstart=state.qacc_warmstart,
        )
        g = self._model.ngroups
        contacts = jnp.zeros((g, g), bool)
        if substeps == 0:
            d = mjx.forward(m, d)
            contacts = self._contacts(d)
        else:

            def body(_, carry):
                d, contacts = carry
                d = mjx.step(m, d)
                return d, contacts | self._contacts(d)

            d, contacts = jax.lax.fori_loop(0, substeps, body, (d, contacts))
        dt = self._model._dtype
        return state.replace(
            qpos=d.qpos.astype(dt),
            qvel=d.qvel.astype(dt),
            act=d.act.astype(dt),
            history=d.history.astype(dt),
            time=d.time.astype(dt),
            qacc_warmstart=d.qacc_warmstart.astype(dt),
            site_xpos=d.site_xpos.astype(dt),
            site_xmat=d.site_xmat.reshape(-1, 3, 3).astype(dt),
            sensordata=d.sensordata.astype(dt),
            contacts=contacts,
            diverged=self._model._diverged(d.qpos, d.qvel, d.qacc),
        )

    def _contacts(self, d) -> jax.Array:
        """``[G, G]`` bool from the penetrating contacts of one forward pass."""
        g = self._model.ngroups
        contact = d._impl.contact
        if g == 0 or contact.dist.shape[0] == 0:
            return jnp.zeros((g, g), bool)
        active = (contact.dist < 0).astype(jnp.float32)[:, None]  # [ncon, 1]
        a = self._membership[contact.geom[:, 0]] * active  # [ncon, G]
        b = self._membership[contact.geom[:, 1]]  # [ncon, G]
        hit = (a.T @ b) > 0
        return hit | hit.T


class _CEngine:
    """MuJoCo C stepped by ``mujoco.batch.Batch`` (C++ threads), behind ``jax.pure_callback``.

    The callback receives the whole batch (``vmap_method="broadcast_all"`` tiles every
    argument to the batch shape; leading batch dims of nested vmaps are flattened), so the
    host work of a call is a fixed number of vectorised numpy operations, whatever the batch
    size, and one ``Batch.step(nstep=substeps)`` runs every env's substeps on ``nthread`` C++
    threads without the GIL. Everything outside that step is serial and limits the scaling
    with the cores (benchmarks/c_engine_split.py measures it), so the call moves few, large
    arrays, and copies them in row blocks on up to ``nthread`` threads (`_by_rows`):

    * In: the state fields are packed on the JAX side into one ``[n, nin]`` row per env
      (``time, qpos, qvel, act, history, qacc_warmstart, ctrl`` then ``mocap_pos,
      mocap_quat``), which are two contiguous column ranges of the ``mjSTATE_INTEGRATION``
      rows of the ``Batch``: two strided numpy writes. The other integration components
      (``qfrc_applied, xfrc_applied, eq_active`` at their defaults) are written once when
      the ``Batch`` is made, since ``mj_step`` never changes them; ``userdata`` and
      ``plugin_state``, which a step may change, are rewritten every call. ``params`` go into
      the per-simulation model fields (``Batch.expand``).
    * Out: ``small [n, nout]`` (``time, qpos, qvel, act, history, qacc_warmstart`` -- the
      leading columns of the rows after the step -- then ``qacc`` and ``sensordata``), the
      site poses and ``contacts``; the JAX side slices ``small`` and computes ``diverged``
      with the same function as the MJX engine.
    * Site poses, two ways with the same result (to float32 rounding): where the JAX arrays
      live on an accelerator (``device_sites``; by default when the device JAX puts new arrays
      on, ``jax.default_device`` or else the default backend, is not a CPU), ``small`` also
      carries the body poses ``xpos [nbody, 3], xmat [nbody, 3, 3]``
      and the device computes the site poses from them as ``mj_kinematics`` does
      (`_site_poses`; a site is fixed in its body). The installation scene has 114 sites on
      20 bodies, so this moves 240 floats per env instead of 1,368 through the host-device
      copies and skips the serial float64 -> float32 conversion of ``site_xmat`` on the host.
      On the CPU backend that gather costs XLA more than the conversion and copy it saves
      (2-core VM, batch 256: 1.06 vs 1.00 ms overhead per call), so there ``site_xpos`` and
      ``site_xmat`` come from MuJoCo as two more outputs.

    Contacts: with contact groups, the substeps run through ``Batch.rollout`` recording
    ``ncon`` and ``qpos`` after each substep (still in C++). The contacts of substep ``k``
    are those of its forward pass, i.e. of ``qpos`` before it (the start state for ``k = 0``,
    the record of substep ``k - 1`` after), and depend on nothing else that changes within
    a call (mocap poses are held; no `PARAM_FIELDS` field enters collision detection). So
    for each (env, substep) with ``ncon > 0`` -- rare in the robot scenes, where contacts are
    collisions -- one ``mj_kinematics`` + ``mj_collision`` on one ``MjData`` (about 7 us,
    against 60 us for ``mj_forward`` on the installation scene) recomputes exactly that
    substep's contacts, bit-identical since ``Batch`` is bit-identical to a loop over one
    ``MjData`` per env, and the geom pairs with ``dist < 0`` give the matrix.
    """

    _IN = ("time", "qpos", "qvel", "act", "history", "qacc_warmstart", "ctrl",
           "mocap_pos", "mocap_quat")
    """Packed input row, in ``mjSTATE_INTEGRATION`` order."""
    _OUT = ("time", "qpos", "qvel", "act", "history", "qacc_warmstart", "qacc", "sensordata")
    """Packed ``small`` output row; the first six are the leading integration components
    (``xpos, xmat`` follow with ``device_sites``)."""

    def __init__(self, model: Model, nthread: int):
        self._model = model
        self._nthread = nthread
        self.device_sites: Optional[bool] = None
        """Site poses from the body poses on the JAX side; None: where JAX places arrays on an
        accelerator (read when a call is traced)."""
        m = copy.copy(model.mj_model)
        # both engines hand a bad state back (the flag marks it) instead of resetting it
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
        self._m = m
        self._base = {name: np.array(getattr(m, name)) for name in PARAM_FIELDS}
        self._collide = mujoco.MjData(m)  # the contact recomputation's data (under the lock)
        self._spec = int(mujoco.mjtState.mjSTATE_INTEGRATION)
        self._row0 = np.empty(mujoco.mj_stateSize(m, self._spec))
        # defaults of the components the state does not carry
        mujoco.mj_getState(m, mujoco.MjData(m), self._row0, self._spec)
        s = mujoco.mjtState

        def offset(bit):  # components are stored in the order of their bits
            return mujoco.mj_stateSize(m, self._spec & (int(bit) - 1))

        # [0, ctrl) = time .. qacc_warmstart, [ctrl, in_a) = ctrl, [mocap, mocap_end) = mocap
        self._ctrl_at = offset(s.mjSTATE_CTRL)
        self._in_a = self._ctrl_at + m.nu
        self._mocap = (offset(s.mjSTATE_MOCAP_POS), offset(s.mjSTATE_MOCAP_QUAT) + 4 * m.nmocap)
        mutable = offset(s.mjSTATE_USERDATA)
        self._mutable = (mutable, mutable + m.nuserdata + mujoco.mj_stateSize(m, s.mjSTATE_PLUGIN))
        self._batch = None  # mujoco.batch.Batch, grown to the largest batch seen
        self._expanded: set = set()  # PARAM_FIELDS some rows of the Batch override
        self._lock = threading.Lock()
        self._copiers: Optional[ThreadPoolExecutor] = None  # `_by_rows`' threads, made on first use
        self._member = model._membership
        self._shapes = {
            "time": (), "qpos": (m.nq,), "qvel": (m.nv,), "act": (m.na,),
            "history": (model.nhistory,), "qacc_warmstart": (m.nv,), "ctrl": (m.nu,),
            "mocap_pos": (m.nmocap, 3), "mocap_quat": (m.nmocap, 4),
            "qacc": (m.nv,), "sensordata": (m.nsensordata,),
            "xpos": (m.nbody, 3), "xmat": (m.nbody, 3, 3),
        }
        # sites in their bodies' frames: site_xmat = xmat[body] @ rot, site_xpos = xpos[body]
        # + xmat[body] @ pos (MuJoCo's mj_kinematics)
        self._site_body = np.asarray(m.site_bodyid, np.int32)
        self._site_pos = np.array(m.site_pos)
        self._site_rot = np.zeros((m.nsite, 9))
        for i in range(m.nsite):
            mujoco.mju_quat2Mat(self._site_rot[i], m.site_quat[i])
        self._site_rot = self._site_rot.reshape(m.nsite, 3, 3)
        self._slices_in, at = {}, 0
        for f in self._IN:
            self._slices_in[f] = (at, at + math.prod(self._shapes[f]))
            at = self._slices_in[f][1]
        self._nin = at
        if self._nin != self._in_a + self._mocap[1] - self._mocap[0]:
            raise AssertionError("C engine: unexpected mjSTATE_INTEGRATION layout")

    def sites_on_device(self) -> bool:
        """Whether a call traced now takes the site poses from the body poses on the JAX side:
        `device_sites`, or where it is None, whether JAX places new arrays (``jax.default_device``
        or else the default backend) off the CPU."""
        if self.device_sites is not None:
            return bool(self.device_sites)
        device = getattr(jax.config, "jax_default_device", None)  # a Device, a name, None
        platform = getattr(device, "platform", device) or jax.default_backend()
        return str(platform).lower() != "cpu"

    def _layout(self, device_sites: bool) -> dict:
        """``{field: (start, stop)}``: the columns of the packed ``small`` output row."""
        slices, at = {}, 0
        for f in self._OUT + (("xpos", "xmat") if device_sites else ()):
            size = math.prod(self._shapes[f])
            slices[f] = (at, at + size)
            at += size
        return slices

    def run(self, state: PhysicsState, substeps: int) -> PhysicsState:
        model, dt, g = self._model, self._model._dtype, self._model.ngroups
        packed = jnp.concatenate([jnp.ravel(getattr(state, f)).astype(dt) for f in self._IN])
        names = tuple(sorted(state.params))
        device_sites, nsite = self.sites_on_device(), model.nsite
        layout = self._layout(device_sites)
        outs = (jax.ShapeDtypeStruct((max(hi for _, hi in layout.values()),), dt),)
        if not device_sites:
            outs += (jax.ShapeDtypeStruct((nsite, 3), dt), jax.ShapeDtypeStruct((nsite, 3, 3), dt))
        outs += (jax.ShapeDtypeStruct((g, g), bool),)

        def callback(*arrays):
            return self._host(substeps, names, np.dtype(dt), device_sites, *arrays)

        small, *sites, contacts = jax.pure_callback(
            callback, outs, packed, *[state.params[n] for n in names],
            vmap_method="broadcast_all",
        )
        f = {k: small[lo:hi].reshape(self._shapes[k]) for k, (lo, hi) in layout.items()}
        site_xpos, site_xmat = self._site_poses(f["xpos"], f["xmat"]) if device_sites else sites
        return state.replace(
            time=f["time"], qpos=f["qpos"], qvel=f["qvel"], act=f["act"],
            history=f["history"], qacc_warmstart=f["qacc_warmstart"],
            site_xpos=site_xpos, site_xmat=site_xmat, sensordata=f["sensordata"],
            contacts=contacts, diverged=model._diverged(f["qpos"], f["qvel"], f["qacc"]),
        )

    def _site_poses(self, xpos: jax.Array, xmat: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Site poses from body poses, as ``mj_kinematics``.

        Args:
          xpos: ``[nbody, 3]`` body positions; xmat: ``[nbody, 3, 3]`` body orientations.

        Returns:
          ``site_xpos [nsite, 3]`` and ``site_xmat [nsite, 3, 3]``.
        """
        dt, body = xpos.dtype, self._site_body
        rot = jnp.take(xmat, body, axis=0, mode="clip")  # [nsite, 3, 3]
        pos, srot = jnp.asarray(self._site_pos, dt), jnp.asarray(self._site_rot, dt)
        # unrolled products, not dot (a float32 dot may run at TF32 precision on GPUs) nor
        # a broadcast-and-sum (4-10x slower on XLA:CPU)
        site_xpos = jnp.take(xpos, body, axis=0, mode="clip") + sum(
            rot[:, :, j] * pos[:, None, j] for j in range(3)
        )
        site_xmat = sum(rot[:, :, j : j + 1] * srot[:, j : j + 1, :] for j in range(3))
        return site_xpos, site_xmat

    # --- host side ------------------------------------------------------------------------

    def _get_batch(self, n: int):
        from mujoco import batch as mjbatch

        if self._batch is None or self._batch.nsim < n:
            nsim = max(n, 2 * self._batch.nsim if self._batch is not None else 1)
            self._batch = mjbatch.Batch(self._m, nsim=nsim, nthread=self._nthread)
            self._batch.state[:] = self._row0  # the components no call writes
            self._expanded = set()
            for field in ("qacc", "sensordata", "ncon"):
                self._batch.bind(field)  # outputs are copied only once bound (C++ side)
        return self._batch

    def _host(self, substeps, names, dtype, device_sites, packed, *params_in):
        lead = np.shape(packed)[:-1]
        n = math.prod(lead)
        g = self._member.shape[1]
        # the callback may get jax Arrays (jax 0.10 on CPU does): indexing one is a dispatched
        # JAX op (~50 us), so view them as numpy first
        packed = np.asarray(packed).reshape(n, self._nin)
        a, (m0, m1), (u0, u1) = self._in_a, self._mocap, self._mutable
        bodies = ("qacc", "sensordata") + (("xpos", "xmat") if device_sites else ())
        site_fields = () if device_sites else ("site_xpos", "site_xmat")
        with self._lock:  # one batch at a time: the Batch is shared
            b = self._get_batch(n)
            ids = None if n == b.nsim else np.arange(n, dtype=np.int32)
            rows = b.state

            def write(lo, hi):
                rows[lo:hi, :a] = packed[lo:hi, :a]
                rows[lo:hi, m0:m1] = packed[lo:hi, a:]

            self._by_rows(n, write)
            if u1 > u0:
                rows[:n, u0:u1] = self._row0[u0:u1]
            for name, p in zip(names, params_in):
                b.expand(name)[:n] = np.asarray(p).reshape((n,) + self._base[name].shape)
            for name in self._expanded - set(names):  # fields a previous call overrode:
                b.expand(name)[:] = self._base[name]  # every row, once
            self._expanded = set(names)  # the fields whose rows may differ from the model
            for field in bodies + site_fields:  # bound before the call fills them
                b.bind(field)
            qrec = None  # [n, substeps, nq]: qpos after each substep
            if substeps == 0:
                b.forward(ids)
                ncon = b.bind("ncon")[:n, None]  # [n, 1]
            elif g:
                rec = b.rollout(substeps, record=("ncon", "qpos"), ids=ids)
                ncon, qrec = rec["ncon"], rec["qpos"]
            else:
                b.step(ids, nstep=substeps)
            # float64 -> dtype into preallocated outputs, row blocks on the copy threads
            parts = [rows[:n, : self._ctrl_at]] + [b.bind(f)[:n].reshape(n, -1) for f in bodies]
            cols = np.cumsum([0] + [x.shape[1] for x in parts])
            small = np.empty((n, cols[-1]), dtype)
            site_src = [b.bind(f)[:n].reshape(n, -1) for f in site_fields]
            site_out = [np.empty(x.shape, dtype) for x in site_src]

            def convert(lo, hi):
                for x, c0, c1 in zip(parts, cols[:-1], cols[1:]):
                    small[lo:hi, c0:c1] = x[lo:hi]
                for x, out in zip(site_src, site_out):
                    out[lo:hi] = x[lo:hi]

            self._by_rows(n, convert)
            sites = [out.reshape(lead + shape)
                     for out, shape in zip(site_out, ((-1, 3), (-1, 3, 3)))]
            contacts = np.zeros((n, g, g), bool)
            if g:
                hits = np.argwhere(ncon > 0)  # (env, substep), by env
                if len(hits):
                    self._contacts(hits, packed, qrec, contacts)
        return (
            small.reshape(lead + small.shape[1:]),
            *sites,
            contacts.reshape(lead + (g, g)),
        )

    _ROWS_PER_COPY = 512
    """Rows below which one thread copies a block (a hand-off to a thread costs ~20 us)."""

    def _by_rows(self, n: int, fn) -> None:
        """Run ``fn(lo, hi)`` over blocks of the rows ``[0, n)``, on up to ``nthread`` threads
        (the caller's and the copy pool's; numpy releases the GIL for copies and casts).

        This is the serial part of a call: with the pool's threads idle, the float32 <->
        float64 copies of the state, outputs and site poses would otherwise run on one thread
        while the step itself runs on all (benchmarks/c_engine_split.py). The copies are
        exact, so the blocks change no value. Diverged rows overflow float32 quietly.
        """
        k = min(self._nthread, n // self._ROWS_PER_COPY)

        def run(lo, hi):
            with np.errstate(over="ignore", invalid="ignore"):  # diverged envs: inf/NaN
                fn(lo, hi)

        if k <= 1:
            run(0, n)
            return
        if self._copiers is None:
            self._copiers = ThreadPoolExecutor(self._nthread - 1, thread_name_prefix="c-engine-copy")
        bounds = [n * i // k for i in range(k + 1)]
        futures = [self._copiers.submit(run, lo, hi) for lo, hi in zip(bounds[1:-1], bounds[2:])]
        run(bounds[0], bounds[1])
        for f in futures:
            f.result()

    def _contacts(self, hits, packed, qrec, contacts) -> None:
        """Write the contact matrices of the (env, substep) pairs ``hits`` into ``contacts``.

        Args:
          hits: ``[h, 2]`` (env, substep) with contacts, sorted by env.
          packed: ``[n, nin]`` the call's input rows (start ``qpos`` and the mocap poses).
          qrec: ``[n, substeps, nq]`` ``qpos`` after each substep (None for a forward call).
          contacts: ``[n, G, G]`` bool, all False, written in place.
        """
        m, d, member = self._m, self._collide, self._member
        (q0, q1), (p0, p1), (r0, r1) = (
            self._slices_in[f] for f in ("qpos", "mocap_pos", "mocap_quat")
        )
        envs, pairs, env = [], [], -1
        for e, k in hits:
            if e != env:
                env = e
                d.mocap_pos[:] = packed[e, p0:p1].reshape(m.nmocap, 3)
                d.mocap_quat[:] = packed[e, r0:r1].reshape(m.nmocap, 4)
            d.qpos[:] = packed[e, q0:q1] if k == 0 else qrec[e, k - 1]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            con = d.contact
            geom = con.geom[con.dist < 0]
            pairs.append(geom)
            envs.append(np.full(len(geom), e))
        geom, env = np.concatenate(pairs), np.concatenate(envs)
        hit = member[geom[:, 0], :, None] & member[geom[:, 1], None, :]  # [p, G, G]
        np.logical_or.at(contacts, env, hit)
        contacts |= contacts.transpose(0, 2, 1)
