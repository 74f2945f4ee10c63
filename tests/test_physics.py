"""Tests of `mjxassembly.physics`: the MJX and MuJoCo C engines agree, and the interface holds.

MJX compiles slowly on a CPU (about 10-25 s per function on 2 cores), so each engine's
functions are compiled once in module-scoped fixtures and reused by every test.

Tolerances (engine agreement after ``SUBSTEPS = 5`` steps of ``dt = 2 ms``): MJX runs in
float32, the C engine in float64. Kinematic quantities (qpos, site poses) are rounded at
float32 precision, ``eps = 1.2e-7`` relative, so 1e-5 absolute on O(1) values leaves margin for
five integration steps. The constraint solver (contacts, joint limits) reaches a relative
residual of about 1e-4 of ``max |qacc|`` in float32 (MuJoCo's tolerance 1e-8 is below float32
resolution); with ``max |qacc|`` of a few hundred rad/s^2 in contact states of this scene the
velocity error is ``SUBSTEPS * dt * 1e-4 * 300 = 5 * 0.002 * 0.03 = 3e-4`` rad/s, hence 1e-3
rad/s on qvel. The force sensor reads the same solver forces: its error is 1e-4 of the largest
force in the batch (about 250 N here, so 2.5e-2 N) plus 1e-3 N, whatever the element's own size.
"""

import warnings

import mujoco
import numpy as np
import jax
import jax.numpy as jnp
import pytest

from mjxassembly import physics

# A 2-link arm (hinges about y) with a hand sphere, a mocap obstacle ball and a floor.
# Link 1 spans x in [0, 0.3] from the shoulder at (0, 0, 0.6), link 2 [0.3, 0.55],
# the hand sphere (r = 0.05) is centred at x = 0.55: with q = 0 the hand centre is
# at (0.55, 0, 0.6).
TEST_XML = """
<mujoco model="physics_test">
  <compiler angle="radian"/>
  <option timestep="0.002" integrator="implicitfast" iterations="20" ls_iterations="10"/>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1"/>
    <body name="base" pos="0 0 0.6">
      <joint name="j1" type="hinge" axis="0 1 0" range="-1.5 1.5" damping="0.5"/>
      <geom name="arm_link1" type="capsule" fromto="0 0 0 0.3 0 0" size="0.04" mass="1"/>
      <body name="link2" pos="0.3 0 0">
        <joint name="j2" type="hinge" axis="0 1 0" range="-2 2" damping="0.2" stiffness="2"/>
        <geom name="arm_link2" type="capsule" fromto="0 0 0 0.25 0 0" size="0.03" mass="0.5"/>
        <body name="hand" pos="0.25 0 0">
          <site name="ft" pos="0 0 0"/>
          <geom name="arm_hand" type="sphere" size="0.05" mass="0.2"/>
          <site name="tip" pos="0.05 0 0" zaxis="1 0 0"/>
        </body>
      </body>
    </body>
    <body name="obstacle" mocap="true" pos="0.45 0 0.35">
      <geom name="obst_ball" type="sphere" size="0.1"/>
    </body>
  </worldbody>
  <actuator>
    <position name="j1" joint="j1" kp="30" kv="2" forcerange="-20 20"/>
    <position name="j2" joint="j2" kp="10" kv="1" forcerange="-10 10"/>
  </actuator>
  <sensor>
    <force name="ft_force" site="ft"/>
    <jointpos name="j1_pos" joint="j1"/>
    <framepos name="tip_pos" objtype="site" objname="tip"/>
  </sensor>
</mujoco>
"""
GROUPS = {"arm": ["arm_"], "obst": ["obst_"], "floor": ["floor"]}
SUBSTEPS = 5
N_RANDOM = 24  # random states; plus the same states with params overrides, plus 3 bad ones
TOL = {  # (fraction of the batch's largest |value|, absolute), see the module docstring
    "qpos": (0.0, 1e-5),
    "site_xpos": (0.0, 1e-5),
    "site_xmat": (0.0, 1e-5),
    "qvel": (0.0, 1e-3),
    "sensordata": (1e-4, 1e-3),
}


