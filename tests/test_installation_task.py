"""Pure task logic of the installation env: curriculum vector, Eq. (3-5), R1-R3, termination.

Every expected value is computed by hand in the comments; nothing here needs a scene.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxassembly.envs import installation_task as task
from mjxassembly.envs.installation_task import FailureCause, RewardConfig, TargetMode


# ---------------------------------------------------------------------------------------------
# curriculum vector


def test_curriculum_layout_is_contiguous_and_144_long():
    # 3 weights + 3 blocks x (11 triples + 6 + 6 + 1 + 1 = 47) = 144
    assert task.CURRICULUM_SIZE == 144
    covered = np.zeros(task.CURRICULUM_SIZE, int)
    covered[task.curriculum_slice(None, "hardware_weights")] += 1
    for hw in task.HARDWARE:
        for field in task.DIST_FIELDS + ("initial_screws", "target_screws", "target_mode", "ur2_moves"):
            covered[task.curriculum_slice(hw, field)] += 1
    np.testing.assert_array_equal(covered, 1)
    # the hinge track's tool_y triple: 3 + 47 * 1 + 3 * 2 (third triple) = 56
    assert task.curriculum_slice("hinge_track", "tool_y") == slice(56, 59)


def test_default_curriculum_is_the_first_sub_curricula():
    vec = task.default_curriculum()
    np.testing.assert_array_equal(vec[:3], [1, 1, 1])
    # C_11 = 0.03 (ramp, X), C_111 = C_211 = 0.03 (hinge track, operator: Y), the rest 0
    for hw, distance, other in (("ramp", "tool_x", "tool_y"), ("hinge_track", "tool_y", "tool_x"),
                                ("operator", "tool_y", "tool_x")):
        np.testing.assert_allclose(vec[task.curriculum_slice(hw, distance)], [0.03, 0.03, 0.0])
        np.testing.assert_array_equal(vec[task.curriculum_slice(hw, other)], [0, 0, 0])
        np.testing.assert_array_equal(vec[task.curriculum_slice(hw, "tool_z")], [0, 0, 0])
        assert vec[task.curriculum_slice(hw, "ur2_moves")][0] == 0
    # C_161 = 3 (screw 3 -> slot 2), C_261 = 2, 3 (slots 1 and 2)
    np.testing.assert_array_equal(vec[task.curriculum_slice("hinge_track", "initial_screws")], [0, 0, 1, 0, 0, 0])
    np.testing.assert_array_equal(vec[task.curriculum_slice("operator", "initial_screws")], [0, 1, 1, 0, 0, 0])


def test_make_curriculum_encodes_and_validates():
    vec = task.make_curriculum(
        (0, 1, 0),
        hinge_track={"tool_y": (0, 0.1, 0.01), "tool_x": (-0.15, 0.15), "tool_rx": 0.2,
                     "target_screws": [1, 6], "target_mode": TargetMode.ANY, "ur2_moves": True},
    )
    np.testing.assert_allclose(vec[task.curriculum_slice("hinge_track", "tool_y")], [0, 0.1, 0.01])
    np.testing.assert_allclose(vec[task.curriculum_slice("hinge_track", "tool_x")], [-0.15, 0.15, 0])
    np.testing.assert_allclose(vec[task.curriculum_slice("hinge_track", "tool_rx")], [0.2, 0.2, 0])
    np.testing.assert_array_equal(vec[task.curriculum_slice("hinge_track", "target_screws")], [1, 0, 0, 0, 0, 1])
    assert vec[task.curriculum_slice("hinge_track", "target_mode")][0] == 1
    with pytest.raises(ValueError, match="unknown hardware"):
        task.make_curriculum(window={"tool_x": 0.0})
    with pytest.raises(ValueError, match="unknown curriculum field"):
        task.make_curriculum(ramp={"tool_w": 0.0})
    with pytest.raises(ValueError, match="high"):
        task.make_curriculum(ramp={"tool_x": (0.1, 0.0)})
    with pytest.raises(ValueError, match="multiple"):
        task.make_curriculum(ramp={"tool_x": (0.0, 0.1, 0.03)})
    with pytest.raises(ValueError, match="screw numbers"):
        task.make_curriculum(ramp={"initial_screws": [0]})
    with pytest.raises(ValueError, match="hardware_weights"):
        task.make_curriculum((0, 0, 0))


def test_sample_distribution_grid_continuous_and_fixed():
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    draw = jax.jit(jax.vmap(task.sample_distribution, (0, None)))
    # grid [0, 0.01, 0.02, 0.03]: round(0.03 / 0.01) + 1 = 4 points, each ~1/4 of the draws
    grid = np.asarray(draw(keys, jnp.array([0.0, 0.03, 0.01])))
    values, counts = np.unique(np.round(grid, 6), return_counts=True)
    np.testing.assert_allclose(values, [0.0, 0.01, 0.02, 0.03], atol=1e-6)
    assert np.all(np.abs(counts / 4000 - 0.25) < 0.04)
    cont = np.asarray(draw(keys, jnp.array([-0.15, 0.15, 0.0])))
    assert cont.min() >= -0.15 and cont.max() <= 0.15 and len(np.unique(cont)) > 3900
    assert abs(cont.mean()) < 0.01  # mean of U(-0.15, 0.15) is 0, std/sqrt(n) = 0.0014
    fixed = np.asarray(draw(keys, jnp.array([0.03, 0.03, 0.0])))
    np.testing.assert_allclose(fixed, 0.03)


def _screws(mode, init_w, target_w, n_screws, n=3000):
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    f = jax.vmap(task.sample_screws, (0, None, None, None, None))
    init, target = f(keys, jnp.asarray(init_w, jnp.float32), jnp.asarray(target_w, jnp.float32),
                     jnp.float32(mode), jnp.int32(n_screws))
    return np.asarray(init), np.asarray(target)


def test_sample_screws_modes():
    # SAME: target is the initial screw; weights over screws 2, 3 -> slots 1, 2
    init, target = _screws(TargetMode.SAME, [0, 1, 1, 0, 0, 0], [1, 1, 1, 1, 1, 1], 6)
    assert set(init) == {1, 2}
    np.testing.assert_array_equal(init, target)
    # ANY over all six of the operator's screws
    init, target = _screws(TargetMode.ANY, [1] * 6, [1] * 6, 6)
    assert set(init) == set(range(6)) and set(target) == set(range(6))
    assert np.mean(init == target) < 0.3  # independent: P(equal) = 1/6
    # SAME_TRIPLE (C_165): both in {0,1,2} or both in {3,4,5}
    init, target = _screws(TargetMode.SAME_TRIPLE, [1] * 6, [1] * 6, 6)
    np.testing.assert_array_equal(init // 3, target // 3)
    assert set(target) == set(range(6))
    # slots beyond the hardware's screws are masked: a 4-screw hinge track with C_164 = 1..6
    init, _ = _screws(TargetMode.SAME, [1] * 6, [1] * 6, 4)
    assert set(init) == {0, 1, 2, 3}
    # only non-existent screws listed -> the last existing one (the ramp's single screw)
    init, target = _screws(TargetMode.ANY, [0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 0, 1], 1)
    assert set(init) == {0} and set(target) == {0}


# ---------------------------------------------------------------------------------------------
# observation normalisation


def test_eq_3_5_position_and_relative_normalisation():
    midpoint = jnp.array([0.0, 0.0, 0.5])
    max_range = jnp.array([2.7, 1.7, 1.0])
    # x: (1.35 - 0) / 1.35 = 1; y: (-0.425 - 0) / 0.85 = -0.5; z: (0.75 - 0.5) / 0.5 = 0.5
    np.testing.assert_allclose(
        task.normalize_position(jnp.array([1.35, -0.425, 0.75]), midpoint, max_range),
        [1.0, -0.5, 0.5], rtol=1e-6)
    # outside the box: clipped to the Box bound
    np.testing.assert_allclose(
        task.normalize_position(jnp.array([3.0, 0.0, -1.0]), midpoint, max_range), [1.0, 0.0, -1.0])
    # relative: 0.27 / 2.7 = 0.1, -1.7 / 1.7 = -1, 2.0 / 1.0 -> clipped 1
    np.testing.assert_allclose(
        task.normalize_relative(jnp.array([0.27, -1.7, 2.0]), max_range), [0.1, -1.0, 1.0], rtol=1e-6)


def test_euler_features_scale():
    from mjxassembly import spatial
    # alpha = pi/2 -> 0.5, beta = -pi/4 -> -0.5 (scaled by pi/2), gamma = pi/4 -> 0.25
    rot = spatial.euler_xyz_to_mat(jnp.array([math.pi / 2, -math.pi / 4, math.pi / 4]))
    np.testing.assert_allclose(task.euler_features(rot), [0.5, -0.5, 0.25], atol=1e-6)


# ---------------------------------------------------------------------------------------------
# rewards

CFG = RewardConfig()  # distance_range 0.5, angle_range pi, screw range 0.5, exp scales 0.1 m, 1 rad


def test_normalize_and_exp_normalize():
    np.testing.assert_allclose(task.normalize(jnp.array([0.0, 0.25, 0.7]), 0.5), [0.0, 0.5, 1.0])
    # 1 - exp(-0.1 / 0.1) = 1 - e^-1 = 0.6321206
    np.testing.assert_allclose(task.exp_normalize(jnp.array([0.0, 0.1]), 0.1), [0.0, 0.6321206], rtol=1e-6)


def test_r1_hand_computed():
    # running: 2 - 0.1/0.5 - (pi/2)/pi = 2 - 0.2 - 0.5 = 1.3
    np.testing.assert_allclose(task.reward_r1(0.1, math.pi / 2, 0.2, 0.0, 0.0, CFG), 1.3, rtol=1e-6)
    # success at 0.01 m, aligned, 0.2 m from the screw:
    # 10 + (1 - 0.2/0.5) + 2 - 0.01/0.5 - 0 = 10 + 0.6 + 1.98 = 12.58
    np.testing.assert_allclose(task.reward_r1(0.01, 0.0, 0.2, 1.0, 0.0, CFG), 12.58, rtol=1e-6)
    # failure far away: -10 + 2 - 1 - 1 = -10
    np.testing.assert_allclose(task.reward_r1(0.9, math.pi, 0.2, 0.0, 1.0, CFG), -10.0, rtol=1e-6)


def test_r2_hand_computed():
    e1 = math.exp(-1.0)
    # r_t at d = 0.1 m, angle 1 rad: 2 - (1 - e^-1) - (1 - e^-1) = 2 e^-1 = 0.7357589
    rt = 2 * e1
    np.testing.assert_allclose(task.reward_r2(0.1, 1.0, 0.2, 0.0, 0.0, 40, 100, CFG), rt, rtol=1e-6)
    # failure with 40 steps left, the thesis' undiscounted sum (failure_discount 1):
    # -100 + 40 rt + rt = -100 + 41 * 0.7357589 = -69.834885
    undiscounted = RewardConfig(failure_discount=1.0)
    np.testing.assert_allclose(task.reward_r2(0.1, 1.0, 0.2, 0.0, 1.0, 40, 100, undiscounted), -100 + 41 * rt,
                               rtol=1e-6)
    # discounted (default 0.99): the 40 steps are worth 0.99 (1 - 0.99^40) / 0.01 = 32.7718 steps
    # (0.99^40 = 0.6689718): -100 + 32.7718 rt + rt = -100 + 33.7718 * 0.7357589 = -75.1521
    np.testing.assert_allclose(task.reward_r2(0.1, 1.0, 0.2, 0.0, 1.0, 40, 100, CFG), -75.1521, rtol=1e-5)
    # success at d = 0, aligned, 0.25 m from the screw: 2*100*(1 - 0.5) + r_t(0, 0) = 100 + 2 = 102
    np.testing.assert_allclose(task.reward_r2(0.0, 0.0, 0.25, 1.0, 0.0, 60, 100, CFG), 102.0, rtol=1e-6)
    # success_scale scales the success term only: 3 * 100 + 2 = 302 (and R3 on top: 302.25);
    # a step without success pays r_t whatever the scale
    tripled = RewardConfig(success_scale=3.0)
    np.testing.assert_allclose(task.reward_r2(0.0, 0.0, 0.25, 1.0, 0.0, 60, 100, tripled), 302.0, rtol=1e-6)
    np.testing.assert_allclose(task.reward_r3(0.0, 0.0, 0.25, 1.0, 0.0, 60, 100, 0.25, 0.5, tripled), 302.25,
                               rtol=1e-6)
    np.testing.assert_allclose(task.reward_r2(0.1, 1.0, 0.2, 0.0, 0.0, 40, 100, tripled), rt, rtol=1e-6)


def test_r3_hand_computed():
    # running, largest joint move 0.3 of the allowed step: R2 = 2 e^-1, minus 0.3
    np.testing.assert_allclose(
        task.reward_r3(0.1, 1.0, 0.2, 0.0, 0.0, 40, 100, 0.8, 0.3, CFG), 2 * math.exp(-1) - 0.3, rtol=1e-6)
    # success at speed fraction 0.25, joint step 0.5: 102 + (1 - 0.25) - 0.5 = 102.25
    np.testing.assert_allclose(
        task.reward_r3(0.0, 0.0, 0.25, 1.0, 0.0, 60, 100, 0.25, 0.5, CFG), 102.25, rtol=1e-6)
    # fractions above 1 are clipped: 102 + 0 - 1 = 101
    np.testing.assert_allclose(
        task.reward_r3(0.0, 0.0, 0.25, 1.0, 0.0, 60, 100, 1.5, 2.0, CFG), 101.0, rtol=1e-6)


def test_shaping_cost_is_the_subtracted_part_of_the_shaping_term():
    d, a = np.array([0.05, 0.08]), np.array([math.pi / 2, 0.0])
    # R2/R3: exp terms, 2 - cost = r_t; the farther connector facing the cup is the better one
    cost = np.asarray(task.shaping_cost(d, a, "r3", CFG))
    want = [2 - math.exp(-0.5) - math.exp(-math.pi / 2), 1 - math.exp(-0.8)]
    np.testing.assert_allclose(cost, want, rtol=1e-6)
    rt = [task.step_reward_rt(x, y, CFG) for x, y in zip(d, a)]
    np.testing.assert_allclose(2 - cost, rt, rtol=1e-6)
    assert int(np.argmin(cost)) == 1
    # R1: linear terms over the ranges (0.5 m, pi)
    np.testing.assert_allclose(task.shaping_cost(d, a, "r1", CFG), [0.1 + 0.5, 0.16], rtol=1e-6)


def test_reward_config_rejects_nonpositive():
    with pytest.raises(ValueError, match="distance_range"):
        RewardConfig(distance_range=0.0)


# ---------------------------------------------------------------------------------------------
# termination


@pytest.mark.parametrize(
    "flags, step, expected_cause, expected_success",
    [
        # (diverged, collision, cup_crash, no_ik, success)
        ((0, 0, 0, 0, 0), 5, FailureCause.NONE, False),
        ((0, 0, 0, 0, 1), 5, FailureCause.NONE, True),
        ((0, 1, 0, 0, 1), 5, FailureCause.COLLISION, False),  # a crash is not a success
        ((0, 0, 1, 0, 0), 5, FailureCause.CUP_CRASH, False),
        ((0, 0, 0, 1, 0), 5, FailureCause.NO_IK, False),
        ((0, 0, 0, 0, 0), 100, FailureCause.TIMEOUT, False),
        ((0, 0, 0, 0, 1), 100, FailureCause.NONE, True),  # success on the last step counts
        ((1, 1, 1, 1, 1), 3, FailureCause.DIVERGED, False),
        ((0, 1, 1, 1, 0), 3, FailureCause.COLLISION, False),
        ((0, 0, 1, 1, 0), 3, FailureCause.CUP_CRASH, False),
    ],
)
def test_termination_causes_and_precedence(flags, step, expected_cause, expected_success):
    done, cause, success = task.termination(*[jnp.bool_(f) for f in flags], jnp.int32(step), 100)
    assert int(cause) == int(expected_cause)
    assert bool(success) == expected_success
    assert bool(done) == (expected_cause != FailureCause.NONE or expected_success)
