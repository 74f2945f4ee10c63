"""Kinematics against MuJoCo C (float64) on the real robots and a hand-written test chain.

The JAX side runs in float32 (the package default); MuJoCo's ``site_xpos`` / ``site_xmat`` and
``mj_jacSite`` are the float64 reference, and the contract tolerance is 1e-5.
"""

import functools
import warnings

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mjxassembly import SCENES_DIR, kinematics as K, scene, spatial

TOL = 1e-5
UR5E_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
UR5E_HOME = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])

# A chain exercising every folding rule: a free body before it (qpos offsets), a base rotated
# 180 deg about z by a non-unit quaternion, a non-unit tilt, a fixed body, a hinge with an
# off-origin anchor, a reference angle and a non-unit axis, two hinges in one body, an
# unlimited hinge, a site with offset and non-unit quaternion, and side branches with joints.
TEST_CHAIN_XML = """
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <body name="floater" pos="0 0 2"><freejoint/><geom size="0.1"/></body>
    <body name="mount" pos="0.4 -0.3 0.2" quat="0 0 0 2">
      <geom size="0.05"/>
      <body name="link1" pos="0 0 0.1" quat="1 0.2 0 0">
        <joint name="j1" axis="0 0 1" range="-3 3"/>
        <geom size="0.04"/>
        <body name="side" pos="0 0.2 0"><joint name="side_hinge"/><geom size="0.02"/></body>
        <body name="fixed" pos="0.1 0.05 0.2" euler="0.3 -0.2 0.5">
          <geom size="0.03"/>
          <body name="link2" pos="0.3 0 0">
            <joint name="j2" axis="0 1 1" pos="0.02 0 -0.01" ref="0.4" range="-2 2"/>
            <joint name="j3" axis="1 0 0" pos="0 0.03 0"/>
            <geom size="0.03"/>
            <body name="link3" pos="0.25 0 0" quat="2 0 1 0">
              <joint name="j4" axis="-1 2 0.5" range="-1 1"/>
              <geom size="0.03"/>
              <site name="tip" pos="0.1 0.02 0.05" quat="1 1 1 1"/>
              <body name="slider" pos="0.1 0 0">
                <joint name="slide" type="slide"/><geom size="0.01"/>
                <site name="slider_site"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="carrier" mocap="true" pos="1 1 0">
      <body name="carried"><joint name="carried_hinge"/><geom size="0.02"/>
        <site name="carried_site"/></body>
    </body>
  </worldbody>
</mujoco>
"""


def _ur5e_placed(pos, quat):
    """scenes/ur5e.xml attached to the world at a pose, names prefixed with ``r_``."""
    parent = mujoco.MjSpec()
    child = mujoco.MjSpec.from_file(str(SCENES_DIR / "ur5e.xml"))
    frame = parent.worldbody.add_frame(pos=pos, quat=quat)
    frame.attach_body(child.body("base"), "r_", "")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # option conflicts between the two specs are harmless
        return parent.compile()


def _robots():
    """name -> (model, site, joints)."""
    installation = scene.load_installation()
    return {
        "test_chain": (mujoco.MjModel.from_xml_string(TEST_CHAIN_XML), "tip",
                       ("j1", "j2", "j3", "j4")),
        # The installation station: UR5e-1 (suction tool) at x = -0.5 turned 180 deg about z to
        # face +x, UR5e-2 (screwdriver) at x = +0.5 unrotated.
        "ur1_tool": (installation, "ur1_tool", tuple("ur1_" + j for j in UR5E_JOINTS)),
        "ur2_tip": (installation, "ur2_tip", tuple("ur2_" + j for j in UR5E_JOINTS)),
        # scenes/ur5e.xml on an arbitrary tilted mounting.
        "ur5e_tilted": (_ur5e_placed([-0.2, 0.3, 0.4], [0.9, 0.3, -0.2, 0.25]), "r_flange",
                        tuple("r_" + j for j in UR5E_JOINTS)),
        "panda": (mujoco.MjModel.from_xml_path(str(SCENES_DIR / "panda_test.xml")), "panda_tcp",
                  PANDA_JOINTS),
    }


ROBOTS = _robots()


@functools.lru_cache(maxsize=None)
def _chain(name):
    model, site, joints = ROBOTS[name]
    return K.Chain.from_model(model, site, joints)


def _sample_q(chain, n, seed):
    lo = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)
    hi = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, size=(n, chain.n_joints))


def _mujoco_reference(model, chain, qs):
    """float64 site poses and [6, n] site Jacobians (chain dofs) from MuJoCo C."""
    data = mujoco.MjData(model)
    site_id = model.site(chain.site).id
    pos, rot, jac = [], [], []
    for q in qs:
        data.qpos[:] = model.qpos0
        data.qpos[list(chain.qpos_adr)] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacp, jacr, site_id)
        pos.append(data.site_xpos[site_id].copy())
        rot.append(data.site_xmat[site_id].reshape(3, 3).copy())
        jac.append(np.concatenate([jacp, jacr])[:, list(chain.dof_adr)])
    return np.array(pos), np.array(rot), np.array(jac)


# ------------------------------------------------------------------------------------------
# Chain extraction