def _random_states(mj_model, n, seed):
    """Random qpos within the joint ranges, small qvel, servo targets near qpos.

    The targets stay within 0.05 rad of qpos so the servos do not saturate their
    forcerange: with a clamped actuator force MuJoCo C's implicitfast drops the
    actuator's velocity derivative and MJX does not, which is a real engine difference
    (see `physics` module docstring), not float32 noise.
    """
    rng = np.random.default_rng(seed)
    lo, hi = mj_model.jnt_range.T
    qpos = rng.uniform(lo, hi, (n, mj_model.nq))
    qvel = rng.normal(0.0, 0.5, (n, mj_model.nv))
    ctrl = qpos + rng.normal(0.0, 0.05, (n, mj_model.nu))
    return qpos, qvel, ctrl


def _batch():
    """qpos, qvel, ctrl, params for 2 * N_RANDOM + 3 envs; index sets of each kind."""
    m = mujoco.MjModel.from_xml_string(TEST_XML)
    qpos, qvel, ctrl = _random_states(m, N_RANDOM, seed=0)
    bad_qpos = np.zeros((3, m.nq))
    bad_qvel = np.array(
        [[np.nan, 0.0], [0.0, 1e11], [1e5, 0.0]]  # NaN; |qvel| > mjMAXVAL; runaway qacc
    )
    qpos = np.concatenate([qpos, qpos, bad_qpos])
    qvel = np.concatenate([qvel, qvel, bad_qvel])
    ctrl = np.concatenate([ctrl, ctrl, np.zeros((3, m.nu))])
    n = len(qpos)
    params = {
        "dof_damping": np.tile(m.dof_damping, (n, 1)),
        "body_mass": np.tile(m.body_mass, (n, 1)),
        "geom_friction": np.tile(m.geom_friction, (n, 1, 1)),
    }
    over = slice(N_RANDOM, 2 * N_RANDOM)
    params["dof_damping"][over] *= 10.0
    params["body_mass"][over, 2] *= 2.0  # link2
    params["geom_friction"][over, :, 0] = 0.2
    return qpos, qvel, ctrl, params


def _rollout_fn(model):
    """jit(vmap(reset then step)): one compile per engine for all agreement tests."""

    def one(qpos, qvel, ctrl, params):
        s0 = model.reset(qpos, qvel, ctrl=ctrl, params=params)
        return s0, model.step(s0, ctrl, SUBSTEPS)

    return jax.jit(jax.vmap(one))


@pytest.fixture(scope="module")
def models():
    return {
        engine: physics.make_model(TEST_XML, engine=engine, contact_groups=GROUPS)
        for engine in ("c", "mjx")
    }


@pytest.fixture(scope="module")
def rollouts(models):
    batch = _batch()
    return {engine: _rollout_fn(model)(*batch) for engine, model in models.items()}


def _np(tree):
    return jax.tree.map(np.asarray, tree)


def _good():
    return np.arange(2 * N_RANDOM)


# --- engine agreement ---------------------------------------------------------------------


@pytest.mark.parametrize("field", sorted(TOL))
@pytest.mark.parametrize("which", [0, 1], ids=["reset", "step"])
def test_engines_agree(rollouts, field, which):
    c = np.asarray(getattr(rollouts["c"][which], field))[_good()]
    x = np.asarray(getattr(rollouts["mjx"][which], field))[_good()]
    of_max, atol = TOL[field]
    np.testing.assert_allclose(x, c, rtol=0.0, atol=of_max * np.abs(c).max() + atol)


def test_states_cover_contacts_and_free_motion(rollouts):
    """The random states exercise both regimes, else agreement would prove little."""
    hit = np.asarray(rollouts["c"][1].contacts)[_good(), 0, 1]
    assert 3 <= hit.sum() <= len(hit) - 3


def test_contact_flags_agree(rollouts):
    for which in (0, 1):
        c = np.asarray(rollouts["c"][which].contacts)[_good()]
        x = np.asarray(rollouts["mjx"][which].contacts)[_good()]
        np.testing.assert_array_equal(x, c)
        np.testing.assert_array_equal(c, np.swapaxes(c, 1, 2))


