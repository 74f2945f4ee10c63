"""InstallationEnv on the real two-arm scene: shapes, done causes, rewards, determinism,
scan-vs-loop, both engines, Gymnasium, and a 1,000-episode NaN soak.

Compiled functions are shared through module-scoped fixtures (the reset and step of the C
engine compile once at batch ``B`` and serve every test; MJX compiles once at batch 2).
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjxassembly import kinematics
from mjxassembly.envs import installation_task as task
from mjxassembly.envs.installation import (
    IK_ARM_SHIFT, STEP_SCOPES, InstallationConfig, InstallationEnv, make_gymnasium_env, split_ik_failure)
from mjxassembly.envs.installation_task import FailureCause

B = 4


@pytest.fixture(scope="module")
def env():
    return InstallationEnv(InstallationConfig(engine="c"))


@pytest.fixture(scope="module")
def variant(env):
    """An env with both non-default row order and shaping target, for tests that call its
    ``observe`` or ``_reward`` on ``env``'s states (built once, nothing compiled here)."""
    return InstallationEnv(InstallationConfig(engine="c", connector_order="sorted",
                                              shaping_target="nearest"))


@pytest.fixture(scope="module")
def fns(env):
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))
    return reset, step


def _curricula(**per_hardware):
    """The same curriculum vector for all B envs, only the named hardware drawn."""
    (hw,) = per_hardware
    weights = [1.0 if h == hw else 0.0 for h in task.HARDWARE]
    vec = task.make_curriculum(weights, **per_hardware)
    return jnp.asarray(np.tile(vec, (B, 1)))


def _keys(seed=0, batch=B):
    return jax.random.split(jax.random.PRNGKey(seed), batch)


def _run(step, state, action, n):
    """n steps with a constant action; returns the list of states after each step."""
    states = []
    for _ in range(n):
        state = step(state, jnp.tile(jnp.asarray(action, jnp.float32), (B, 1)))
        states.append(state)
    return states


def _first_done(states):
    """Per env: (index of the first done step, its failure cause, success) or None."""
    out = []
    for b in range(B):
        for i, s in enumerate(states):
            if s.done[b] > 0:
                out.append((i, int(s.metrics["failure_cause"][b]), float(s.metrics["success"][b])))
                break
        else:
            out.append(None)
    return out


# ---------------------------------------------------------------------------------------------
# sizes, ranges, initial state


def test_sizes_and_reset_ranges(env, fns):
    reset, _ = fns
    assert env.observation_size == 234 and env.action_size == 6
    state = reset(_keys(), jnp.tile(jnp.asarray(task.default_curriculum()), (B, 1)))
    assert state.obs.shape == (B, 234)
    assert np.all(np.abs(np.asarray(state.obs)) <= 1.0)
    assert np.all(np.asarray(state.metrics["reset_failed"]) == 0)
    # default curriculum: UR5e-1 0.03 m from its reference point along the approach axis
    hw = np.asarray(state.task.episode.hardware)
    tool = np.asarray(state.data.site_xpos[:, env._geo.tool_site])
    for b in range(B):
        h = int(hw[b])
        hp, hr = (np.asarray(x) for x in env._hardware_pose(jnp.int32(h), 0.0))
        ref = hp + hr @ env._geo.approach_local[h]
        axis = hr @ env._geo.frame_local[h][:, task.APPROACH_AXIS[task.HARDWARE[h]]]
        np.testing.assert_allclose(tool[b], ref + 0.03 * axis, atol=2e-3)
    # row 0 of the observation is Eq. (3-5) of the tool position
    geo = env._geo
    expected = np.clip((tool - geo.reach_mid) / (geo.reach_range / 2), -1, 1)
    np.testing.assert_allclose(np.asarray(state.obs)[:, :3], expected, atol=1e-5)


def test_hardware_must_rest_on_its_frame_member(env, fns):
    # The ramp slides along the sill (+Z towards the lock-side jamb). Its valid shifts end where
    # the block's +Z end meets the jamb's inner face: the jamb's centre minus its half-width
    # minus the block's half-length along Z, measured from the ramp's final position.
    m, geo = env.mj_model, env._geo
    k = task.HARDWARE.index("ramp")
    gid = lambda n: m.geom(n).id  # noqa: E731
    jamb, block = gid("frame_jamb_lock"), gid("ramp_block")
    a = int(np.argmax(np.abs(geo.shift_axis[k])))
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    gap = (abs(data.geom_xpos[jamb][a] - data.geom_xpos[block][a])
           - m.geom_size[jamb][a] - np.abs(data.geom_xmat[block].reshape(3, 3)[a]) @ m.geom_size[block])
    lo, hi = geo.shift_range[k]
    assert hi == pytest.approx(gap, abs=1.5e-3) and 0.05 < hi < 0.1 and lo < -0.2
    # A draw with the ramp 16 mm inside the jamb (+0.1 m) is never a valid start. The arms
    # clear everything there (UR5e-1 0.15 m out, UR5e-2 0.2 m back from its screw), and without
    # the check 4 of 4 such resets were valid. The same draw with the ramp on the sill is valid.
    reset, _ = fns
    arms = {"tool_x": 0.15, "ur2_moves": True, "ur2_x": -0.1, "ur2_z": -0.2}
    bad = reset(_keys(), _curricula(ramp={"hardware_z": 0.1, **arms}))
    assert np.all(np.asarray(bad.metrics["reset_failed"]) == 1)
    assert np.all(np.asarray(bad.metrics["reset_rejections"])
                  == env.config.reset_candidates * env.config.reset_rounds)
    good = reset(_keys(), _curricula(ramp={"hardware_z": -0.1, **arms}))
    assert np.all(np.asarray(good.metrics["reset_failed"]) == 0)


def test_reset_draws_more_rounds_until_a_start_is_valid(env, fns):
    # The ramp drawn along the sill over a range of which only the first 10 mm of 70 are valid
    # (the rest sits inside the lock-side jamb): a round of 8 draws is all invalid about a
    # third of the time, and then the next rounds find a valid start.
    reset, _ = fns
    n = env.config.reset_candidates
    k = task.HARDWARE.index("ramp")
    hi = float(env._geo.shift_range[k][1])
    arms = {"tool_x": 0.15, "ur2_moves": True, "ur2_x": -0.1, "ur2_z": -0.2}
    curricula = _curricula(ramp={"hardware_z": (hi - 0.01, hi + 0.06), **arms})
    # round 0 alone, from the key reset gives its draws (the first of its four)
    round0 = jax.jit(jax.vmap(lambda key, c: env._candidates(jax.random.split(key, 4)[0], c, n)[1]))
    rejections0, rejections = [], []
    for seed in range(8):
        rejections0.append(np.asarray(round0(_keys(seed), curricula)))
        state = reset(_keys(seed), curricula)
        assert np.all(np.asarray(state.metrics["reset_failed"]) == 0)
        rejections.append(np.asarray(state.metrics["reset_rejections"]))
    rejections0, rejections = np.concatenate(rejections0), np.concatenate(rejections)
    failed0 = rejections0 == n  # no valid draw in round 0
    assert 3 <= failed0.sum() <= 29  # the loop is exercised, and round 0 alone often suffices
    np.testing.assert_array_equal(rejections[~failed0], rejections0[~failed0])  # round 0 as before
    assert np.all(rejections[failed0] >= n) and np.all(rejections < n * env.config.reset_rounds)