def test_test_chain_metadata():
    chain = _chain("test_chain")
    # The free joint of `floater` takes qpos 0-6 and dofs 0-5; side_hinge (on link1, before
    # `fixed` in body order) takes qpos 8 / dof 7, so j1, j2, j3, j4 are qpos 7, 9, 10, 11.
    assert chain.qpos_adr == (7, 9, 10, 11)
    assert chain.dof_adr == (6, 8, 9, 10)
    assert chain.joints == ("j1", "j2", "j3", "j4")
    np.testing.assert_allclose(chain.lower, [-3, -2, -np.inf, -1])
    np.testing.assert_allclose(chain.upper, [3, 2, np.inf, 1])
    # Base = the mounting body `mount`: at (0.4, -0.3, 0.2), quat (0,0,0,2) -> Rz(pi).
    np.testing.assert_allclose(chain.base_pos, [0.4, -0.3, 0.2], atol=1e-12)
    np.testing.assert_allclose(chain.base_rot, np.diag([-1.0, -1.0, 1.0]), atol=1e-12)


def test_chain_is_a_pytree_with_static_names():
    chain = _chain("test_chain")
    leaves = jax.tree.leaves(chain)
    assert len(leaves) == 9
    doubled = jax.tree.map(lambda x: 2 * x, chain)
    assert doubled.joints == chain.joints and doubled.site == chain.site
    # The chain can be a traced jit argument as well as a closed-over constant.
    q = jnp.array([0.1, -0.2, 0.3, 0.4])
    as_argument = jax.jit(K.velocity_ik)(chain, q, jnp.ones(6))
    as_constant = jax.jit(functools.partial(K.velocity_ik, chain))(q, jnp.ones(6))
    jax.tree.map(lambda x, y: np.testing.assert_allclose(x, y, atol=1e-6), as_argument, as_constant)