def test_c_engine_matches_plain_mujoco_loop(models, rollouts):
    """The C engine is MuJoCo: same numbers as mj_step on a per-env model copy."""
    # the engine saw the inputs rounded to float32
    qpos, qvel, ctrl, params = jax.tree.map(
        lambda a: np.asarray(a, np.float32).astype(np.float64), _batch()
    )
    s1 = _np(rollouts["c"][1])
    for b in (0, 5, N_RANDOM + 3):  # two base envs and one with overrides
        m = mujoco.MjModel.from_xml_string(TEST_XML)
        for name, value in params.items():
            getattr(m, name)[...] = value[b]
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos[b], qvel[b], ctrl[b]
        d.mocap_pos[:] = np.float32(d.mocap_pos)  # the default mocap pose, as the state holds it
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, SUBSTEPS)
        # only the float32 rounding of the state handed back differs
        np.testing.assert_allclose(s1.qpos[b], d.qpos, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(s1.qvel[b], d.qvel, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(s1.sensordata[b], d.sensordata, rtol=1e-6, atol=1e-5)
        np.testing.assert_allclose(s1.time[b], SUBSTEPS * 0.002, rtol=1e-6)
        # site poses (MuJoCo's on the CPU backend; from the body poses on the JAX side on an
        # accelerator, see the next test): those of the last substep's forward pass, to float32
        # rounding (|x| <= ~1 m, so 1e-6)
        np.testing.assert_allclose(s1.site_xpos[b], d.site_xpos, rtol=0, atol=1e-6)
        np.testing.assert_allclose(s1.site_xmat[b].reshape(-1, 9), d.site_xmat, rtol=0, atol=1e-6)


def test_params_change_dynamics_identically(rollouts):
    """Overrides act (the overridden half differs) and act the same on both engines."""
    base, over = np.arange(N_RANDOM), np.arange(N_RANDOM, 2 * N_RANDOM)
    for engine in ("c", "mjx"):
        s1 = _np(rollouts[engine][1])
        # 10x joint damping on |qvel| ~ 0.5 rad/s changes qvel by far more than 1e-3 rad/s
        assert np.abs(s1.qvel[over] - s1.qvel[base]).max() > 1e-2
    # the engines agree on the *effect* of the overrides (test_engines_agree covers both
    # halves); here the effect itself, per env, within the qvel tolerance
    effect_c = _np(rollouts["c"][1]).qvel[over] - _np(rollouts["c"][1]).qvel[base]
    effect_x = _np(rollouts["mjx"][1]).qvel[over] - _np(rollouts["mjx"][1]).qvel[base]
    np.testing.assert_allclose(effect_x, effect_c, atol=2 * TOL["qvel"][1])


# --- divergence ---------------------------------------------------------------------------


@pytest.mark.parametrize("engine", ["c", "mjx"])
def test_diverged_flags_bad_envs_only(rollouts, engine):
    s1 = _np(rollouts[engine][1])
    n = 2 * N_RANDOM
    # env n: NaN qvel; n+1: |qvel| = 1e11 > mjMAXVAL; n+2: qvel 1e5 rad/s through the
    # 0.5 N m s/rad damper of j1 accelerates at |qacc| ~ 1e6 (C: 2.4e6) > qacc_limit 1e6
    np.testing.assert_array_equal(s1.diverged[n:], [True, True, True])
    assert not s1.diverged[:n].any()
    assert np.isfinite(s1.qpos[:n]).all() and np.isfinite(s1.qvel[:n]).all()


def test_diverged_env_does_not_touch_others(models, rollouts):
    """The C engine reuses one MjData per thread: a NaN env must not leak into the next."""
    qpos, qvel, ctrl, params = _batch()
    order = np.r_[2 * N_RANDOM, 0, 2 * N_RANDOM + 1, 1]  # bad, good, bad, good
    fn = jax.jit(
        jax.vmap(
            lambda q, v, u, p: models["c"].step(
                models["c"].reset(q, v, ctrl=u, params=p), u, SUBSTEPS
            )
        )
    )
    s = _np(fn(qpos[order], qvel[order], ctrl[order], jax.tree.map(lambda a: a[order], params)))
    ref = _np(rollouts["c"][1])
    np.testing.assert_array_equal(s.diverged, [True, False, True, False])
    np.testing.assert_array_equal(s.qpos[[1, 3]], ref.qpos[[0, 1]])
    np.testing.assert_array_equal(s.qvel[[1, 3]], ref.qvel[[0, 1]])


# --- the C engine under JAX transformations -----------------------------------------------


def test_c_engine_scan_equals_python_loop_and_is_restorable(models):
    model = models["c"]
    m = model.mj_model
    qpos, qvel, ctrl = _random_states(m, 6, seed=1)
    state0 = jax.vmap(model.reset)(qpos, qvel)
    targets = jnp.asarray(ctrl)[None] + 0.02 * jnp.arange(8.0)[:, None, None]  # [T, B, nu]
    step = jax.vmap(lambda s, u: model.step(s, u, 3))

    @jax.jit
    def scanned(state, targets):
        return jax.lax.scan(lambda s, u: (step(s, u), s.qpos), state, targets)

    final, _ = scanned(state0, targets)
    loop = state0
    for t in range(len(targets)):
        loop = step(loop, targets[t])
    for field in ("qpos", "qvel", "time", "qacc_warmstart", "sensordata", "site_xpos"):
        np.testing.assert_array_equal(getattr(final, field), getattr(loop, field))
    # restoring a mid-run state continues exactly: 4 + 4 steps == 8 steps
    mid, _ = scanned(state0, targets[:4])
    resumed, _ = scanned(mid, targets[4:])
    np.testing.assert_array_equal(resumed.qpos, final.qpos)
    np.testing.assert_array_equal(resumed.qvel, final.qvel)


def test_c_engine_unbatched_and_nested_vmap_agree(models):
    model = models["c"]
    qpos, qvel, ctrl = _random_states(model.mj_model, 6, seed=2)

    def run(q, v, u):
        return model.step(model.reset(q, v), u, 4)

    flat = jax.jit(jax.vmap(run))(qpos, qvel, ctrl)
    nested = jax.jit(jax.vmap(jax.vmap(run)))(
        qpos.reshape(2, 3, -1), qvel.reshape(2, 3, -1), ctrl.reshape(2, 3, -1)
    )
    single = jax.jit(run)(qpos[4], qvel[4], ctrl[4])
    assert nested.qpos.shape == (2, 3, model.nq)
    assert nested.contacts.shape == (2, 3, 3, 3)
    np.testing.assert_array_equal(nested.qpos.reshape(6, -1), flat.qpos)
    np.testing.assert_array_equal(nested.sensordata.reshape(6, -1), flat.sensordata)
    np.testing.assert_array_equal(single.qpos, flat.qpos[4])
    assert single.diverged.shape == ()


def test_c_engine_site_poses_from_body_poses_match_mujoco():
    """``device_sites`` (accelerator default: site poses computed from the body poses in JAX)
    gives MuJoCo's site poses, as the CPU default (MuJoCo's ``site_xpos``/``site_xmat``)."""
    m = mujoco.MjModel.from_xml_string(TEST_XML)
    qpos, qvel, ctrl = _random_states(m, 4, seed=4)
    out = {}
    for device_sites in (False, True):
        model = physics.make_model(TEST_XML, engine="c", contact_groups=GROUPS, nthread=1)
        model._impl.device_sites = device_sites
        run = jax.jit(jax.vmap(lambda q, v, u: model.step(model.reset(q, v), u, 3)))
        out[device_sites] = _np(run(qpos, qvel, ctrl))
    host, dev = out[False], out[True]
    np.testing.assert_array_equal(dev.qpos, host.qpos)  # the same simulation
    np.testing.assert_array_equal(dev.sensordata, host.sensordata)
    # site "tip" sits 5 cm out along x of link2 with its z axis along that x: a rotated,
    # offset site, so a wrong composition of body and site frames is visible
    d = mujoco.MjData(m)
    for b in range(len(qpos)):
        d.qpos[:], d.qvel[:], d.ctrl[:] = (np.float32(x[b]) for x in (qpos, qvel, ctrl))
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, 3)  # site poses of the last substep's forward pass
        for s in (dev, host):
            np.testing.assert_allclose(s.site_xpos[b], d.site_xpos, rtol=0, atol=1e-6)
            np.testing.assert_allclose(s.site_xmat[b].reshape(-1, 9), d.site_xmat, rtol=0, atol=1e-6)


def test_c_engine_thread_count_does_not_change_results():
    qpos, qvel, ctrl = _random_states(mujoco.MjModel.from_xml_string(TEST_XML), 9, seed=3)
    out = []
    for nthread in (1, 3):
        model = physics.make_model(TEST_XML, engine="c", contact_groups=GROUPS, nthread=nthread)
        run = jax.vmap(lambda q, v, u: model.step(model.reset(q, v), u, 4))
        out.append(_np(run(qpos, qvel, ctrl)))
    np.testing.assert_array_equal(out[0].qpos, out[1].qpos)
    np.testing.assert_array_equal(out[0].contacts, out[1].contacts)


def test_c_engine_copy_threads_change_no_value():
    """The host copies split over row blocks (``_by_rows``) give the one-thread copies' values,
    for both site-pose paths, uneven blocks and a diverged row (float32 overflow, quietly)."""
    qpos, qvel, ctrl = _random_states(mujoco.MjModel.from_xml_string(TEST_XML), 301, seed=5)
    qvel[7] = 1e30  # a runaway env: its float64 state may overflow float32 on the way out
    out = {}
    for device_sites in (False, True):
        for rows in (100, 10**9):  # 3 blocks of 100-101 rows; one thread
            model = physics.make_model(TEST_XML, engine="c", contact_groups=GROUPS, nthread=3)
            model._impl.device_sites, model._impl._ROWS_PER_COPY = device_sites, rows
            run = jax.vmap(lambda q, v, u: model.step(model.reset(q, v), u, 2))
            with warnings.catch_warnings():
                warnings.simplefilter("error", RuntimeWarning)  # no overflow warning escapes
                out[device_sites, rows] = _np(run(qpos, qvel, ctrl))
            assert (model._impl._copiers is not None) == (rows == 100)
        for a, b in zip(jax.tree.leaves(out[device_sites, 100]),
                        jax.tree.leaves(out[device_sites, 10**9])):
            np.testing.assert_array_equal(a, b)
    assert bool(out[False, 100].diverged[7]) and int(out[False, 100].diverged.sum()) == 1


def test_c_engine_restores_overridden_fields_between_calls(models):
    """A call without params after one with params runs the compiled model again."""
    model = models["c"]
    qpos, qvel, ctrl = _random_states(model.mj_model, 4, seed=4)
    plain = jax.vmap(lambda q, v, u: model.step(model.reset(q, v), u, 4))
    heavy = {"body_mass": np.tile(model.mj_model.body_mass * 3.0, (4, 1))}
    before = _np(plain(qpos, qvel, ctrl))
    jax.vmap(lambda q, v, u, p: model.step(model.reset(q, v, params=p), u, 4))(
        qpos, qvel, ctrl, heavy
    )
    after = _np(plain(qpos, qvel, ctrl))
    np.testing.assert_array_equal(before.qpos, after.qpos)
    np.testing.assert_array_equal(before.qvel, after.qvel)
    # a smaller params-free call in between must not leave the rows past it overridden
    jax.vmap(lambda q, v, u, p: model.step(model.reset(q, v, params=p), u, 4))(
        qpos, qvel, ctrl, heavy
    )
    plain(qpos[:2], qvel[:2], ctrl[:2])
    again = _np(plain(qpos, qvel, ctrl))
    np.testing.assert_array_equal(before.qpos, again.qpos)
    np.testing.assert_array_equal(before.qvel, again.qvel)


# --- contacts and mocap, hand-built -------------------------------------------------------


def test_c_engine_contacts_cover_every_substep(models):
    """A contact seen by one substep's forward pass only, at any substep, is reported.

    The straight arm (q2 = 0) swings at 40 rad/s about the shoulder (0, 0, 0.6), so the
    hand centre runs on a circle of radius 0.55 and turns ~0.08 rad per 2 ms substep. The
    obstacle ball (r 0.1) sits 0.699 m from the shoulder at angle 0.2 rad below the
    horizontal: at closest approach the centres are 0.699 - 0.55 = 0.149 m apart, less
    than 0.05 + 0.1 = 0.15 (1 mm penetration), and they penetrate only while the hand angle
    is within arccos((0.55^2 + 0.699^2 - 0.15^2) / (2 * 0.55 * 0.699)) = 0.028 rad of 0.2,
    a window narrower than one substep's turn. So depending on the start angle exactly one
    substep touches (which one, the plain MuJoCo loop below says) or none does (the
    swing steps over the window); only a union over every substep's own contacts is right.
    """
    model = models["c"]
    m = mujoco.MjModel.from_xml_string(TEST_XML)
    arm, obst = model.group_id("arm"), model.group_id("obst")
    centre = np.float32([0.699 * np.cos(0.2), 0.0, 0.6 - 0.699 * np.sin(0.2)])
    q0 = np.array([0.18, 0.12, 0.04, -0.04, -0.12, -0.08])
    qpos = np.stack([q0, np.zeros_like(q0)], 1)
    qvel = np.stack([np.full_like(q0, 40.0), np.zeros_like(q0)], 1)
    touching = []  # the substeps whose forward pass penetrates, per env (plain MuJoCo)
    d = mujoco.MjData(m)
    for b in range(len(q0)):
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:], d.ctrl[:] = np.float32(qpos[b]), np.float32(qvel[b]), np.float32(qpos[b])
        d.mocap_pos[0] = centre
        mujoco.mj_forward(m, d)
        touching.append([])
        for k in range(10):
            mujoco.mj_step(m, d)  # d.contact: this substep's forward pass
            if (d.contact.dist < 0).any():
                touching[-1].append(k)
    assert touching == [[0], [1], [2], [3], [4], []], touching

    def run(q, v):
        s = model.replace_mocap(model.reset(q, v, ctrl=q), centre[None], np.float32([[1, 0, 0, 0]]))
        return model.step(s, q, 10)

    got = np.asarray(jax.jit(jax.vmap(run))(qpos, qvel).contacts)
    expected = np.zeros_like(got)
    expected[:5, arm, obst] = expected[:5, obst, arm] = True
    np.testing.assert_array_equal(got, expected)