def test_observation_decodes_to_the_physics_state(env, fns):
    # decode_observation(observe(.)) gives back the site poses of the physics state: row 0 the
    # tool, rows 1-9 (not shuffled) p_site - p_tool and R_tool^T R_site, the 29 connector rows
    # the same for the active hardware's connectors in some order (matched by distance).
    reset, _ = fns
    state = reset(_keys(1), jnp.tile(jnp.asarray(task.default_curriculum()), (B, 1)))
    pos, rot = env.decode_observation(np.asarray(state.obs))
    geo = env._geo
    xpos = np.asarray(state.data.site_xpos, np.float64)
    xmat = np.asarray(state.data.site_xmat, np.float64)
    hw = np.asarray(state.task.episode.hardware)
    screw = np.asarray(state.task.episode.target_screw)
    for b in range(B):
        p_tool, r_tool = xpos[b, geo.tool_site], xmat[b, geo.tool_site]
        np.testing.assert_allclose(pos[b, 0], p_tool, atol=1e-5)
        np.testing.assert_allclose(rot[b, 0], r_tool, atol=1e-4)
        ids = list(geo.ur2_obs_sites) + [int(np.asarray(geo.screw_sites)[hw[b], screw[b]])]
        np.testing.assert_allclose(pos[b, 1:10], xpos[b, ids] - p_tool, atol=1e-4)
        np.testing.assert_allclose(rot[b, 1:10], np.einsum("ji,njk->nik", r_tool, xmat[b, ids]), atol=1e-4)
        conn = np.asarray(geo.connector_sites)[hw[b]]
        want = xpos[b, conn] - p_tool
        order_got = np.argsort(np.linalg.norm(pos[b, 10:], axis=1))
        order_want = np.argsort(np.linalg.norm(want, axis=1))
        np.testing.assert_allclose(pos[b, 10:][order_got], want[order_want], atol=1e-4)
        np.testing.assert_allclose(
            rot[b, 10:][order_got],
            np.einsum("ji,njk->nik", r_tool, xmat[b, conn])[order_want], atol=1e-4)
    # "task" encoding: the default start (cup 3 cm from the ramp, facing it) reads near 0 in
    # the nearest connector's angle columns instead of on +-1 (a half turn from its outward frame)
    rows = np.asarray(state.obs).reshape(B, 39, 6)
    nearest = 10 + np.argmin(np.linalg.norm(pos[:, 10:], axis=2), axis=1)
    ramp = hw == 0
    assert ramp.any()  # the default curriculum is the ramp's (Task 1)
    assert np.all(np.abs(rows[ramp, nearest[ramp], 3:5]) < 0.1)


def test_sorted_connector_rows_are_nearest_first_and_order_free(env, fns, variant):
    # connector_order "sorted": the 29 connector rows nearest first, whatever the key; the rows
    # are those of the shuffled observation (the same set).
    reset, _ = fns
    state = reset(_keys(2), jnp.tile(jnp.asarray(task.default_curriculum()), (B, 1)))
    observe = jax.jit(jax.vmap(variant.observe))
    obs = [np.asarray(observe(state.data, state.task.episode, _keys(k))) for k in (3, 4)]
    np.testing.assert_array_equal(obs[0], obs[1])
    pos, _ = variant.decode_observation(obs[0])
    dist = np.linalg.norm(pos[:, 10:], axis=2)
    assert np.all(np.diff(dist, axis=1) >= -1e-6)
    rows, shuffled = obs[0].reshape(B, 39, 6), np.asarray(state.obs).reshape(B, 39, 6)
    np.testing.assert_allclose(rows[:, :10], shuffled[:, :10], atol=1e-6)
    for b in range(B):
        np.testing.assert_allclose(np.sort(rows[b, 10:], axis=0), np.sort(shuffled[b, 10:], axis=0),
                                   atol=1e-6)
    with pytest.raises(ValueError, match="connector_order must be one of"):
        InstallationConfig(connector_order="random")


def _observed_alike(env, other, reset, seed, key_seed):
    """A default-curriculum reset state observed by ``env`` and ``other`` (same shuffle keys),
    after checking that both observations decode to the same poses. Returns ``(state,
    (obs_env, pos_env), (obs_other, pos_other))``."""
    state = reset(_keys(seed), jnp.tile(jnp.asarray(task.default_curriculum()), (B, 1)))
    keys = _keys(key_seed)
    out = []
    for e in (env, other):
        obs = np.asarray(jax.jit(jax.vmap(e.observe))(state.data, state.task.episode, keys))
        out.append((obs, *e.decode_observation(obs)))
    (obs_a, pos_a, rot_a), (obs_b, pos_b, rot_b) = out
    np.testing.assert_allclose(pos_b, pos_a, atol=1e-4)
    np.testing.assert_allclose(rot_b, rot_a, atol=1e-4)
    return state, (obs_a, pos_a), (obs_b, pos_b)


def test_thesis_observation_decodes_like_the_task_one(env, fns):
    # The same physics state and shuffle key observed with the "thesis" encoding (Eq. 3-5 as
    # printed) decodes to the same poses as the default "task" encoding, so both branches of
    # observe/decode_observation invert each other (checked below: no position of this state
    # reaches the thesis encoding's [-1, 1] clip, which would not decode back).
    thesis = InstallationEnv(InstallationConfig(engine="c", observation="thesis"), mj_model=env.mj_model)
    _, _, (obs_thesis, _) = _observed_alike(env, thesis, fns[0], 1, 5)
    assert np.all(np.abs(obs_thesis.reshape(B, 39, 6)[..., :3]) < 1.0)  # nothing clipped


def test_tool_frame_reads_and_moves_in_the_tool_axes(env, fns):
    # frame="tool": the observation's relative positions are R_tool^T (p - p_tool), decoded back
    # to the same world poses as the world-frame env's, and a tool-frame twist a moves the arm
    # exactly as the world-frame twist R_tool a does.
    tool = InstallationEnv(InstallationConfig(engine="c", frame="tool"), mj_model=env.mj_model)
    reset, step = fns
    state, (obs_world, pos_w), (obs_tool, _) = _observed_alike(env, tool, reset, 2, 6)
    r_tool = np.asarray(state.data.site_xmat)[:, env._geo.tool_site]
    rel = pos_w[:, 1:] @ r_tool  # [B, 38, 3] in tool axes
    np.testing.assert_allclose(obs_tool.reshape(B, 39, 6)[:, 1:, :3],
                               np.tanh(rel / env.config.relative_scale), atol=1e-5)
    assert not np.allclose(obs_tool, obs_world, atol=1e-2)

    a_tool = np.array([0.3, -0.2, 0.5, 0.1, 0.0, -0.2], np.float32)
    a_world = np.concatenate([r_tool @ a_tool[:3], r_tool @ a_tool[3:]], axis=1).astype(np.float32)
    nxt_tool = jax.jit(jax.vmap(tool.step))(state, jnp.tile(jnp.asarray(a_tool), (B, 1)))
    nxt_world = step(state, jnp.asarray(a_world))
    moved = np.asarray(nxt_world.task.episode.q_cmd) - np.asarray(state.task.episode.q_cmd)
    assert np.all(np.abs(moved).max(axis=1) > 1e-3)  # the arm does move
    np.testing.assert_allclose(np.asarray(nxt_tool.task.episode.q_cmd),
                               np.asarray(nxt_world.task.episode.q_cmd), atol=1e-5)
    np.testing.assert_allclose(np.asarray(nxt_tool.data.qpos), np.asarray(nxt_world.data.qpos), atol=1e-5)


def test_step_scopes_name_the_blocks_of_the_step(env, fns):
    # STEP_SCOPES (what benchmarks/env_profile.py --trace splits the step by) are the step's
    # named scopes: each appears in the lowered step's debug locations.
    reset, step = fns
    state = reset(_keys(), _curricula(ramp={}))
    text = step.lower(state, jnp.zeros((B, 6))).as_text(debug_info=True)
    for scope in STEP_SCOPES:
        assert f"/{scope}/" in text or f"({scope})/" in text, scope