def test_installation_arms_shoulders_and_bases():
    ur1, ur2 = _chain("ur1_tool"), _chain("ur2_tip")
    # UR5e-1: base at (-0.5, 0, 0) turned by quat (0, 0, 0, 1) = Rz(pi); UR5e-2 at (0.5, 0, 0).
    np.testing.assert_allclose(ur1.base_pos, [-0.5, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ur1.base_rot, np.diag([-1.0, -1.0, 1.0]), atol=1e-12)
    np.testing.assert_allclose(ur2.base_rot, np.eye(3), atol=1e-12)
    # Joint 2's axis meets joint 1's axis at the DH d1 = 0.1625 m above the base origin.
    np.testing.assert_allclose(ur1.shoulder, [-0.5, 0.0, 0.1625], atol=1e-9)
    np.testing.assert_allclose(ur2.shoulder, [0.5, 0.0, 0.1625], atol=1e-9)
    # Both arms' joints, in the order of the actuators (qpos 0-5 and 6-11).
    assert ur1.qpos_adr == tuple(range(6)) and ur2.qpos_adr == tuple(range(6, 12))
    # The tools lengthen the reach beyond the flange's (0.969 m, see the next test).
    assert ur2.reach > ur1.reach > _chain("ur5e_tilted").reach


@pytest.mark.parametrize("name", ["ur5e_tilted", "ur1_tool", "panda"])
def test_reach_bounds_every_sample_and_is_attained(name):
    model, _, _ = ROBOTS[name]
    chain = _chain(name)
    qs = _sample_q(chain, 20000, seed=3)
    _, _, pos, _ = K._forward(np, chain.fixed_pos, chain.fixed_rot, chain.axes, qs)
    dist = np.linalg.norm(pos - chain.shoulder, axis=-1)
    assert dist.max() <= chain.reach + 1e-9
    # Random samples get close to the optimum but not past it (measured gap < 1 mm).
    assert dist.max() > chain.reach - 0.005


def test_from_model_errors():
    model = ROBOTS["test_chain"][0]
    with pytest.raises(ValueError, match="no site named 'nope'"):
        K.Chain.from_model(model, "nope")
    with pytest.raises(ValueError, match="no joint named 'jx'"):
        K.Chain.from_model(model, "tip", ("j1", "jx"))
    with pytest.raises(ValueError, match=r"do not match the joints on the path"):
        K.Chain.from_model(model, "tip", ("j1", "j2", "j4"))
    with pytest.raises(ValueError, match=r"do not match the joints on the path"):
        K.Chain.from_model(model, "tip", ("j2", "j1", "j3", "j4"))
    with pytest.raises(ValueError, match="'slide' is not a hinge"):
        K.Chain.from_model(model, "slider_site")
    with pytest.raises(ValueError, match="'carrier' on the path to 'carried_site' is a mocap"):
        K.Chain.from_model(model, "carried_site")
    # Joints left out default to the path's joints.
    assert K.Chain.from_model(model, "tip").joints == ("j1", "j2", "j3", "j4")


# ------------------------------------------------------------------------------------------
# FK and Jacobian


@pytest.mark.parametrize("name", list(ROBOTS))
def test_fk_and_jacobian_match_mujoco(name):
    model, _, _ = ROBOTS[name]
    chain = _chain(name)
    qs = _sample_q(chain, 128, seed=1)
    ref_pos, ref_rot, ref_jac = _mujoco_reference(model, chain, qs)
    fn = jax.jit(jax.vmap(functools.partial(K.fk_jacobian, chain)))
    pos, rot, jac = fn(jnp.asarray(qs, jnp.float32))
    assert pos.dtype == jnp.float32
    # Measured max errors in float32: about 2e-7 (position, m) and 4e-7 (rotation, Jacobian).
    np.testing.assert_allclose(pos, ref_pos, atol=TOL, rtol=0)
    np.testing.assert_allclose(rot, ref_rot, atol=TOL, rtol=0)
    np.testing.assert_allclose(jac, ref_jac, atol=TOL, rtol=0)
    # fk and jacobian are the two halves of fk_jacobian.
    p0, r0 = K.fk(chain, qs[0].astype(np.float32))
    np.testing.assert_allclose(p0, pos[0], atol=1e-7)
    np.testing.assert_allclose(r0, rot[0], atol=1e-7)
    np.testing.assert_allclose(K.jacobian(chain, qs[0].astype(np.float32)), jac[0], atol=1e-7)


def test_fk_in_float64_is_exact():
    """With x64 enabled (scoped to this test) the same code reproduces MuJoCo to round-off,
    so the float32 differences above are rounding only."""
    model, _, _ = ROBOTS["ur1_tool"]
    chain = _chain("ur1_tool")
    qs = _sample_q(chain, 16, seed=8)
    ref_pos, ref_rot, ref_jac = _mujoco_reference(model, chain, qs)
    with jax.enable_x64(True):
        pos, rot, jac = jax.jit(jax.vmap(functools.partial(K.fk_jacobian, chain)))(jnp.asarray(qs))
        assert pos.dtype == jnp.float64
        np.testing.assert_allclose(pos, ref_pos, atol=1e-12, rtol=0)
        np.testing.assert_allclose(rot, ref_rot, atol=1e-12, rtol=0)
        np.testing.assert_allclose(jac, ref_jac, atol=1e-12, rtol=0)


def test_fk_rejects_wrong_shape():
    chain = _chain("panda")
    with pytest.raises(ValueError, match=r"q must have shape \(7,\).*vmap"):
        K.fk(chain, np.zeros(6))
    with pytest.raises(ValueError, match=r"q must have shape \(7,\)"):
        K.fk(chain, np.zeros((2, 7)))


# ------------------------------------------------------------------------------------------
# Velocity IK


@pytest.fixture(scope="module")
def ur_vik():
    chain = _chain("ur1_tool")
    return chain, jax.jit(functools.partial(K.velocity_ik, chain), static_argnames="config")


def test_velocity_ik_tracks_twist_when_well_conditioned():
    for name in ("ur1_tool", "panda"):
        chain = _chain(name)
        qs = _sample_q(chain, 256, seed=2).astype(np.float32)
        twists = np.random.default_rng(4).normal(0, 0.05, size=(256, 6)).astype(np.float32)
        cfg = K.IKConfig(max_joint_speed=100.0, joint_limits=((-10.0, 10.0),) * chain.n_joints)
        qdot, ok, info = jax.jit(jax.vmap(lambda q, t: K.velocity_ik(chain, q, t, cfg)))(qs, twists)
        well = np.asarray(info.sigma_min) > cfg.damping_onset
        assert well.sum() > 100
        jac = jax.vmap(functools.partial(K.jacobian, chain))(qs)
        achieved = np.einsum("bij,bj->bi", jac, qdot)
        # No damping above the onset: J qdot = twist up to float32 round-off.
        np.testing.assert_allclose(achieved[well], twists[well], atol=1e-4)
        assert np.all(np.asarray(ok)[well])
        if chain.n_joints == 7:
            # Redundant arm: the minimum-norm solution, pinv(J) twist (float64 reference).
            ref = np.einsum("bij,bj->bi", np.linalg.pinv(np.asarray(jac, np.float64)), twists)
            np.testing.assert_allclose(np.asarray(qdot)[well], ref[well], atol=2e-3)


def test_velocity_ik_at_ur5e_home_is_ok(ur_vik):
    chain, vik = ur_vik
    twist = np.array([0.05, 0, -0.05, 0, 0.1, 0], np.float32)
    qdot, ok, info = vik(UR5E_HOME.astype(np.float32), twist)
    assert bool(ok) and int(info.code) == 0
    assert not bool(info.speed_limited)
    assert float(info.sigma_min) > K.IKConfig().damping_onset  # undamped here
    np.testing.assert_allclose(info.twist_error, 0, atol=1e-5)
    jac = K.jacobian(chain, UR5E_HOME.astype(np.float32))
    np.testing.assert_allclose(jac @ qdot, twist, atol=1e-5)


@pytest.mark.parametrize(
    "q, why",
    [
        # wrist_2 = 0: wrist_1 and wrist_3 axes parallel.
        ([0.3, -1.2, 1.5, -1.0, 0.0, 0.4], "wrist"),
        # elbow = 0: the arm stretched out.
        ([0.3, -1.2, 0.0, -1.0, 1.2, 0.4], "elbow"),
    ],
)
def test_velocity_ik_flags_singularities(ur_vik, q, why):
    chain, vik = ur_vik
    # Pure rotation: the stretched arm is close to its reach, an outward push would also be
    # OUT_OF_REACH.
    twist = np.array([0.0, 0.0, 0.0, 0.1, 0.1, 0.1], np.float32)
    qdot, ok, info = vik(np.asarray(q, np.float32), twist)
    assert not bool(ok), why
    assert K.IKFailure(int(info.code)) == K.IKFailure.SINGULAR
    assert bool(info.singular) and not bool(info.joint_limit) and not bool(info.out_of_reach)
    assert float(info.sigma_min) < 1e-4
    # Damping bounds each direction's gain by 1 / (2 lambda) = 25, so with |twist| =
    # sqrt(3) * 0.1 = 0.173, |qdot| <= 0.173 * 25 = 4.33 rad/s (before speed scaling to pi).
    assert np.all(np.isfinite(qdot))
    assert np.max(np.abs(qdot)) <= np.pi + 1e-5
    # Just outside the threshold the same pose is fine: 0.05 rad of wrist_2 gives sigma_min
    # about 0.41 * 0.05 = 0.02 > 0.01; 0.1 rad of elbow about 0.16 * 0.1 = 0.016.
    q_off = np.asarray(q, np.float32).copy()
    q_off[4 if why == "wrist" else 2] += 0.05 if why == "wrist" else 0.1
    _, ok_off, info_off = vik(q_off, twist)
    assert bool(ok_off), float(info_off.sigma_min)


def test_velocity_ik_flags_joint_limit():
    chain = _chain("panda")
    # Configs are frozen (hashable) dataclasses, so they can be static jit arguments.
    vik = jax.jit(functools.partial(K.velocity_ik, chain), static_argnames="config")
    q = np.array([0.0, -0.3, 0.0, -0.0698, 0.0, 1.6, 0.8], np.float32)  # joint4 at its upper limit
    jac = np.asarray(K.jacobian(chain, q))
    e4 = np.zeros(7, np.float32)
    e4[3] = 0.5
    # A twist that asks joint 4 to rotate outwards (+0.5 rad/s) and nothing else: 0.5 * 0.032
    # = 0.016 rad beyond the limit within one control period.
    qdot, ok, info = vik(q, jac @ e4)
    assert float(info.sigma_min) > 0.04  # well-conditioned: the IK reproduces e4
    np.testing.assert_allclose(qdot, e4, atol=1e-3)
    assert not bool(ok) and K.IKFailure(int(info.code)) == K.IKFailure.JOINT_LIMIT
    # Inwards is fine.
    _, ok_in, _ = vik(q, -(jac @ e4))
    assert bool(ok_in)
    # 0.01 rad inside the limit at 0.5 rad/s: crossed after 0.02 s. Exceeded within dt = 0.032 s,
    # not within dt = 0.016 s.
    q_in = q.copy()
    q_in[3] -= 0.01
    jac_in = np.asarray(K.jacobian(chain, q_in))
    _, ok_32, info_32 = vik(q_in, jac_in @ e4, config=K.IKConfig(dt=0.032))
    _, ok_16, _ = vik(q_in, jac_in @ e4, config=K.IKConfig(dt=0.016))
    assert bool(info_32.joint_limit) and not bool(ok_32)
    assert bool(ok_16)


def test_velocity_ik_flags_out_of_reach(ur_vik):
    chain, vik = ur_vik
    q = UR5E_HOME.astype(np.float32)
    pos, _ = K.fk(chain, q)
    radial = np.asarray(pos, np.float64) - chain.shoulder
    dist = np.linalg.norm(radial)
    radial = radial / dist
    # 1 m/s outwards for 0.6 s moves the target 0.6 m out: at home the tool is 0.539 m from the
    # shoulder and 0.539 + 0.6 = 1.139 m > the reach (1.097 m). Wide joint limits isolate the
    # reach criterion (such a long step would also cross the elbow's +-pi).
    assert dist + 0.6 > chain.reach and dist < chain.reach
    twist = np.concatenate([radial, np.zeros(3)]).astype(np.float32)
    cfg = K.IKConfig(dt=0.6, joint_limits=((-10.0, 10.0),) * 6)
    qdot, ok, info = vik(q, twist, config=cfg)
    assert not bool(ok)
    assert K.IKFailure(int(info.code)) == K.IKFailure.OUT_OF_REACH
    # The flag does not alter the solution: the twist is still tracked exactly.
    assert not bool(info.speed_limited)
    np.testing.assert_allclose(info.twist_error, 0, atol=1e-5)
    # Inwards is reachable: the target passes the shoulder and ends 0.6 - 0.539 = 0.061 m
    # beyond it.
    _, ok_in, _ = vik(q, -twist, config=cfg)
    assert bool(ok_in)
    # reach_margin shrinks the sphere: with reach - margin just under 0.539 m, standing still
    # at home is already out of reach.
    margin = K.IKConfig(reach_margin=float(chain.reach - dist + 0.01))
    _, ok_margin, info_margin = vik(q, np.zeros(6, np.float32), config=margin)
    assert not bool(ok_margin) and bool(info_margin.out_of_reach)


def test_velocity_ik_speed_scaling_keeps_direction(ur_vik):
    chain, vik = ur_vik
    q = UR5E_HOME.astype(np.float32)
    twist = np.array([0.0, 2.0, 0.0, 0.0, 0.0, 1.0], np.float32)
    qdot, ok, info = vik(q, twist)
    assert bool(ok) and bool(info.speed_limited)
    assert np.max(np.abs(qdot)) == pytest.approx(np.pi, rel=1e-5)
    achieved = np.asarray(K.jacobian(chain, q) @ qdot)
    scale = achieved[1] / twist[1]
    assert 0 < scale < 1
    np.testing.assert_allclose(achieved, scale * twist, atol=1e-4)


def test_velocity_ik_is_batched_and_codes_combine():
    chain = _chain("ur1_tool")
    singular_at_limit = np.array([0.0, -1.2, 1.5, -1.0, 0.0, 2 * np.pi], np.float32)
    qs = np.stack([UR5E_HOME.astype(np.float32), singular_at_limit])
    twist = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], np.float32)
    jac = np.asarray(K.jacobian(chain, singular_at_limit))
    # Twist that drives wrist_3 outwards at the singular pose.
    push = jac @ np.array([0, 0, 0, 0, 0, 1.0], np.float32)
    twists = np.stack([twist, push])
    _, ok, info = jax.vmap(lambda q, t: K.velocity_ik(chain, q, t))(qs, twists)
    assert np.asarray(ok).tolist() == [True, False]
    assert K.IKFailure(int(info.code[1])) == K.IKFailure.SINGULAR | K.IKFailure.JOINT_LIMIT
    assert np.asarray(info.singular).tolist() == [False, True]
    assert np.asarray(info.joint_limit).tolist() == [False, True]