def test_contact_matrix_and_replace_mocap(models):
    """With q = 0 the hand sphere (r 0.05) is centred at (0.55, 0, 0.6).

    Obstacle ball (r 0.1) centred at z = 0.6 + 0.05 + 0.1 - 0.01 = 0.74 penetrates the hand
    by 1 cm -> arm/obst contact; at z = 0.76 there is a 1 cm gap -> none. The floor (z = 0)
    is 0.55 m below the lowest arm point, so no arm/floor contact either way.
    """
    model = models["c"]
    arm, obst, floor = (model.group_id(g) for g in ("arm", "obst", "floor"))
    state = model.reset(np.zeros(2))
    quat = np.array([[1.0, 0.0, 0.0, 0.0]])
    touching = model.step(model.replace_mocap(state, np.array([[0.55, 0.0, 0.74]]), quat), np.zeros(2), 1)
    apart = model.step(model.replace_mocap(state, np.array([[0.55, 0.0, 0.76]])), np.zeros(2), 1)
    expected = np.zeros((3, 3), bool)
    expected[arm, obst] = expected[obst, arm] = True
    np.testing.assert_array_equal(touching.contacts, expected)
    np.testing.assert_array_equal(apart.contacts, np.zeros((3, 3), bool))
    assert not touching.contacts[arm, floor]
    np.testing.assert_allclose(apart.mocap_pos, [[0.55, 0.0, 0.76]], atol=1e-7)