def test_bad_inputs_raise(env):
    with pytest.raises(ValueError, match="curriculum must have shape"):
        env.reset(jax.random.PRNGKey(0), jnp.zeros(10))
    with pytest.raises(ValueError, match="observation must be one of"):
        InstallationConfig(observation="raw")
    with pytest.raises(ValueError, match="frame must be one of"):
        InstallationConfig(frame="base")
    with pytest.raises(ValueError, match="relative_scale"):
        InstallationConfig(relative_scale=0.0)
    with pytest.raises(ValueError, match="reward must be one of"):
        InstallationConfig(reward="r4")
    with pytest.raises(ValueError, match="shaping_target must be one of"):
        InstallationConfig(shaping_target="closest")
    with pytest.raises(ValueError, match="substeps"):
        InstallationConfig(substeps=0)
    with pytest.raises(ValueError, match="scripted_turn must be in"):
        InstallationConfig(scripted_turn=-0.1)
    with pytest.raises(ValueError, match=r"ur1_setback must lie in 0-0.2 m"):
        InstallationConfig(ur1_setback=-0.05)  # at config time, before any scene is built
    with pytest.raises(ValueError, match="ur1_setback moves UR5e-1 in the generated scene"):
        InstallationConfig(ur1_setback=0.1, scene="my_station.xml")


# ---------------------------------------------------------------------------------------------
# done causes from constructed states


def test_success_by_touching_slowly(env, fns):
    # Ramp with tool_x = 0: the cup is at the room-side face, its centre 17 mm above the face
    # centre (cup radius + the 5 mm side_cup_margin above the sill, the face 16 mm high), i.e.
    # 9 mm above the top face, whose room-side connector row lies 5.5 mm in from the edge
    # (3 rows over 22 mm): sqrt(9^2 + 5.5^2) = 10.5 mm < 15 mm -> success at the first step,
    # with zero action (no crash: the tool does not move).
    reset, step = fns
    state = reset(_keys(), _curricula(ramp={"tool_x": 0.0}))
    (nxt,) = _run(step, state, np.zeros(6), 1)
    np.testing.assert_array_equal(np.asarray(nxt.done), 1)
    np.testing.assert_array_equal(np.asarray(nxt.metrics["success"]), 1)
    np.testing.assert_array_equal(np.asarray(nxt.metrics["success_ramp"]), 1)
    np.testing.assert_array_equal(np.asarray(nxt.metrics["failure_cause"]), FailureCause.NONE)
    assert np.all(np.asarray(nxt.info["truncation"]) == 0)
    # R3 on success, recomputed from the terminal observation info["next_obs"] (the returned
    # state is already the next episode), decoded by env.decode_observation (tested above).
    # D_cs = |c_m - s| = |rel_c_m - rel_s|, R2 = 2 * 100 * (1 - D_cs / 0.5) + r_t with
    # r_t = 2 - (1 - e^(-d/0.1)) - (1 - e^(-angle/1)), R3 = R2 + (1 - 0) (zero speed) - 0 (a
    # zero twist gives dq = 0 exactly).
    from mjxassembly import spatial

    pos, rot = env.decode_observation(np.asarray(nxt.info["next_obs"]))
    # The shaping terms are those of the connector m with the best r_t (shaping_target "best").
    for b in range(B):
        rel = pos[b]
        dist = np.linalg.norm(rel[10:], axis=1)
        angle = np.arccos(np.clip(-rot[b, 10:, 2, 2], -1, 1))
        rt = 2 - (1 - np.exp(-dist / 0.1)) - (1 - np.exp(-angle / 1.0))
        m = int(np.argmax(rt))
        d_cs = np.linalg.norm(rel[10 + m] - rel[9])
        assert dist.min() < 0.015
        assert float(nxt.reward[b]) == pytest.approx(200 * (1 - d_cs / 0.5) + rt[m] + 1.0, abs=2e-3)


def _press_on_hinge_track(env, state, depth):
    """UR5e-1 put (qpos and servo targets) with the cup ``depth`` m into the hinge track's rail
    top, at its reference point (the rail top's centre)."""
    h = 1
    hp, hr = env._hardware_pose(jnp.int32(h), 0.0)
    pos, rot = env._tool_pose(jnp.int32(h), hp, hr, jnp.array([0.0, -depth, 0.0]), jnp.zeros(3))
    q, ok, _ = jax.jit(lambda q0: kinematics.solve_ik(env.chain1, q0, pos, rot))(jnp.asarray(env._seeds1[h]))
    assert bool(ok)
    geo = env._geo
    qpos = state.data.qpos.at[:, geo.ur1_qpos].set(q)
    q_cmd = state.task.episode.q_cmd.at[:, :6].set(q)
    return state.replace(data=state.data.replace(qpos=qpos, qvel=jnp.zeros_like(state.data.qvel)),
                         task=state.task.replace(episode=state.task.episode.replace(q_cmd=q_cmd))), pos


def test_cup_crash_beats_success_and_slow_touch_succeeds(env, fns):
    # The cup 2 mm into the rail top, i.e. touching, and within 15 mm of the rail connectors.
    # Crash: the previous tool position 10 mm higher, so the tool moved at 0.010 / 0.032 =
    # 0.31 m/s > 0.05 m/s when it touched -> CUP_CRASH, which takes precedence over success.
    reset, step = fns
    state = reset(_keys(), _curricula(hinge_track={}))
    pressed, pos = _press_on_hinge_track(env, state, 0.002)
    ep = pressed.task.episode
    fast = pressed.replace(task=pressed.task.replace(episode=ep.replace(
        tool_pos=jnp.tile(pos + jnp.array([0.0, 0.0, 0.010]), (B, 1)))))
    (nxt,) = _run(step, fast, np.zeros(6), 1)
    np.testing.assert_array_equal(np.asarray(nxt.metrics["failure_cause"]), FailureCause.CUP_CRASH)
    np.testing.assert_array_equal(np.asarray(nxt.metrics["success"]), 0)
    # Slow: the previous position is the current one (speed ~0): touching is fine -> success
    slow = pressed.replace(task=pressed.task.replace(episode=ep.replace(tool_pos=jnp.tile(pos, (B, 1)))))
    (nxt,) = _run(step, slow, np.zeros(6), 1)
    np.testing.assert_array_equal(np.asarray(nxt.metrics["success"]), 1)
    np.testing.assert_array_equal(np.asarray(nxt.metrics["success_hinge_track"]), 1)


def test_collision_with_the_frame(env, fns):
    # Ramp, straight down at full speed from beside it: the cup or a link hits the sill.
    reset, step = fns
    state = reset(_keys(), _curricula(ramp={"tool_x": 0.03}))
    states = _run(step, state, [0, 0, -1.0, 0, 0, 0], 20)
    first = _first_done(states)
    assert all(f is not None and f[1] == FailureCause.COLLISION for f in first), first
    # metrics["collision_pairs"] names what touched: UR5e-1 or its cup against the world
    # (frame, sill), never UR5e-2 (which stays at its screw point), and is 0 on other steps
    from mjxassembly.envs.installation import COLLISION_PAIRS

    world = sum(2 ** k for k, (_, b) in enumerate(COLLISION_PAIRS) if b == "world")
    for b, (i, _, _) in enumerate(first):
        bits = int(states[i].metrics["collision_pairs"][b])
        assert bits and not bits & ~world, (b, bits)
        assert all(int(s.metrics["collision_pairs"][b]) == 0 for s in states[:i])