def test_config_validation():
    with pytest.raises(ValueError, match="damping_onset must be > 0"):
        K.IKConfig(damping_onset=0.0)
    with pytest.raises(ValueError, match="max_joint_speed must be > 0"):
        K.IKConfig(max_joint_speed=(1.0, -1.0))
    with pytest.raises(ValueError, match="dt must be > 0"):
        K.IKConfig(dt=0.0)
    with pytest.raises(ValueError, match="max_iters must be a positive int"):
        K.SolveConfig(max_iters=0)
    with pytest.raises(ValueError, match="max_joint_step must be > 0"):
        K.LinConfig(max_joint_step=0.0)
    chain = _chain("panda")
    with pytest.raises(ValueError, match="max_joint_speed needs 1 or 7 values"):
        K.velocity_ik(chain, np.zeros(7), np.zeros(6), K.IKConfig(max_joint_speed=(1.0, 2.0)))
    with pytest.raises(ValueError, match=r"joint_limits must be 7 \(lower, upper\) pairs"):
        K.velocity_ik(chain, np.zeros(7), np.zeros(6), K.IKConfig(joint_limits=((0.0, 1.0),)))
    with pytest.raises(ValueError, match=r"twist must have shape \(6,\)"):
        K.velocity_ik(chain, np.zeros(7), np.zeros(3))