def test_site_and_sensor_lookup(models, rollouts):
    model = models["c"]
    s0 = _np(rollouts["c"][0])
    tip = model.site_id("tip")
    # the framepos sensor of site "tip" reads the tip site position
    np.testing.assert_allclose(
        s0.sensordata[:, model.sensor_slice("tip_pos")], s0.site_xpos[:, tip], atol=1e-6
    )
    # jointpos sensor of j1 reads qpos[j1]
    np.testing.assert_allclose(
        s0.sensordata[:, model.sensor_slice("j1_pos")][:, 0],
        s0.qpos[:, model.joint_qpos_adr("j1")],
        atol=1e-7,
    )
    assert model.group_names == ("arm", "obst", "floor")
    assert (model.nq, model.nv, model.nu, model.nsite, model.nmocap) == (2, 2, 2, 2, 1)


# --- errors -------------------------------------------------------------------------------


def test_default_engine_follows_the_backend():
    expected = "mjx" if jax.default_backend() == "gpu" else "c"
    assert physics.default_engine() == expected
    assert physics.make_model(TEST_XML).engine == expected


def test_clear_errors(models, tmp_path):
    model = models["c"]
    with pytest.raises(ValueError, match="unknown physics engine"):
        physics.make_model(TEST_XML, engine="bullet")
    with pytest.raises(ValueError, match="matches no geom"):
        physics.make_model(TEST_XML, engine="c", contact_groups={"robot": ["ur1_"]})
    with pytest.raises(ValueError, match="geom id 99"):
        physics.make_model(TEST_XML, engine="c", contact_groups={"robot": [99]})
    with pytest.raises(ValueError, match="sequence of geom-name prefixes"):
        physics.make_model(TEST_XML, engine="c", contact_groups={"robot": "arm_"})
    with pytest.raises(ValueError, match="does not exist"):
        physics.make_model(str(tmp_path / "missing.xml"))
    with pytest.raises(ValueError, match=r"qpos must have shape \(2,\)"):
        model.reset(np.zeros(3))
    with pytest.raises(ValueError, match="cannot be overridden"):
        model.reset(np.zeros(2), params={"opt_timestep": np.zeros(())})
    with pytest.raises(ValueError, match=r"params\['dof_damping'\] must have shape \(2,\)"):
        model.reset(np.zeros(2), params={"dof_damping": np.zeros(3)})
    state = model.reset(np.zeros(2))
    with pytest.raises(ValueError, match="substeps must be a static int >= 1"):
        model.step(state, np.zeros(2), 0)
    with pytest.raises(ValueError, match=r"ctrl must have shape \(2,\)"):
        model.step(state, np.zeros(5), 1)
    batched = jax.vmap(model.reset)(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="without vmap"):
        model.step(batched, np.zeros(2), 1)
    with pytest.raises(ValueError, match="no site called"):
        model.site_id("nope")
    with pytest.raises(ValueError, match="unknown contact group"):
        model.group_id("nope")