def test_no_ik_at_a_singular_configuration(env, fns):
    # UR5e-1 put (qpos and servo targets) into the "candle" pose: elbow 0 and wrist_2 0 make
    # the Jacobian singular, so the velocity IK fails at the first step.
    reset, step = fns
    state = reset(_keys(), _curricula(hinge_track={}))
    candle = jnp.array([0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0])
    geo = env._geo
    qpos = state.data.qpos.at[:, geo.ur1_qpos].set(candle)
    q_cmd = state.task.episode.q_cmd.at[:, :6].set(candle)
    tool = jax.vmap(lambda q: kinematics.fk(env.chain1, q)[0])(jnp.tile(candle, (B, 1)))
    state = state.replace(
        data=state.data.replace(qpos=qpos, qvel=jnp.zeros_like(state.data.qvel)),
        task=state.task.replace(episode=state.task.episode.replace(q_cmd=q_cmd, tool_pos=tool)))
    (nxt,) = _run(step, state, np.zeros(6), 1)
    np.testing.assert_array_equal(np.asarray(nxt.metrics["failure_cause"]), FailureCause.NO_IK)
    np.testing.assert_array_equal(np.asarray(nxt.done), 1)
    # metrics["ik_failure"] says which arm failed and why: UR5e-1 singular, UR5e-2's LIN fine
    for value in np.asarray(nxt.metrics["ik_failure"]):
        ur1, ur2 = split_ik_failure(value)
        assert kinematics.IKFailure.SINGULAR in ur1 and ur2 == kinematics.IKFailure.NONE, (ur1, ur2)
    # ... and is 0 on transitions that do not end in NO_IK (the same starts, left as reset)
    (ok,) = _run(step, reset(_keys(), _curricula(hinge_track={})), np.zeros(6), 1)
    assert np.all(np.asarray(ok.metrics["failure_cause"]) != FailureCause.NO_IK)
    np.testing.assert_array_equal(np.asarray(ok.metrics["ik_failure"]), 0)
    assert split_ik_failure(1 + IK_ARM_SHIFT * 6) == (
        kinematics.IKFailure.SINGULAR, kinematics.IKFailure.JOINT_LIMIT | kinematics.IKFailure.OUT_OF_REACH)


def _sigma_min(chain, q):
    return float(np.linalg.svd(np.asarray(kinematics.fk_jacobian(chain, jnp.asarray(q))[2]),
                               compute_uv=False)[-1])


def test_starts_keep_clear_of_singularities(env, fns):
    # Task 1's last stage (rotated tool) draws starts near UR5e-1's wrist singularity: with the
    # bound lowered to the step's own 0.01, seeds 5 and 6 each start an env at sigma_min 0.016
    # (measured). With the default bound, no start of seeds 0-7 is under it, for either arm.
    from mjxassembly import curriculum as cgrls

    reset, _ = fns
    loose = InstallationEnv(InstallationConfig(engine="c", start_singular_value=0.01))
    tables = cgrls.compile_tables(cgrls.load("task1"), cgrls.CurriculumConfig(spare_stages=0))
    vec = jnp.tile(jnp.asarray(tables.vectors[-1, 0]), (B, 1))
    bound = env.config.start_singular_value
    loose_reset = jax.jit(jax.vmap(loose.reset))
    for seed in (5, 6):
        q = np.asarray(loose_reset(_keys(seed), vec).task.episode.q_cmd)
        assert 0.01 <= min(_sigma_min(env.chain1, q[b, :6]) for b in range(B)) < bound
    for seed in range(8):
        q = np.asarray(reset(_keys(seed), vec).task.episode.q_cmd)
        for b in range(B):
            assert _sigma_min(env.chain1, q[b, :6]) >= bound and _sigma_min(env.chain2, q[b, 6:]) >= bound
    # The check itself: a start turned towards the wrist singularity (wrist_2 -> 0) is
    # rejected once sigma_min drops under the bound, also above the step's own 0.01.
    q0 = q[0].copy()
    clear, clear_loose = jax.jit(env._clear_at_rest), jax.jit(loose._clear_at_rest)
    assert bool(clear(jnp.asarray(q0.reshape(2, 6))))
    lo, hi = 0.0, float(q0[4])  # bisect wrist_2 for sigma_min = 0.02
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _sigma_min(env.chain1, np.r_[q0[:4], mid, q0[5]]) < 0.02 else (lo, mid)
    near = q0.copy()
    near[4] = hi
    assert 0.015 < _sigma_min(env.chain1, near[:6]) < bound
    assert not bool(clear(jnp.asarray(near.reshape(2, 6))))
    assert bool(clear_loose(jnp.asarray(near.reshape(2, 6))))
    candle = np.array([0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0])
    assert not bool(clear_loose(jnp.asarray(np.stack([candle, q0[6:]]))))


def test_timeout_truncates_at_100_steps(env, fns):
    reset, step = fns
    state = reset(_keys(), _curricula(hinge_track={}))
    ep = state.task.episode
    state = state.replace(task=state.task.replace(episode=ep.replace(step=jnp.full((B,), 99, jnp.int32))))
    (nxt,) = _run(step, state, np.zeros(6), 1)
    np.testing.assert_array_equal(np.asarray(nxt.metrics["failure_cause"]), FailureCause.TIMEOUT)
    np.testing.assert_array_equal(np.asarray(nxt.info["truncation"]), 1)
    np.testing.assert_array_equal(np.asarray(nxt.metrics["episode_length"]), 100)
    # auto-reset: the returned state is a fresh episode at step 0
    np.testing.assert_array_equal(np.asarray(nxt.task.episode.step), 0)


def test_divergence_is_reset_and_flagged(env, fns):
    reset, step = fns
    state = reset(_keys(), _curricula(hinge_track={}))
    bad = state.data.qvel.at[0, 0].set(jnp.nan)
    state = state.replace(data=state.data.replace(qvel=bad))
    (nxt,) = _run(step, state, np.zeros(6), 1)
    assert float(nxt.metrics["diverged"][0]) == 1 and float(nxt.info["valid"][0]) == 0
    assert float(nxt.done[0]) == 1 and float(nxt.reward[0]) == 0
    assert int(nxt.metrics["failure_cause"][0]) == FailureCause.DIVERGED
    # the invalid transition's next_obs is the last valid observation; the new state is finite
    np.testing.assert_array_equal(np.asarray(nxt.info["next_obs"][0]), np.asarray(state.obs[0]))
    assert np.all(np.isfinite(np.asarray(nxt.data.qvel[0]))) and np.all(np.isfinite(np.asarray(nxt.obs)))
    # the other envs are untouched
    assert np.all(np.asarray(nxt.metrics["diverged"][1:]) == 0)


# ---------------------------------------------------------------------------------------------
# rewards on the env


def _rt_per_connector(env, state, b, hw):
    """Numpy r_t (Eq. 3-11) of every connector of hardware ``hw`` in env ``b`` of ``state``
    (thesis scales 0.1 m, 1 rad) and the distances."""
    geo = env._geo
    xpos, xmat = np.asarray(state.data.site_xpos), np.asarray(state.data.site_xmat)
    conn = geo.connector_sites[hw]
    dist = np.linalg.norm(xpos[b, conn] - xpos[b, geo.tool_site], axis=1)
    angle = np.arccos(np.clip(xmat[b, conn][:, :, 2] @ -xmat[b, geo.tool_site][:, 2], -1, 1))
    return 2 - (1 - np.exp(-dist / 0.1)) - (1 - np.exp(-angle / 1.0)), dist