# ------------------------------------------------------------------------------------------
# Position IK


@pytest.mark.parametrize("name", ["ur2_tip", "panda"])
def test_solve_ik_converges_on_reachable_targets(name):
    model, _, _ = ROBOTS[name]
    chain = _chain(name)
    q_true = _sample_q(chain, 64, seed=5).astype(np.float32)
    target_pos, target_rot = jax.vmap(functools.partial(K.fk, chain))(q_true)
    noise = np.random.default_rng(6).normal(0, 0.3, q_true.shape).astype(np.float32)
    solve = jax.jit(jax.vmap(lambda q0, p, r: K.solve_ik(chain, q0, p, r)))
    q, ok, info = solve(q_true + noise, target_pos, target_rot)
    ok = np.asarray(ok)
    # Measured on 512 targets: 99.4 % (UR5e) and 97.9 % (Panda) from 0.3 rad perturbations.
    assert ok.mean() >= 0.9
    # Every reported success is a real one, checked with MuJoCo in float64.
    ref_pos, ref_rot, _ = _mujoco_reference(model, chain, np.asarray(q, np.float64)[ok])
    pos_err = np.linalg.norm(ref_pos - np.asarray(target_pos)[ok], axis=-1)
    rot_diff = np.asarray(target_rot, np.float64)[ok] @ np.swapaxes(ref_rot, 1, 2)
    rot_err = np.linalg.norm(Rotation.from_matrix(rot_diff).as_rotvec(), axis=-1)
    assert pos_err.max() <= K.SolveConfig().pos_tol + TOL
    assert rot_err.max() <= K.SolveConfig().rot_tol + TOL
    # Within the limits as rounded to float32 (clipping happens in float32).
    assert np.all(np.asarray(q)[ok] >= chain.lower - 1e-6)
    assert np.all(np.asarray(q)[ok] <= chain.upper + 1e-6)
    assert np.all(np.asarray(info.iterations) <= K.SolveConfig().max_iters)
    assert np.all(np.asarray(info.code)[ok] == 0)
    assert np.all(np.asarray(info.not_converged)[~ok])


def test_solve_ik_position_only_and_unreachable():
    chain = _chain("ur2_tip")
    solve = jax.jit(lambda q0, p: K.solve_ik(chain, q0, p))
    q0 = UR5E_HOME.astype(np.float32)
    target = np.asarray(K.fk(chain, q0)[0]) + np.array([0.1, -0.15, 0.1], np.float32)
    q, ok, info = solve(q0, target)
    assert bool(ok) and float(info.rot_error) == 0.0
    np.testing.assert_allclose(K.fk(chain, q)[0], target, atol=1e-4)
    # 1.5 x the reach straight up from the shoulder: no solution.
    far = (chain.shoulder + np.array([0, 0, 1.5 * chain.reach])).astype(np.float32)
    q, ok, info = solve(q0, far)
    assert not bool(ok)
    assert K.IKFailure(int(info.code)) == K.IKFailure.OUT_OF_REACH | K.IKFailure.NOT_CONVERGED
    # The best effort moved towards the target, and no configuration gets closer than
    # 1.5 r - r = 0.5 r (the site stays within r of the shoulder).
    start_error = np.linalg.norm(far - np.asarray(K.fk(chain, q0)[0]))
    assert 0.5 * chain.reach - 1e-6 <= float(info.pos_error) < start_error