# --- the real installation scene ----------------------------------------------------------


def test_engines_agree_on_installation_scene():
    """Two envs near the home pose of both UR5e, 3 substeps, both engines (same tolerances).

    Servo targets within 0.005 rad of qpos keep the UR position servos (kp 2000 / 500
    N m/rad) at most 2000 * 0.005 = 10 N m from their 150 / 28 N m force limits' reach
    (the precondition is checked below with MuJoCo C), so both engines integrate the same
    unclamped servo damping.
    """
    from mjxassembly import scene

    mj_model = scene.load_installation()
    rng = np.random.default_rng(5)
    home = np.tile(np.asarray(scene.HOME_Q), 2)
    qpos = home + rng.uniform(-0.2, 0.2, (2, mj_model.nq))
    qvel = rng.normal(0.0, 0.2, (2, mj_model.nv))
    ctrl = qpos + rng.uniform(-0.005, 0.005, (2, mj_model.nu))
    d = mujoco.MjData(mj_model)
    for b in range(2):
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos[b], qvel[b], ctrl[b]
        mujoco.mj_forward(mj_model, d)
        assert (np.abs(d.actuator_force) < 0.9 * mj_model.actuator_forcerange[:, 1]).all()
    out = {}
    for engine in ("c", "mjx"):
        model = physics.make_model(mj_model, engine=engine, contact_groups=scene.CONTACT_GROUPS)
        run = jax.jit(jax.vmap(lambda q, v, u: model.step(model.reset(q, v, ctrl=u), u, 3)))
        out[engine] = _np(run(qpos, qvel, ctrl))
    for field in ("qpos", "qvel", "site_xpos", "site_xmat"):
        of_max, atol = TOL[field]
        c = getattr(out["c"], field)
        np.testing.assert_allclose(
            getattr(out["mjx"], field), c, rtol=0.0, atol=of_max * np.abs(c).max() + atol
        )
    np.testing.assert_array_equal(out["mjx"].contacts, out["c"].contacts)
    assert not out["c"].diverged.any() and not out["mjx"].diverged.any()