def test_r3_running_reward_matches_the_formula(env, fns, variant):
    # Zero action on the default hinge track: no success or failure, so
    # R3 = r_t - normalize(max |dq|) with dq = 0, r_t = 2 - (1 - e^(-d/0.1)) - (1 - e^(-a/1))
    # (computed here in numpy) of the connector with the best r_t (shaping_target "best", the
    # default); with "nearest" (Eq. 3-9 as printed) that of the nearest connector.
    reset, step = fns
    state = reset(_keys(), _curricula(hinge_track={}))
    (nxt,) = _run(step, state, np.zeros(6), 1)
    assert np.all(np.asarray(nxt.done) == 0)
    reward_nearest = jax.vmap(lambda d, ep: variant._reward(
        variant._reward_terms(d, ep), jnp.bool_(False), jnp.bool_(False), jnp.int32(1),
        jnp.zeros(6), jnp.zeros(6)))(nxt.data, nxt.task.episode)
    for b in range(B):
        rt, dist = _rt_per_connector(env, nxt, b, 1)
        assert float(nxt.reward[b]) == pytest.approx(rt.max(), abs=1e-4)
        assert float(reward_nearest[b]) == pytest.approx(rt[np.argmin(dist)], abs=1e-4)


def test_singularity_penalty_values_and_config_checks():
    # InstallationConfig.singularity_penalty: w clip(1 - sigma_min / onset, 0, 1)
    assert task.singularity_penalty(0.03, 0.06, 1.0) == pytest.approx(0.5)
    assert task.singularity_penalty(0.07, 0.06, 1.0) == 0.0
    assert task.singularity_penalty(0.0, 0.06, 2.0) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="singularity_penalty"):
        InstallationConfig(singularity_penalty=-1.0)
    with pytest.raises(ValueError, match="ur1_setback moves UR5e-1 in the generated scene"):
        InstallationConfig(ur1_setback=0.1, scene="scenes/installation.xml")
    with pytest.raises(ValueError, match="singularity_onset"):
        InstallationConfig(singularity_onset=0.005)


def test_approach_penalty_values_and_config_checks():
    # InstallationConfig.approach_penalty: w clip(1 - d / onset, 0, 1)
    # clip((v - safe) / (crash - safe), 0, 1), here onset 0.05 m, safe 0.025 m/s, crash 0.05 m/s
    pen = lambda d, v, w=2.0: float(task.approach_penalty(d, v, 0.05, 0.025, 0.05, w))  # noqa: E731
    assert pen(0.025, 0.0375) == pytest.approx(2.0 * 0.5 * 0.5)  # midway in both
    assert pen(0.01, 0.03) == pytest.approx(2.0 * 0.8 * 0.2)
    assert pen(0.0, 0.05) == pytest.approx(2.0)  # at the connector at the crash speed
    assert pen(0.0, 0.3) == pytest.approx(2.0)  # faster: no more than the weight
    assert pen(0.025, 0.2) == pytest.approx(1.0)
    assert pen(0.06, 0.2) == 0.0  # outside the onset
    assert pen(0.05, 0.2) == 0.0  # at it
    assert pen(0.01, 0.02) == 0.0  # below the safe speed
    assert pen(0.01, 0.025) == 0.0  # at it
    assert pen(0.025, 0.0375, 0.0) == 0.0
    assert jax.jit(task.approach_penalty)(0.025, 0.0375, 0.05, 0.025, 0.05, 2.0) == pytest.approx(0.5)
    defaults = InstallationConfig()
    assert (defaults.approach_penalty, defaults.approach_onset, defaults.approach_safe_speed) == \
        (0.0, 0.05, 0.025)
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="approach_penalty must be a number >= 0"):
            InstallationConfig(approach_penalty=bad)
    for bad in (0.0, -0.01, math.nan):
        with pytest.raises(ValueError, match="approach_onset must be a positive number"):
            InstallationConfig(approach_onset=bad)
    for bad in (0.0, -0.01, 0.05, 0.06):  # 0.05: the default crash_speed itself
        with pytest.raises(ValueError, match="approach_safe_speed must be > 0 and below crash_speed"):
            InstallationConfig(approach_safe_speed=bad)
    assert InstallationConfig(approach_safe_speed=0.06, crash_speed=0.1).approach_safe_speed == 0.06


def test_singularity_and_approach_penalties_are_subtracted_from_the_reward(env, fns):
    # Both penalties on in one env (one compile): the reward is the plain env's minus
    # singularity_penalty(sigma_min) minus approach_penalty(d, v), computed here in numpy:
    # sigma_min of UR5e-1's Jacobian at its new servo target, d the tool's distance to the
    # nearest connector of the episode's hardware after the step, v the tool's speed over the
    # step. The singularity onset is raised to 1 m so the starts (sigma_min about 0.1-0.3) are
    # inside it (at the default 0.06 they are not); the default hinge-track start is 32 mm from
    # a connector, inside the default approach onset (50 mm), and the first step of a full-speed
    # action moves the tool at about 0.035 m/s (the servos lag the commanded 0.15), so the safe
    # speed is lowered to 2 mm/s to put it inside the ramp. Zero action: v = 0, no approach term.
    reset, step = fns
    safe = 0.002
    penalised = InstallationEnv(dataclasses.replace(env.config, singularity_penalty=2.0,
                                                    singularity_onset=1.0, approach_penalty=3.0,
                                                    approach_safe_speed=safe))
    cfg, geo = penalised.config, env._geo
    pen_step = jax.jit(jax.vmap(penalised.step))
    state = reset(_keys(), _curricula(hinge_track={}))
    p0 = np.asarray(state.task.episode.tool_pos, np.float64)
    hw = np.asarray(state.task.episode.hardware)
    for action, moving in ((np.zeros(6), False), (np.array([0, 0, -1.0, 0, 0, 0]), True)):
        actions = jnp.tile(jnp.asarray(action, jnp.float32), (B, 1))
        plain, pen = step(state, actions), pen_step(state, actions)
        assert np.all(np.asarray(plain.done) == 0) and np.all(np.asarray(pen.done) == 0)
        q = np.asarray(plain.task.episode.q_cmd)  # the new servo targets (no reset: not done)
        xpos = np.asarray(plain.data.site_xpos, np.float64)
        for b in range(B):
            sigma = _sigma_min(env.chain1, q[b, :6])
            assert 0.05 < sigma < 1.0
            d = np.min(np.linalg.norm(xpos[b, geo.connector_sites[hw[b]]] - xpos[b, geo.tool_site], axis=1))
            v = np.linalg.norm(xpos[b, geo.tool_site] - p0[b]) / env.dt
            ramp = (v - safe) / (cfg.crash_speed - safe)
            if moving:  # inside both ramps, so a wrong slope or onset shows
                assert 0.01 < d < cfg.approach_onset and 0.1 < ramp < 0.9, (d, v)
            else:
                assert v == 0.0
            approach = 3.0 * np.clip(1 - d / cfg.approach_onset, 0, 1) * np.clip(ramp, 0, 1)
            assert approach > 0.1 if moving else approach == 0.0
            assert float(plain.reward[b] - pen.reward[b]) == pytest.approx(
                2.0 * (1 - sigma) + approach, abs=1e-4)


def test_limit_speed_scales_only_fast_velocities_inside_the_onset():
    # InstallationConfig.approach_speed_limit: |v| = 5 capped to 1 inside the onset, direction kept
    np.testing.assert_allclose(task.limit_speed(jnp.array([3.0, 4.0, 0.0]), 0.02, 0.05, 1.0),
                               [0.6, 0.8, 0.0], rtol=1e-6)
    np.testing.assert_allclose(task.limit_speed(jnp.array([3.0, 4.0, 0.0]), 0.05, 0.05, 1.0),
                               [3.0, 4.0, 0.0])  # at the onset: outside
    np.testing.assert_allclose(task.limit_speed(jnp.array([0.3, 0.4, 0.0]), 0.0, 0.05, 1.0),
                               [0.3, 0.4, 0.0])  # slower than the cap
    assert np.all(np.isfinite(task.limit_speed(jnp.zeros(3), 0.0, 0.05, 1.0)))
    assert InstallationConfig().approach_speed_limit == 0.0  # off: the thesis
    assert InstallationConfig().approach_angular_limit == 0.0
    for bad in (-0.01, math.nan):
        with pytest.raises(ValueError, match="approach_speed_limit must be a number >= 0"):
            InstallationConfig(approach_speed_limit=bad)
        with pytest.raises(ValueError, match="approach_angular_limit must be a number >= 0"):
            InstallationConfig(approach_angular_limit=bad)