def test_solve_ik_steps_spread_over_calls_equals_solve_ik():
    # Four calls of 3 unrolled iterations (budget 10 in all: 3 + 3 + 3 + 1) against one
    # while_loop solve with max_iters = 10, from 0.3 rad perturbations (UR5e, 16 targets).
    chain = _chain("ur1_tool")
    q_true = _sample_q(chain, 16, seed=8).astype(np.float32)
    target_pos, target_rot = jax.vmap(functools.partial(K.fk, chain))(q_true)
    q0 = q_true + np.random.default_rng(9).normal(0, 0.3, q_true.shape).astype(np.float32)
    config = K.SolveConfig(max_iters=10)
    q_ref, ok_ref, info_ref = jax.jit(jax.vmap(functools.partial(K.solve_ik, chain, config=config)))(
        q0, target_pos, target_rot)
    steps = jax.jit(jax.vmap(functools.partial(K.solve_ik_steps, chain, n_iters=3, config=config)))
    q, used = q0, np.zeros(16, np.int32)
    for _ in range(4):
        q, ok, info = steps(q, target_pos, target_rot, budget=np.full(16, 10, np.int32) - used)
        used = used + np.asarray(info.iterations)
    np.testing.assert_allclose(np.asarray(q), np.asarray(q_ref), atol=1e-5)
    np.testing.assert_array_equal(np.asarray(ok), np.asarray(ok_ref))
    np.testing.assert_array_equal(used, np.asarray(info_ref.iterations))
    np.testing.assert_allclose(np.asarray(info.pos_error), np.asarray(info_ref.pos_error), atol=1e-5)
    assert used.min() < 9  # some converged within the first calls and then stayed frozen
    with pytest.raises(ValueError, match="n_iters"):
        K.solve_ik_steps(chain, q0[0], target_pos[0], n_iters=0)


def test_solve_ik_multistart_finds_far_solutions():
    chain = _chain("ur1_tool")
    q_true = _sample_q(chain, 32, seed=7).astype(np.float32)
    target_pos, target_rot = jax.vmap(functools.partial(K.fk, chain))(q_true)
    q0 = np.tile(UR5E_HOME.astype(np.float32), (32, 1))
    keys = jax.random.split(jax.random.key(0), 32)
    multistart = functools.partial(K.solve_ik_multistart, chain, n_starts=8)
    solve = jax.jit(jax.vmap(multistart))
    q, ok, info = solve(keys, q0, target_pos, target_rot)
    single = jax.jit(jax.vmap(functools.partial(K.solve_ik, chain)))
    single_ok = single(q0, target_pos, target_rot)[1]
    # Measured on 512 targets from random starts: one start 46 %, eight starts 98 %.
    assert np.asarray(ok).mean() >= 0.9
    assert np.asarray(ok).mean() > np.asarray(single_ok).mean()
    pos, _ = jax.vmap(functools.partial(K.fk, chain))(q)
    err = np.linalg.norm(np.asarray(pos) - np.asarray(target_pos), axis=-1)
    assert np.all(err[np.asarray(ok)] <= 1e-4 + TOL)


# ------------------------------------------------------------------------------------------
# PTP and LIN


def test_ptp_quintic_profile_by_hand():
    q0 = np.array([0.0, 1.0, -2.0])
    q1 = np.array([1.0, 1.0, 2.0])
    traj = np.asarray(K.ptp(q0, q1, 5))
    # t = 0, 1/4, 1/2, 3/4, 1 and s = 10t^3 - 15t^4 + 6t^5:
    # s(1/4) = 10/64 - 15/256 + 6/1024 = 0.15625 - 0.05859375 + 0.005859375 = 0.103515625,
    # s(1/2) = 1.25 - 0.9375 + 0.1875 = 0.5, s(3/4) = 1 - s(1/4) = 0.896484375.
    s = np.array([0.0, 0.103515625, 0.5, 0.896484375, 1.0])
    np.testing.assert_allclose(traj, q0 + s[:, None] * (q1 - q0), atol=1e-6)
    assert traj.shape == (5, 3)
    np.testing.assert_array_equal(traj[0], q0.astype(np.float32))
    np.testing.assert_allclose(traj[-1], q1, atol=1e-7)


def test_ptp_profiles_are_monotone_synchronised_and_smooth():
    q0 = np.array([0.3, -1.0, 2.0, 0.0, 0.5, -0.2])
    q1 = np.array([-0.5, -1.0, 1.0, 1.5, 0.7, 3.0])
    for profile in ("quintic", "trapezoid"):
        traj = np.asarray(K.ptp(q0, q1, 101, profile=profile))
        step = np.diff(traj, axis=0) * np.sign(q1 - q0)
        assert np.all(step >= -1e-7), profile  # never moves backwards
        # Synchronised: every moving joint is at the same fraction of its way at every step.
        moving = q1 != q0
        frac = (traj[:, moving] - q0[moving]) / (q1 - q0)[moving]
        np.testing.assert_allclose(frac, frac[:, :1].repeat(moving.sum(), 1), atol=1e-6)
    # Quintic: zero speed at both ends (first step is s(0.01) = 1e-5 - 1.5e-7 + 6e-10 ~ 9.85e-6).
    frac = np.asarray(K.ptp(np.zeros(1), np.ones(1), 101))[:, 0]
    assert frac[1] == pytest.approx(9.8506e-6, rel=1e-4)
    assert 1 - frac[-2] == pytest.approx(9.8506e-6, rel=2e-2)  # float32: 1 - 0.99999 loses digits
    # Trapezoid with accel_fraction 1/4: peak speed 1 / (1 - 1/4) = 4/3 of the mean; at
    # t = 1/4 the parameter is 0.5 * (4/3) / (1/4) * (1/4)^2 = 1/6.
    traj = np.asarray(K.ptp(np.zeros(1), np.ones(1), 5, profile="trapezoid"))
    np.testing.assert_allclose(traj[:, 0], [0.0, 1 / 6, 0.5, 5 / 6, 1.0], atol=1e-6)