def test_approach_speed_limit_caps_the_commanded_tool_speed_near_the_hardware(env, fns):
    # The hinge-track starts are about 32 mm from a connector: inside the default 50 mm onset,
    # outside a 20 mm one. A full-speed action (0.15 m/s per axis, 0.26 m/s in all; 0.8 rad/s
    # about y) is commanded at the caps inside the onset, as it is without them outside it; the
    # commanded motion is read as fk(q_cmd) against fk(q) of UR5e-1 over one control step
    # (velocity IK, Eq. 3-8): the displacement and the rotation angle.
    reset, _ = fns
    state = reset(_keys(), _curricula(hinge_track={}))
    d = np.asarray(jax.vmap(env.connector_distance)(state))
    assert np.all((0.02 < d) & (d < 0.05)), d
    limit, angular_limit = 0.01, 0.05
    action = jnp.tile(jnp.array([1.0, -1.0, -1.0, 0.0, 1.0, 0.0], jnp.float32), (B, 1))

    def commanded(cfg_env):  # linear (m/s) and angular (rad/s) speed, linear direction
        q_cmd = jax.jit(jax.vmap(cfg_env._controls))(state, action).q_cmd
        q = state.task.episode.q_cmd
        fk = jax.vmap(lambda q6: kinematics.fk(env.chain1, q6))
        (p0, r0), (p1, r1) = fk(q[:, :6]), fk(q_cmd[:, :6])
        delta = np.asarray(p1 - p0, np.float64)
        cos_turn = (np.trace(np.einsum("bji,bjk->bik", np.asarray(r0), np.asarray(r1)), axis1=1, axis2=2) - 1) / 2
        turn = np.arccos(np.clip(cos_turn, -1, 1)) / env.dt
        return np.linalg.norm(delta, axis=1) / env.dt, turn, delta

    free, free_turn, free_dir = commanded(env)
    capped, capped_turn, capped_dir = commanded(InstallationEnv(dataclasses.replace(
        env.config, approach_speed_limit=limit, approach_angular_limit=angular_limit)))
    outside, outside_turn, _ = commanded(InstallationEnv(dataclasses.replace(
        env.config, approach_speed_limit=limit, approach_angular_limit=angular_limit,
        approach_onset=0.02)))
    assert np.all(free > 0.2) and np.all(free_turn > 0.7), (free, free_turn)
    np.testing.assert_allclose(capped, limit, rtol=0.05)
    np.testing.assert_allclose(capped_turn, angular_limit, rtol=0.05)
    cos = np.sum(free_dir * capped_dir, 1) / np.linalg.norm(free_dir, axis=1) / np.linalg.norm(capped_dir, axis=1)
    assert np.all(cos > 0.99), cos  # the direction is kept
    np.testing.assert_allclose(outside, free, rtol=1e-5)
    np.testing.assert_allclose(outside_turn, free_turn, rtol=1e-5)


def test_best_shaping_target_keeps_r3_rising_towards_the_connector(env, fns):
    # Sec. 4.1's fixed setting: the tool 0.06 / 0.03 m from the ramp, four connectors on two
    # faces of an edge equally near. Eq. 3-9's nearest connector switches to one 90 deg from
    # the cup axis within the first step towards the aligned one, and its r_t drops by ~0.8;
    # the best-connector r_t (the env's reward) keeps rising as the tool closes in.
    reset, step = fns
    state = reset(_keys(1), _curricula(ramp={"tool_x": 0.06, "tool_y": 0.03, "tool_z": 0.0}))
    geo = env._geo
    rt0, _ = _rt_per_connector(env, state, 0, 0)
    target = geo.connector_sites[0][int(np.argmax(rt0))]
    rewards, nearest_rt = [], []
    for _ in range(8):
        xpos = np.asarray(state.data.site_xpos)
        v = xpos[:, target] - xpos[:, geo.tool_site]
        lin = 0.3 * v / np.linalg.norm(v, axis=1, keepdims=True)
        action = np.concatenate([lin, np.zeros((B, 3))], 1)
        state = step(state, jnp.asarray(action, jnp.float32))
        assert np.all(np.asarray(state.done) == 0)
        rewards.append(np.asarray(state.reward))
        rt = [_rt_per_connector(env, state, b, 0) for b in range(B)]
        nearest_rt.append([r[np.argmin(d)] for r, d in rt])
    rewards, nearest_rt = np.array(rewards), np.array(nearest_rt)
    assert np.all(np.diff(rewards[1:], axis=0) > 0), rewards  # rising after the first step
    # R3 = r_t - the motion term (about 0.03 a step at this speed): within it of the start.
    assert np.all(rewards[-1] > rt0.max() - 0.05), rewards
    assert np.all(nearest_rt[-1] < rt0.max() - 0.5), nearest_rt  # the printed Eq. 3-9's drop


@pytest.mark.parametrize("ramp", [{"tool_x": 0.06, "tool_y": 0.03, "tool_z": 0.0}, {}],
                         ids=["fixed_setting", "default_start"])
def test_scripted_action_reaches_the_nearest_connector(env, fns, ramp):
    # InstallationEnv.scripted_action (the exploration of SACConfig.scripted_fraction) without
    # its noise succeeds from Sec. 4.1's fixed setting (nearest connector on the ramp's top face:
    # a straight line) and from the default start 30 mm in front of the ramp (nearest on the
    # front face: aimed 20 mm above it). Aimed at the front connector itself, the 40 mm cup hit
    # the sill in every episode (measured: 672 of 672 from stage 1's starts).
    reset, step = fns
    act = jax.jit(jax.vmap(lambda s, k: env.scripted_action(s, k, noise=0.0)))
    state = reset(_keys(1), _curricula(ramp=ramp))
    states = []
    for t in range(60):
        state = step(state, act(state, _keys(t)))
        states.append(state)
    for first in _first_done(states):
        assert first is not None and first[2] == 1.0, _first_done(states)
    # the noise is per entry, within [-1, 1]
    noisy = jax.jit(jax.vmap(env.scripted_action))(state, _keys(2))
    assert np.all(np.abs(np.asarray(noisy)) <= 1.0)
    assert not np.allclose(np.asarray(noisy), np.asarray(act(state, _keys(2))))


def test_scripted_action_turns_the_tool_back_to_its_nominal_orientation(env, fns):
    # A start 100 mm out from the ramp, rotated by Ry 0.5, Rz -0.6 rad (about 44 deg from the
    # nominal orientation, the one a start without rotation has). Without noise the scripted
    # action's angular part turns the tool back at full speed (config.scripted_turn = 0.35 rad
    # < the error): it commands max_angular_speed x dt = 0.8 x 0.032 = 0.0256 rad a control
    # step. The control, scripted_turn = 0 from the same start, has a zero angular part and the
    # same linear one; its tool still drifts a little (measured 0.020 rad in 5 steps, the arm
    # settling), so the turn is measured against it.
    reset, step = fns
    still = InstallationEnv(dataclasses.replace(env.config, scripted_turn=0.0))
    nominal = np.asarray(reset(_keys(4), _curricula(ramp={"tool_x": 0.1})).data.site_xmat[:, env._geo.tool_site])
    start = reset(_keys(4), _curricula(ramp={"tool_x": 0.1, "tool_ry": 0.5, "tool_rz": -0.6}))
    assert np.all(np.asarray(start.task.episode.rejections) == 0)

    def error(s):  # geodesic angle to the nominal orientation [B]
        r = np.asarray(s.data.site_xmat[:, env._geo.tool_site])
        cos = (np.trace(nominal @ np.swapaxes(r, 1, 2), axis1=1, axis2=2) - 1) / 2
        return np.arccos(np.clip(cos, -1.0, 1.0))

    def rollout(e):  # errors after 0..5 steps [6, B], and the first action
        act = jax.jit(jax.vmap(lambda s, k: e.scripted_action(s, k, noise=0.0)))
        state, errors, first = start, [error(start)], np.asarray(act(start, _keys(0)))
        for t in range(5):
            state = step(state, act(state, _keys(t)))
            assert np.all(np.asarray(state.done) == 0)
            errors.append(error(state))
        return np.array(errors), first

    turned, a = rollout(env)
    drift, a0 = rollout(still)
    assert np.all(turned[0] > 0.6), turned[0]
    np.testing.assert_allclose(np.linalg.norm(a[:, 3:], axis=1), 1.0, rtol=1e-5)  # full speed
    assert np.all(a0[:, 3:] == 0.0)
    np.testing.assert_allclose(a0[:, :3], a[:, :3], atol=1e-6)
    commanded = env.config.max_angular_speed * env.dt
    # per step, beyond the control's drift: the servos lag the command in the first step and
    # catch up after (measured 0.018, 0.028, 0.030, 0.030, 0.030 rad)
    per_step = -np.diff(turned - drift, axis=0)  # [5, B]
    assert np.all((per_step > 0.6 * commanded) & (per_step < 1.3 * commanded)), per_step
    np.testing.assert_allclose((turned - drift)[0] - (turned - drift)[-1], 5 * commanded, rtol=0.15)
    assert np.all(np.abs(drift[0] - drift[-1]) < 0.25 * (turned[0] - turned[-1]))


# ---------------------------------------------------------------------------------------------
# determinism, scan vs loop, auto-reset


@pytest.fixture(scope="module")
def rollout(env):
    def run(state, keys):
        def body(s, k):
            a = jax.random.uniform(k, (s.done.shape[0], 6), minval=-1.0, maxval=1.0)  # any batch
            s = jax.vmap(env.step)(s, a)
            return s, (s.obs, s.reward, s.done, s.info["next_obs"], s.metrics["failure_cause"])
        return jax.lax.scan(body, state, keys)
    return jax.jit(run)


def test_scan_equals_python_loop_and_is_deterministic(env, fns, rollout):
    reset, step = fns
    state0 = reset(_keys(3), jnp.tile(jnp.asarray(task.default_curriculum()), (B, 1)))
    keys = jax.random.split(jax.random.PRNGKey(7), 30)
    _, (obs_scan, rew_scan, done_scan, _, _) = rollout(state0, keys)
    _, (obs_again, rew_again, _, _, _) = rollout(state0, keys)
    np.testing.assert_array_equal(np.asarray(obs_scan), np.asarray(obs_again))
    np.testing.assert_array_equal(np.asarray(rew_scan), np.asarray(rew_again))
    s = state0
    for t in range(30):
        a = jax.random.uniform(keys[t], (B, 6), minval=-1.0, maxval=1.0)
        s = step(s, a)
        np.testing.assert_allclose(np.asarray(s.obs), np.asarray(obs_scan[t]), atol=1e-5)
        np.testing.assert_allclose(np.asarray(s.reward), np.asarray(rew_scan[t]), atol=1e-4)
    assert np.asarray(done_scan).sum() > 0  # random actions end episodes: auto-reset exercised


def test_1000_random_episodes_without_nan(env, fns, rollout):
    # at batch 32 (its own compile of the reset and the scan): an env step costs 1.0 ms here
    # against 2.3 ms at batch 4, and the soak needs about 60k env steps
    reset, _ = fns
    soak = 32
    state = reset(_keys(11, soak), jnp.tile(jnp.asarray(task.default_curriculum()), (soak, 1)))
    episodes, chunk = 0, 0
    causes = np.zeros(len(FailureCause) + 1, int)
    while episodes < 1000:
        keys = jax.random.split(jax.random.PRNGKey(100 + chunk), 30)
        state, (obs, rew, done, next_obs, cause) = rollout(state, keys)
        obs, rew, done, next_obs = map(np.asarray, (obs, rew, done, next_obs))
        assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew)) and np.all(np.isfinite(next_obs))
        assert np.all(np.abs(obs) <= 1.0) and np.all(np.abs(next_obs) <= 1.0)
        episodes += int(done.sum())
        np.add.at(causes, np.asarray(cause)[done > 0].astype(int), 1)
        chunk += 1
        assert chunk < 100, f"only {episodes} episodes after {chunk * 30} steps of {soak} envs"
    assert causes[FailureCause.DIVERGED] == 0, causes


def test_auto_reset_draws_fresh_starts(env, fns, rollout):
    reset, _ = fns
    state = reset(_keys(5), jnp.tile(jnp.asarray(task.make_curriculum(
        (0, 1, 0), hinge_track={"tool_x": (-0.03, 0.03, 0.01)})), (B, 1)))
    starts = set()
    for chunk in range(3):
        state, (obs, _, done, _, _) = rollout(state, jax.random.split(jax.random.PRNGKey(chunk), 30))
        obs, done = np.asarray(obs), np.asarray(done)
        for t, b in zip(*np.nonzero(done)):
            starts.add(round(float(obs[t, b, 0]), 4))  # tool x of the new episode's start
    # 7 grid values of tool_x: a cached start would give one value only
    assert len(starts) >= 3, starts


def test_fused_draw_check_equals_separate_forward(env, fns):
    # The module env checks its drawn-ahead starts with a separate forward pass (C engine
    # default); fused, the check is the first of 16 + 1 single substeps. Same transition, same
    # draws and the same checked start (float32 round trips between the C engine's substeps:
    # agreement to 1e-4, not bitwise).
    fused = InstallationEnv(InstallationConfig(engine="c", fuse_draw_check=True), mj_model=env.mj_model)
    assert fused._fuse_draw_check and not env._fuse_draw_check
    reset, step = fns
    state = reset(_keys(4), jnp.tile(jnp.asarray(task.default_curriculum()), (B, 1)))
    # an empty pending slot, so this step's checked draw becomes the pending start
    state = state.replace(task=state.task.replace(pending_fresh=jnp.zeros(B, bool)))
    action = jax.random.uniform(jax.random.PRNGKey(3), (B, 6), minval=-1.0, maxval=1.0)
    a, b = step(state, action), jax.jit(jax.vmap(fused.step))(state, action)
    assert np.all(np.asarray(b.task.pending_fresh))  # first-stage draws: valid at once
    for x, y in ((a.obs, b.obs), (a.reward, b.reward), (a.data.qpos, b.data.qpos),
                 (a.task.pending.data.site_xpos, b.task.pending.data.site_xpos),
                 (a.task.draws.q, b.task.draws.q)):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=1e-4)
    np.testing.assert_array_equal(np.asarray(a.done), np.asarray(b.done))
    np.testing.assert_array_equal(np.asarray(a.data.contacts), np.asarray(b.data.contacts))
    np.testing.assert_array_equal(np.asarray(a.task.pending.data.contacts), np.asarray(b.task.pending.data.contacts))
    np.testing.assert_array_equal(np.asarray(a.task.pending_fresh), np.asarray(b.task.pending_fresh))
    # the pending start is the draw's configuration itself (not one substep later), at rest
    np.testing.assert_array_equal(np.asarray(b.task.pending.data.qvel), 0.0)
    np.testing.assert_array_equal(np.asarray(b.task.pending.data.time), 0.0)


# ---------------------------------------------------------------------------------------------
# MJX engine and Gymnasium