def test_ptp_errors():
    with pytest.raises(ValueError, match="n_steps must be a Python int >= 2"):
        K.ptp(np.zeros(3), np.ones(3), 1)
    with pytest.raises(ValueError, match="profile must be 'quintic' or 'trapezoid'"):
        K.ptp(np.zeros(3), np.ones(3), 10, profile="cubic")
    with pytest.raises(ValueError, match="accel_fraction must be in"):
        K.ptp(np.zeros(3), np.ones(3), 10, profile="trapezoid", accel_fraction=0.7)
    with pytest.raises(ValueError, match="q0 and q1 must be"):
        K.ptp(np.zeros(3), np.ones(4), 10)


def test_min_duration_by_hand():
    q0 = np.zeros(2)
    q1 = np.array([1.0, -0.5])
    # Quintic, joint 0 (d = 1): speed bound 15/8 * 1 / 2 = 0.9375 s, acceleration bound
    # sqrt(10/sqrt(3) * 1 / 4) = sqrt(1.443376) = 1.201406 s -> 1.201406 s.
    assert float(K.min_duration(q0, q1, 2.0, 4.0)) == pytest.approx(1.201406, rel=1e-5)
    # Trapezoid, ta = 1/4: speed bound 1 / (3/4) / 2 = 0.6667 s, acceleration bound
    # sqrt(1 / (1/4 * 3/4) / 4) = sqrt(1.3333) = 1.154701 s.
    assert float(K.min_duration(q0, q1, 2.0, 4.0, "trapezoid")) == pytest.approx(1.154701, rel=1e-5)
    # The coefficients are the profile's true peaks: finite differences of s(t) in float64.
    t = np.linspace(0.0, 1.0, 20001)
    s = K._profile(t, "quintic", 0.25)
    assert np.max(np.diff(s)) / 5e-5 == pytest.approx(15 / 8, rel=1e-6)
    assert np.max(np.abs(np.diff(s, 2))) / 5e-5**2 == pytest.approx(10 / np.sqrt(3), rel=1e-6)


@pytest.fixture(scope="module")
def ur_lin():
    chain = _chain("ur1_tool")
    return chain, jax.jit(lambda q0, p, r: K.lin(chain, q0, (p, r), 50))


def test_lin_stays_on_the_line(ur_lin):
    chain, lin = ur_lin
    model = ROBOTS["ur1_tool"][0]
    q0 = UR5E_HOME.astype(np.float32)
    p0, r0 = (np.asarray(x, np.float64) for x in K.fk(chain, q0))
    p1 = p0 + np.array([0.15, -0.2, -0.1])
    r1 = Rotation.from_rotvec([0.2, -0.3, 0.1]).as_matrix() @ r0
    q_traj, ok, info = lin(q0, p1.astype(np.float32), r1.astype(np.float32))
    assert bool(ok), K.IKFailure(int(info.code))
    assert q_traj.shape == (50, 6)
    np.testing.assert_array_equal(q_traj[0], q0)
    ref_pos, ref_rot, _ = _mujoco_reference(model, chain, np.asarray(q_traj, np.float64))
    # Distance of every waypoint from the line p0 -> p1 (MuJoCo float64 FK).
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    rel = ref_pos - p0
    off_line = np.linalg.norm(rel - np.outer(rel @ u, u), axis=-1)
    assert off_line.max() <= 1e-4 + TOL
    along = rel @ u
    assert np.all(np.diff(along) >= -1e-6)  # monotone along the line
    np.testing.assert_allclose(ref_pos[-1], p1, atol=1e-4 + TOL)
    # Orientation follows the slerp: the angle to r0 grows monotonically to |(0.2,-0.3,0.1)|.
    angle = np.linalg.norm(Rotation.from_matrix(ref_rot @ r0.T).as_rotvec(), axis=-1)
    assert np.all(np.diff(angle) >= -1e-4)
    assert angle[-1] == pytest.approx(np.linalg.norm([0.2, -0.3, 0.1]), abs=1e-3)
    assert float(info.pos_error) <= 1e-4 and float(info.rot_error) <= 1e-3


def test_lin_reports_failures(ur_lin):
    chain, lin = ur_lin
    q0 = UR5E_HOME.astype(np.float32)
    p0, r0 = K.fk(chain, q0)
    # Out of reach: 1.5 x the reach straight up from the shoulder.
    far = (chain.shoulder + np.array([0, 0, 1.5 * chain.reach])).astype(np.float32)
    _, ok, info = lin(q0, far, r0)
    assert not bool(ok) and bool(info.out_of_reach) and bool(info.not_converged)
    # Through the wrist singularity: from wrist_2 = -0.3 to +0.3 the straight line in Cartesian
    # space passes close to wrist_2 = 0.
    qa = np.array([0.3, -1.2, 1.5, -1.0, -0.3, 0.4], np.float32)
    qb = np.array([0.3, -1.2, 1.5, -1.0, 0.3, 0.4], np.float32)
    pb, rb = K.fk(chain, qb)
    _, ok, info = lin(qa, pb, rb)
    assert not bool(ok)
    assert bool(info.singular) or bool(info.joint_jump), K.IKFailure(int(info.code))