def test_mjx_engine_matches_c(env, fns):
    # The PhysicsState is engine-independent, so one C-engine reset state is stepped by both
    # engines (the MJX step compiles once, at batch 2; its draw-ahead reset runs mjx.forward).
    mjx_env = InstallationEnv(InstallationConfig(engine="mjx"), mj_model=env.mj_model)
    reset, step = fns
    state = reset(_keys(2), jnp.tile(jnp.asarray(task.default_curriculum()), (B, 1)))
    pair = jax.tree.map(lambda x: x[:2], state)
    action = jnp.array([[0.5, -0.2, 0.3, 0.1, 0.0, -0.1], [-0.3, 0.4, -0.2, 0.0, 0.2, 0.1]])
    s_mjx = jax.jit(jax.vmap(mjx_env.step))(pair, action)
    s_c = step(state, jnp.concatenate([action, action]))
    np.testing.assert_allclose(np.asarray(s_mjx.obs), np.asarray(s_c.obs[:2]), atol=2e-3)
    np.testing.assert_allclose(np.asarray(s_mjx.info["next_obs"]), np.asarray(s_c.info["next_obs"][:2]), atol=2e-3)
    np.testing.assert_allclose(np.asarray(s_mjx.reward), np.asarray(s_c.reward[:2]), atol=2e-3)
    np.testing.assert_array_equal(np.asarray(s_mjx.done), np.asarray(s_c.done[:2]))


def test_gymnasium_checker(env):
    from gymnasium.utils.env_checker import check_env

    genv = make_gymnasium_env(InstallationConfig(engine="c"), mj_model=env.mj_model)
    check_env(genv, skip_render_check=True)
    obs, _ = genv.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == (234,)
    obs, reward, terminated, truncated, info = genv.step(genv.action_space.sample())
    assert isinstance(reward, float) and "success" in info


# ---------------------------------------------------------------------------------------------
# pick-and-place phase (Sec. 3.1.5, Fig. 13) and rendering


def test_pick_and_place_trajectory_carries_the_hardware(env):
    from mjxassembly import render

    traj = render.pick_and_place_trajectory(env, ["ramp"], ptp_steps=6, lin_steps=4)
    assert traj.ok
    assert traj.phases == ("start", "ramp: PTP above storage", "ramp: LIN down to grip", "ramp: LIN up",
                           "ramp: PTP above final pose", "ramp: LIN down to place",
                           "ramp: release, LIN up", "PTP to park")
    geo = env._geo
    k = geo.hw_mocap[0]
    np.testing.assert_allclose(traj.mocap_pos[0, k], geo.storage_pos[0])  # starts in storage
    np.testing.assert_allclose(traj.mocap_pos[-1, k], geo.final_pos[0], atol=1e-9)  # ends installed
    # the other hardware stay in storage
    np.testing.assert_allclose(traj.mocap_pos[-1, geo.hw_mocap[1]], geo.storage_pos[1])
    # while carried, the part keeps its pose relative to the tool; at release it is within
    # the IK tolerance of its final pose (the LIN ends at the handling point of that pose)
    place = traj.phases.index("ramp: LIN down to place")
    last_carried = np.nonzero(traj.phase == place)[0][-1]
    np.testing.assert_allclose(traj.mocap_pos[last_carried, k], geo.final_pos[0], atol=2e-3)
    # the tool is at the handling point when it grips (end of the LIN down)
    grip = np.nonzero(traj.phase == traj.phases.index("ramp: LIN down to grip"))[0][-1]
    q1 = jnp.asarray(traj.qpos[grip, geo.ur1_qpos], jnp.float32)
    tool = np.asarray(kinematics.fk(env.chain1, q1)[0])
    hp = geo.storage_pos[0]
    from mjxassembly import spatial
    hr = np.asarray(spatial.quat_to_mat(jnp.asarray(geo.storage_quat[0], jnp.float32)))
    np.testing.assert_allclose(tool, hp + hr @ geo.approach_local[0], atol=2e-3)
    with pytest.raises(ValueError, match="unknown hardware"):
        render.pick_and_place_trajectory(env, ["window"])


def test_pick_and_place_solves_a_ptp_target_from_the_seeds_when_the_local_solve_folds():
    # With UR5e-1 0.15 m further back the solve from the park pose towards the ramp's storage
    # grip folds the elbow into its limit (pos error 0.39 m); the fallback seeds find it.
    from mjxassembly import render

    far = InstallationEnv(InstallationConfig(engine="c", ur1_setback=0.15))
    traj = render.pick_and_place_trajectory(far, ["ramp"], ptp_steps=4, lin_steps=4)
    assert traj.ok
    np.testing.assert_allclose(traj.mocap_pos[-1, far._geo.hw_mocap[0]], far._geo.final_pos[0], atol=1e-9)


def test_render_cli_checks_the_setback(capsys):
    from mjxassembly import render

    for argv, message in ((["pickplace", "--out", "x.gif", "--ur1-setback", "0.3"],
                           "ur1_setback must lie in 0-0.2 m"),
                          (["rollout", "--run", "r", "--out", "x.gif", "--ur1-setback", "0.1"],
                           "--ur1-setback goes without --run")):
        with pytest.raises(SystemExit):
            render.main(argv)
        assert message in capsys.readouterr().err


def test_render_video_with_osmesa(tmp_path):
    # Rendering needs OpenGL; run it in a fresh process with MUJOCO_GL=osmesa (set before
    # MuJoCo is imported). Skipped when no GL library is installed here.
    import ctypes.util
    import os
    import subprocess
    import sys

    if ctypes.util.find_library("OSMesa") is None:
        pytest.skip("no OSMesa library here (libOSMesa)")
    code = (
        "import numpy as np\n"
        "from mjxassembly import render, scene\n"
        "m = scene.load_installation()\n"
        "r = render.SceneRenderer(m, 64, 48)\n"
        "import mujoco\n"
        "d = mujoco.MjData(m); mujoco.mj_resetDataKeyframe(m, d, 0)\n"
        "frames = [r.frame_at(d.qpos, d.mocap_pos, d.mocap_quat) for _ in range(2)]\n"
        "assert frames[0].shape == (48, 64, 3) and frames[0].std() > 0\n"
        f"render.write_video(frames, {str(tmp_path / 'v.gif')!r}, fps=10)\n"
    )
    env_vars = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    res = subprocess.run([sys.executable, "-c", code], env=env_vars, capture_output=True, text=True, timeout=300)
    if res.returncode != 0 and "OpenGL context" in res.stderr:
        pytest.skip("no OpenGL (osmesa) here: " + res.stderr.strip().splitlines()[-1])
    assert res.returncode == 0, res.stderr[-2000:]
    assert (tmp_path / "v.gif").stat().st_size > 0


def test_step_physics_alone_replays_what_a_step_simulated(env, fns):
    # benchmarks/env_throughput.py --replay times `_step_physics` on the inputs `_controls`
    # gives: together they must be the step's own physics (a running env's next state)
    reset, step = fns
    state = reset(_keys(7))
    action = jnp.tile(jnp.array([0.4, -0.2, 0.3, 0.1, 0.0, -0.1]), (B, 1))
    nxt = step(state, action)
    ctl = jax.vmap(env._controls)(state, action)
    data, _ = jax.jit(jax.vmap(env._step_physics))(state.data, jax.vmap(env._ctrl)(ctl.q_cmd), ctl.draws)
    running = np.asarray(nxt.done) == 0
    assert running.any()
    for field in ("qpos", "qvel", "site_xpos"):
        np.testing.assert_array_equal(np.asarray(getattr(data, field))[running],
                                      np.asarray(getattr(nxt.data, field))[running])
    np.testing.assert_array_equal(np.asarray(nxt.task.episode.q_cmd)[running], np.asarray(ctl.q_cmd)[running])