# ------------------------------------------------------------------------------------------
# Rotation helpers


def _random_rotations(n, seed):
    return Rotation.random(n, random_state=seed)


def test_euler_xyz_matches_scipy_extrinsic_xyz():
    rots = _random_rotations(64, 0)
    mats = rots.as_matrix().astype(np.float32)
    euler = jax.vmap(spatial.mat_to_euler_xyz)(mats)
    np.testing.assert_allclose(euler, rots.as_euler("xyz"), atol=2e-5)
    back = jax.vmap(spatial.euler_xyz_to_mat)(euler)
    np.testing.assert_allclose(back, mats, atol=2e-6)
    # By hand: (alpha, beta, gamma) = (0, 0, pi/2) is Rz(90 deg): x -> y.
    rz90 = spatial.euler_xyz_to_mat(np.array([0, 0, np.pi / 2]))
    np.testing.assert_allclose(rz90 @ np.array([1.0, 0, 0]), [0, 1, 0], atol=1e-7)


def test_euler_gimbal_lock_round_trips():
    for beta in (np.pi / 2, -np.pi / 2):
        mat = spatial.euler_xyz_to_mat(np.array([0.7, beta, 0.0]))
        euler = spatial.mat_to_euler_xyz(mat)
        assert float(euler[2]) == 0.0
        np.testing.assert_allclose(spatial.euler_xyz_to_mat(euler), mat, atol=1e-6)
        np.testing.assert_allclose(euler, [0.7, beta, 0.0], atol=1e-3)


def test_quaternions_match_mujoco():
    rots = _random_rotations(64, 1)
    mats = rots.as_matrix()
    for mat in mats:
        ref = np.zeros(4)
        mujoco.mju_mat2Quat(ref, mat.ravel())
        ref = ref if ref[0] >= 0 else -ref
        np.testing.assert_allclose(spatial.mat_to_quat(mat.astype(np.float32)), ref, atol=1e-6)
        np.testing.assert_allclose(spatial.quat_to_mat(ref.astype(np.float32)), mat, atol=1e-6)
    # Half turns (pivot = x, y, z) and a non-unit input.
    for axis in np.eye(3):
        mat = Rotation.from_rotvec(np.pi * axis).as_matrix().astype(np.float32)
        np.testing.assert_allclose(spatial.quat_to_mat(spatial.mat_to_quat(mat)), mat, atol=1e-6)
    half_turn_z = spatial.quat_to_mat(np.array([0, 0, 0, 2.0]))
    np.testing.assert_allclose(half_turn_z, np.diag([-1.0, -1, 1]), atol=1e-7)
    # quat_mul composes like matrices.
    a, b = (spatial.mat_to_quat(m.astype(np.float32)) for m in mats[:2])
    composed = spatial.quat_to_mat(spatial.quat_mul(a, b))
    np.testing.assert_allclose(composed, mats[0] @ mats[1], atol=1e-6)


def test_rotvec_and_orientation_error():
    vecs = _random_rotations(64, 2).as_rotvec().astype(np.float32)
    mats = jax.vmap(spatial.rotvec_to_mat)(vecs)
    np.testing.assert_allclose(mats, Rotation.from_rotvec(vecs).as_matrix(), atol=1e-6)
    np.testing.assert_allclose(jax.vmap(spatial.mat_to_rotvec)(mats), vecs, atol=1e-5)
    # Near zero and near pi.
    tiny = np.array([1e-7, -2e-7, 3e-7], np.float32)
    np.testing.assert_allclose(spatial.mat_to_rotvec(spatial.rotvec_to_mat(tiny)), tiny, atol=1e-9)
    near_pi = (np.pi - 1e-4) * np.array([0.6, 0.0, 0.8], np.float32)
    back = spatial.mat_to_rotvec(spatial.rotvec_to_mat(near_pi))
    np.testing.assert_allclose(back, near_pi, atol=1e-4)
    # orientation_error(Rt, R) = e with Rt = exp(e) R (world frame).
    r = mats[0]
    e = np.array([0.1, -0.2, 0.05], np.float32)
    rt = spatial.rotvec_to_mat(e) @ r
    np.testing.assert_allclose(spatial.orientation_error(rt, r), e, atol=1e-6)


def test_slerp_endpoints_and_constant_speed():
    q0 = spatial.mat_to_quat(np.eye(3, dtype=np.float32))
    q1 = spatial.mat_to_quat(spatial.rotvec_to_mat(np.array([0.0, 0.0, 2.0], np.float32)))
    np.testing.assert_allclose(spatial.quat_slerp(q0, q1, 0.0), q0, atol=1e-7)
    np.testing.assert_allclose(spatial.quat_slerp(q0, q1, 1.0), q1, atol=1e-6)
    # Midway between identity and a 2 rad turn about z: a 1 rad turn about z.
    mid = spatial.quat_to_mat(spatial.quat_slerp(q0, q1, 0.5))
    np.testing.assert_allclose(spatial.mat_to_rotvec(mid), [0, 0, 1.0], atol=1e-6)
    # The shorter arc: -q1 is the same rotation.
    np.testing.assert_allclose(spatial.quat_slerp(q0, -q1, 0.25), spatial.quat_slerp(q0, q1, 0.25),
                               atol=1e-6)
