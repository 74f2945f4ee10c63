"""SAC: losses by hand, the squashed log-density, the ring buffer, config validation, success
tracking and the LR strategy, the NaN guard, and learning Pendulum-v1 on a CPU."""

import concurrent.futures
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sac_fixtures import (
    PENDULUM,
    PENDULUM_CONFIG,
    ScriptedEnv,
    SelfResettingEnv,
    pendulum_config,
)

from mjxassembly.envs.pendulum import PendulumConfig, PendulumEnv
from mjxassembly.envs.reach import ReachConfig, ReachEnv
from mjxassembly.sac import SACConfig, get_trainer, make_inference_fn, make_networks, train
from mjxassembly.sac import buffer as replay
from mjxassembly.sac import losses
from mjxassembly.sac.networks import check_set_slice, sample_squashed, squashed_gaussian_log_prob
from mjxassembly.sac.train import EpisodeWindow, NonFiniteError, Trainer, scan_while_alive

LOG_N0 = -0.5 * math.log(2 * math.pi)  # log N(0; 0, 1) = -0.9189385


class _FakeNets:
    """Hand-checkable 'networks' with one observation and one action dimension.

    actor: mean = params["m"], log_std = params["s"] (for every observation);
    critic j: q_j = params["c"][j] * obs + action.
    """

    @staticmethod
    def actor_apply(params, obs):
        ones = jnp.ones_like(obs)
        return params["m"] * ones, params["s"] * ones

    @staticmethod
    def critic_apply(params, obs, action):
        return params["c"][None, :] * obs + action


def _batch(**rows):
    f = lambda v: jnp.asarray(v, jnp.float32)
    return replay.Transition(**{k: f(v) for k, v in rows.items()})


# ----- losses ------------------------------------------------------------------------------


def test_critic_loss_matches_hand_computation():
    # alpha = 0.2; next action: mean 0, log_std 0, noise 0 -> u' = 0, a' = tanh(0) = 0,
    # log pi(a'|s') = log N(0;0,1) - log(1 - tanh(0)^2) = -0.9189385.
    # Target critics at s' = 2, a' = 0: (0.5*2 + 0, 1.5*2 + 0) = (1, 3); min = 1.
    # V(s') = 1 - 0.2 * (-0.9189385) = 1.1837877; y = r + gamma V = 1 + 0.99 * 1.1837877
    #       = 2.1719498.
    # Critics at s = 1, a = 0.5: (1*1 + 0.5, 2*1 + 0.5) = (1.5, 2.5).
    # J_Q = 0.5 ((1.5 - 2.1719498)^2 + (2.5 - 2.1719498)^2) = 0.5 (0.4515165 + 0.1076169)
    #     = 0.2795667.
    # Row 2 has weight 0 and must not count.
    batch = _batch(
        obs=[[1.0], [5.0]], action=[[0.5], [0.0]], reward=[1.0, 100.0], discount=[1.0, 1.0],
        weight=[1.0, 0.0], next_obs=[[2.0], [2.0]],
    )
    actor = {"m": jnp.zeros(()), "s": jnp.zeros(())}
    loss, aux = losses.critic_loss(
        {"c": jnp.array([1.0, 2.0])}, {"c": jnp.array([0.5, 1.5])}, actor,
        jnp.log(0.2), batch, jnp.zeros((2, 1)), networks=_FakeNets, discount=0.99,
    )
    assert float(loss) == pytest.approx(0.2795667, rel=1e-6)
    assert LOG_N0 == pytest.approx(-0.9189385, abs=1e-7)


def test_critic_loss_terminal_transition_has_no_bootstrap():
    # discount flag 0: y = r = 1; Q = (1.5, 2.5); J_Q = 0.5 (0.5^2 + 1.5^2) = 1.25.
    batch = _batch(
        obs=[[1.0]], action=[[0.5]], reward=[1.0], discount=[0.0], weight=[1.0],
        next_obs=[[2.0]],
    )
    actor = {"m": jnp.zeros(()), "s": jnp.zeros(())}
    loss, aux = losses.critic_loss(
        {"c": jnp.array([1.0, 2.0])}, {"c": jnp.array([0.5, 1.5])}, actor,
        jnp.log(0.2), batch, jnp.zeros((1, 1)), networks=_FakeNets, discount=0.99,
    )
    assert float(loss) == pytest.approx(1.25, rel=1e-6)
    assert float(aux.target_q) == pytest.approx(1.0)


def test_actor_loss_matches_hand_computation():
    # a = tanh(0 + 1 * 0) = 0, log pi = -0.9189385; critics at s = 1, a = 0: (1, 2), min 1.
    # J_pi = alpha log pi - min Q = 0.2 * (-0.9189385) - 1 = -1.1837877.
    # dJ/dm: dQ1/da * da/du = 1 * (1 - tanh(0)^2) = 1 -> -1; log pi does not depend on m at
    # u = m (the Gaussian term is -(u-m)^2/2 = 0 and d/du of log(1 - tanh^2) is 0 at 0), so -1.
    actor = {"m": jnp.zeros(()), "s": jnp.zeros(())}
    critic = {"c": jnp.array([1.0, 2.0])}
    obs, noise = jnp.array([[1.0]]), jnp.zeros((1, 1))
    loss, log_prob = losses.actor_loss(
        actor, critic, jnp.log(0.2), obs, noise, networks=_FakeNets
    )
    assert float(loss) == pytest.approx(-1.1837877, rel=1e-6)
    assert float(log_prob[0]) == pytest.approx(LOG_N0, rel=1e-6)
    grad = jax.grad(
        lambda a: losses.actor_loss(a, critic, jnp.log(0.2), obs, noise, networks=_FakeNets)[0]
    )(actor)
    assert float(grad["m"]) == pytest.approx(-1.0, rel=1e-5)


def test_alpha_loss_matches_hand_computation_and_sign():
    # log alpha = log 0.5 = -0.6931472; mean log pi = (-1 - 3)/2 = -2; Hbar = -1:
    # J = -log_alpha * (mean log pi + Hbar) = 0.6931472 * (-3) = -2.0794415.
    # dJ/dlog_alpha = -(-3) = 3 > 0: entropy 2 is above the target -1, so alpha must shrink.
    log_prob = jnp.array([-1.0, -3.0])
    loss, grad = jax.value_and_grad(losses.alpha_loss)(jnp.log(0.5), log_prob, -1.0)
    assert float(loss) == pytest.approx(-2.0794415, rel=1e-6)
    assert float(grad) == pytest.approx(3.0, rel=1e-6)
    # form="alpha" (Eq. 18 as written, Brax's): J = -alpha * (-3) = 1.5, dJ/dlog_alpha = alpha * 3
    loss, grad = jax.value_and_grad(losses.alpha_loss)(jnp.log(0.5), log_prob, -1.0, "alpha")
    assert float(loss) == pytest.approx(1.5, rel=1e-6)
    assert float(grad) == pytest.approx(1.5, rel=1e-6)
    with pytest.raises(ValueError, match="alpha loss form"):
        losses.alpha_loss(jnp.log(0.5), log_prob, -1.0, "alpha2")


def test_polyak_update():
    # 0.98 * 1 + 0.02 * 3 = 1.04
    out = losses.polyak_update({"w": jnp.ones(2)}, {"w": 3 * jnp.ones(2)}, 0.02)
    np.testing.assert_allclose(out["w"], [1.04, 1.04], rtol=1e-6)


@pytest.mark.parametrize("u", [-15.0, -9.5, -3.0, -0.2, 0.0, 0.7, 4.0, 10.0, 15.0])
def test_squashed_log_prob_matches_float64(u):
    mean, log_std = 0.3, -0.4
    u64 = np.float64(u)
    # Direct density of a = tanh(u): log N(u; mean, std) - log(1 - tanh(u)^2), in float64
    # (1 - tanh(15)^2 = 3.7e-13 is still representable there).
    std = np.exp(log_std)
    direct = (
        -0.5 * ((u64 - mean) / std) ** 2 - log_std - 0.5 * np.log(2 * np.pi)
        - np.log(1.0 - np.tanh(u64) ** 2)
    )
    ours = squashed_gaussian_log_prob(
        jnp.array([u], jnp.float32), jnp.array([mean], jnp.float32),
        jnp.array([log_std], jnp.float32),
    )
    assert np.isfinite(float(ours))
    np.testing.assert_allclose(float(ours), direct, rtol=2e-6, atol=1e-5)
    if abs(u) >= 10:  # the naive float32 form is useless here: 1 - tanh(u)^2 rounds to 0
        # (numpy's correctly rounded float32 tanh: XLA's approximation differs with the
        # optimisation level, and at O0 stays just below 1)
        with np.errstate(divide="ignore"):
            naive = np.log(np.float32(1.0) - np.tanh(np.float32(u)) ** 2)
        assert not np.isfinite(naive)


def test_networks_shapes_bounds_and_twin_critics():
    nets = make_networks(5, 3, hidden_sizes=(16, 8), log_std_bounds=(-5.0, 2.0))
    actor_params, critic_params = nets.init(jax.random.PRNGKey(0))
    obs = 1e4 * jax.random.normal(jax.random.PRNGKey(1), (7, 5))
    mean, log_std = nets.actor_apply(actor_params, obs)
    assert mean.shape == log_std.shape == (7, 3)
    assert float(log_std.min()) >= -5.0 and float(log_std.max()) <= 2.0
    assert actor_params["params"]["MLP_0"]["Dense_0"]["kernel"].shape == (5, 16)
    q = nets.critic_apply(critic_params, obs[:, :5], jnp.zeros((7, 3)))
    assert q.shape == (7, 2)
    assert not np.allclose(q[:, 0], q[:, 1])  # independently initialised critics
    # each critic is its own MLP over (obs, action), also over extra leading axes (the
    # trainer's [G, B] minibatches): numpy, critic by critic, from the stacked parameters
    p = critic_params["params"]
    obs3, act3 = obs.reshape(7, 1, 5) * 1e-4, jax.random.normal(jax.random.PRNGKey(2), (7, 1, 3))
    x = np.concatenate([np.asarray(obs3), np.asarray(act3)], axis=-1).astype(np.float64)
    for j in range(2):
        h = x
        for i in range(3):
            h = h @ np.asarray(p[f"kernel_{i}"][j], np.float64) + np.asarray(p[f"bias_{i}"][j])
            h = np.maximum(h, 0.0) if i < 2 else h
        np.testing.assert_allclose(nets.critic_apply(critic_params, obs3, act3)[..., j], h[..., 0],
                                   rtol=1e-4, atol=1e-5)


def test_set_encoder_ignores_the_order_of_the_set_rows_only():
    """The installation layout (29 connector rows of 6 from entry 60): permuting the rows
    leaves actor and critics unchanged; changing an entry outside the set or one row does not,
    and the two critics stay independent."""
    obs_size, (start, count, width) = 234, (60, 29, 6)
    nets = make_networks(obs_size, 6, (32, 32), set_slice=(start, count, width),
                         set_hidden_sizes=(16, 16))
    # jitted: eager Flax init of the vmapped critics takes ~10 s on the CPU, jitted ~3 s
    actor_params, critic_params = jax.jit(nets.init)(jax.random.PRNGKey(0))
    actor, critic = jax.jit(nets.actor_apply), jax.jit(nets.critic_apply)  # one compile each
    obs = jax.random.normal(jax.random.PRNGKey(1), (5, obs_size))
    act = jnp.tanh(jax.random.normal(jax.random.PRNGKey(2), (5, 6)))
    rows = np.random.default_rng(0).permutation(count)
    perm = np.concatenate([np.arange(start),
                           start + (rows[:, None] * width + np.arange(width)).ravel()])
    assert not np.array_equal(perm, np.arange(obs_size))
    mean, log_std = actor(actor_params, obs)
    q = critic(critic_params, obs, act)
    mean_p, log_std_p = actor(actor_params, obs[:, perm])
    np.testing.assert_allclose(mean_p, mean, atol=1e-5)
    np.testing.assert_allclose(log_std_p, log_std, atol=1e-5)
    np.testing.assert_allclose(critic(critic_params, obs[:, perm], act), q, atol=1e-5)
    assert q.shape == (5, 2) and not np.allclose(q[:, 0], q[:, 1])
    for entry in (3, start + 7):  # outside the set, inside one row
        moved = obs.at[:, entry].add(1.0)
        assert not np.allclose(actor(actor_params, moved)[0], mean, atol=1e-4)
        assert not np.allclose(critic(critic_params, moved, act), q, atol=1e-4)
    policy = make_inference_fn(SACConfig(hidden_sizes=(32, 32), set_slice=(start, count, width),
                                         set_hidden_sizes=(16, 16)), obs_size, 6)
    np.testing.assert_allclose(jax.jit(policy)(actor_params, obs), jnp.tanh(mean), atol=1e-6)


@pytest.mark.parametrize("set_slice, message", [
    ((60, 29), "set_slice must be"), ((60, 0, 6), "set_slice must be"),
    ((-1, 29, 6), "set_slice must be"), ((61, 29, 6), "covers observation entries 61..234"),
])
def test_bad_set_slice_is_refused(set_slice, message):
    with pytest.raises(ValueError, match=message):
        make_networks(234, 6, (8,), set_slice=set_slice)
    if "covers" not in message:  # the config cannot know the observation size
        with pytest.raises(ValueError, match="SACConfig: set_slice"):
            SACConfig(set_slice=set_slice)
    assert check_set_slice(()) == ()


@pytest.fixture(scope="module")
def multi_goal_reach():
    env = ReachEnv(ReachConfig(num_goals=4))
    config = SACConfig(
        num_envs=4, num_timesteps=12_000, batch_size=64, hidden_sizes=(64, 64),
        learning_rate=1e-3, alpha_learning_rate=1e-3, grad_updates_per_step=4,
        buffer_size=20_000, learning_starts=200, episode_length=50, epochs_per_chunk=250,
        num_eval_envs=64, success_window=20, set_slice=env.goal_set, set_hidden_sizes=(32, 32),
    )
    return env, config


def test_multi_goal_reach_any_goal_succeeds_and_rows_are_shuffled(multi_goal_reach):
    env, _ = multi_goal_reach
    assert env.observation_size == 10 and env.goal_set == (2, 4, 2)
    state = env.reset(jax.random.PRNGKey(3))
    pos, goals = state.pipeline_state[:2], state.pipeline_state[2:].reshape(4, 2)
    rows = [np.asarray(state.obs[2:]).reshape(4, 2)]
    for _ in range(3):
        state = env.step(state, jnp.zeros(2))
        rows.append(np.asarray(state.obs[2:]).reshape(4, 2))
    for r in rows:  # the same goals relative to the (unmoved) mass, in some order
        np.testing.assert_allclose(np.sort(r, axis=0), np.sort(goals - pos, axis=0), atol=1e-6)
    assert any(not np.array_equal(r, rows[0]) for r in rows[1:])
    far = int(np.argmax(np.linalg.norm(goals - pos, axis=1)))
    # A step straight onto the farthest goal's position succeeds too (any goal counts).
    at_far = state.replace(pipeline_state=state.pipeline_state.at[:2].set(goals[far]))
    done = env.step(at_far, jnp.zeros(2))
    assert float(done.metrics["success"]) == 1.0 and float(done.done) == 1.0
    assert float(done.reward) == 0.0


def test_set_encoder_learns_reach_with_shuffled_goal_rows(multi_goal_reach):
    """Four goals in a new row order every step, the installation connectors' problem in
    small: the set encoder gets >= 90 % in 12,000 steps. At 8,000 steps it measured 0.97 for
    seeds 0-2 on an Intel 2-core CPU, where plain MLPs with the same config reached 0.58, 0.38
    and 0.59. Under these tests' XLA flags on an AMD 2-vCPU VM, seed 0 reached 0.875 at 8,000 and
    0.98 at 12,000 (seeds 1 and 2: 1.0 and 0.92 at 8,000), so the run is 12,000 steps.
    Re-measured with the batched critics (2026-12-23, same VM and flags), final evaluation of
    64 episodes: seeds 0 / 1 / 2 at 6,000 steps 0.98 / 0.91 / 0.83, at 8,000 0.875 / 1.0 / 0.92
    (plain MLPs at 6,000: 0.52 / 0.45 / 0.47); 8 envs instead of 4 at 12,000 steps gave seed 0
    0.875 again. So neither fewer steps nor more envs keeps seed 0 above the threshold, and
    this test, the suite's slowest (75 s alone, about 130 s beside the other worker), stays."""
    env, config = multi_goal_reach
    _, metrics = train(env, config)
    assert metrics["eval/success_rate"] >= 0.9
    assert metrics["training/success_rate"] >= 0.75


# ----- replay buffer -----------------------------------------------------------------------


def _rows(values, obs_size=2):
    v = jnp.asarray(values, jnp.float32)
    return replay.Transition(
        obs=jnp.repeat(v[:, None], obs_size, axis=1), action=v[:, None], reward=v, discount=v,
        weight=v, next_obs=jnp.repeat(v[:, None], obs_size, axis=1),
    )


def test_buffer_ring_wraps_and_counts():
    buf = replay.init(5, 2, 1)
    buf = replay.insert(buf, _rows([0, 1, 2]))
    assert (int(buf.write), int(buf.size)) == (3, 3)
    buf = replay.insert(buf, _rows([3, 4, 5, 6]))
    # 3, 4 fill rows 3, 4; 5, 6 wrap to rows 0, 1.
    np.testing.assert_array_equal(buf.data.reward, [5, 6, 2, 3, 4])
    np.testing.assert_array_equal(buf.data.obs[:, 1], [5, 6, 2, 3, 4])
    assert (int(buf.write), int(buf.size)) == (2, 5)
    # More rows than capacity at once: only the last 5 (10..14) stay, in ring order.
    buf = replay.insert(buf, _rows(list(range(8, 15))))
    # write was 2: value 8 + k (k = 0..6) would go to row (2 + k) % 5; only the last five
    # (k = 2..6: values 10..14) are kept and land at rows 4, 0, 1, 2, 3.
    np.testing.assert_array_equal(buf.data.reward, [11, 12, 13, 14, 10])
    assert (int(buf.write), int(buf.size)) == ((2 + 7) % 5, 5)


def test_buffer_drops_non_finite_transitions():
    buf = replay.insert(replay.init(4, 2, 1), _rows([1, 2]))
    batch = _rows([7, 8, 9])
    batch = batch.replace(obs=batch.obs.at[1, 0].set(jnp.nan), reward=batch.reward.at[2].set(jnp.inf))
    buf = replay.insert(buf, batch)
    # Only 7 is finite: it goes to row 2; write 3, size 3.
    np.testing.assert_array_equal(buf.data.reward, [1, 2, 7, 0])
    assert (int(buf.write), int(buf.size)) == (3, 3)
    assert np.isfinite(np.asarray(buf.data.obs)).all()


def test_buffer_insert_is_in_place_under_donation():
    buf = replay.init(1000, 8, 2)
    pointer = buf.data.obs.unsafe_buffer_pointer()
    insert = jax.jit(replay.insert, donate_argnums=0)
    buf = insert(buf, _rows(np.arange(3.0), obs_size=8).replace(action=jnp.zeros((3, 2))))
    assert buf.data.obs.unsafe_buffer_pointer() == pointer
    np.testing.assert_array_equal(buf.data.reward[:4], [0, 1, 2, 0])


def test_training_chunk_keeps_the_buffer_in_place():
    # The compiled chunk donates the whole TrainingState: the replay arrays are reused, not
    # copied, from chunk to chunk.
    config = SACConfig(
        num_envs=2, num_timesteps=1000, batch_size=8, hidden_sizes=(8,), buffer_size=50_000,
        learning_starts=10, epochs_per_chunk=10, episode_length=200,
    )
    trainer = get_trainer(PENDULUM, config)
    state = trainer.init(jax.random.PRNGKey(0))
    pointer = state.buffer.data.obs.unsafe_buffer_pointer()
    for _ in range(2):
        state, _ = trainer.run_chunk(state, 10)
    assert state.buffer.data.obs.unsafe_buffer_pointer() == pointer
    assert int(state.buffer.size) == 40 and int(state.epoch) == 20


def test_evaluation_compiled_in_the_background_equals_the_jitted_one():
    # sac_run.precompile on a GPU: the evaluation is lowered, then XLA-compiled on a thread
    # while training starts; evaluate() waits for it and runs that executable.
    config = SACConfig(num_envs=2, num_timesteps=1000, batch_size=8, hidden_sizes=(8,),
                       buffer_size=1000, learning_starts=10, episode_length=30, num_eval_envs=3)
    trainer = Trainer(PENDULUM, config)  # not the cached one: its evaluate stays untouched
    state = trainer.init(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(5)
    expected = jax.device_get(trainer._evaluate_jit(state.actor_params, key, state.extra))
    traced = trainer._evaluate_jit._cache_size()
    trainer.compile_evaluate(state.actor_params, key, state.extra, background=True)
    assert isinstance(trainer._evaluate_compiled, concurrent.futures.Future)
    got = jax.device_get(trainer.evaluate(state.actor_params, key, state.extra))
    assert not isinstance(trainer._evaluate_compiled, concurrent.futures.Future)
    assert trainer._evaluate_jit._cache_size() == traced  # the executable ran, not the jit
    assert got.keys() == expected.keys() and expected["eval/episode_length"] == 30
    for name in expected:
        np.testing.assert_array_equal(got[name], expected[name], err_msg=name)
    # arguments it was not compiled for (a typed key of the same bits) go to the jitted function
    typed = jax.device_get(trainer.evaluate(state.actor_params, jax.random.wrap_key_data(key), state.extra))
    assert trainer._evaluate_jit._cache_size() == traced + 1
    for name in expected:
        np.testing.assert_array_equal(typed[name], expected[name], err_msg=name)


def test_buffer_samples_uniformly_from_valid_rows():
    buf = replay.insert(replay.init(10, 2, 1), _rows([0, 1, 2]))
    sample = replay.sample(buf, jax.random.PRNGKey(0), 30_000)
    counts = np.bincount(np.asarray(sample.reward, int), minlength=10)
    assert counts[3:].sum() == 0
    # each of 3 rows: 10,000 expected, std sqrt(30000 * 1/3 * 2/3) = 82; allow 5 std.
    np.testing.assert_allclose(counts[:3], 10_000, atol=410)


def test_buffer_compact_obs_dtype_halves_observation_memory():
    full = replay.init(10_000, 234, 6, "float32")
    half = replay.init(10_000, 234, 6, "bfloat16")
    # per row: obs + next_obs 2 * 234 * (4 vs 2) B, action 6 * 4 B, reward/discount/weight 12 B,
    # so 1908 B vs 972 B; plus 8 B of indices.
    assert replay.nbytes(full) == 10_000 * 1908 + 8
    assert replay.nbytes(half) == 10_000 * 972 + 8
    buf = replay.insert(half, _rows([1.0 / 3.0], obs_size=234).replace(action=jnp.zeros((1, 6))))
    sample = replay.sample(buf, jax.random.PRNGKey(0), 4)
    assert sample.obs.dtype == jnp.float32
    np.testing.assert_allclose(sample.obs, 1.0 / 3.0, rtol=2 ** -8)  # bfloat16: 8-bit mantissa


# ----- config ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"num_envs": 0}, "num_envs"),
        ({"batch_size": -1}, "batch_size"),
        ({"hidden_sizes": ()}, "hidden_sizes"),
        ({"hidden_sizes": (64, 0)}, "hidden_sizes"),
        ({"set_hidden_sizes": (16, 0)}, "set_hidden_sizes"),
        ({"batch_size": 512, "buffer_size": 256, "learning_starts": 10}, "larger than buffer_size"),
        ({"tau": 0.0}, "tau"),
        ({"tau": 1.5}, "tau"),
        ({"discount": 1.01}, "discount"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"learning_starts": 10_000, "num_timesteps": 10_000}, "learning_starts"),
        ({"obs_dtype": "int8"}, "obs_dtype"),
        ({"lr_thresholds": (0.95, 0.75)}, "lr_thresholds"),
        ({"lr_factors": (0.5,)}, "same length"),
        ({"lr_factors": (0.5, 2.0)}, "lr_factors"),
        ({"target_entropy": float("nan")}, "target_entropy"),
        ({"log_std_bounds": (2.0, -5.0)}, "log_std_bounds"),
        ({"scripted_fraction": 1.5}, "scripted_fraction"),
        ({"scripted_fraction": -0.1}, "scripted_fraction"),
        ({"fused_optimizer": "yes"}, "fused_optimizer"),
        ({"prefill": "random"}, "prefill"),
        ({"alpha_loss": "alpha2"}, "alpha_loss"),
        ({"update_order": "brax"}, "update_order"),
        ({"mask_truncated": True, "bootstrap_truncation": False}, "mask_truncated"),
        ({"bootstrap_truncation": "off"}, "bootstrap_truncation must be a bool"),
    ],
)
def test_config_validation(changes, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(SACConfig(), **changes)


def test_config_defaults_follow_the_thesis():
    c = SACConfig()
    assert (c.batch_size, c.hidden_sizes, c.discount, c.tau, c.buffer_size) == (
        256, (400, 300), 0.99, 0.02, 1_000_000
    )
    assert (c.success_window, c.lr_thresholds) == (100, (0.75, 0.95))


# ----- envs --------------------------------------------------------------------------------


def test_pendulum_matches_gymnasium_pendulum_v1():
    gym = pytest.importorskip("gymnasium")
    ref = gym.make("Pendulum-v1").unwrapped
    ref.reset(seed=0)
    env = PendulumEnv()
    state = env.reset(jax.random.PRNGKey(0))
    ref.state = np.asarray(state.pipeline_state, np.float64)
    step = jax.jit(env.step)
    for t, u in enumerate(np.linspace(-1.0, 1.0, 25)):
        obs, reward, *_ = ref.step(np.array([2.0 * u]))
        state = step(state, jnp.array([u], jnp.float32))
        np.testing.assert_allclose(state.obs, obs, rtol=1e-5, atol=1e-5)
        assert float(state.reward) == pytest.approx(reward, rel=1e-5, abs=1e-5)
    assert int(state.info["elapsed_steps"]) == 25 and float(state.done) == 0.0


def test_pendulum_truncates_at_200_steps():
    env = PendulumEnv(PendulumConfig(max_episode_steps=3))
    s = env.reset(jax.random.PRNGKey(1))
    for _ in range(3):
        s = env.step(s, jnp.zeros(1))
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0
    assert PendulumConfig().max_episode_steps == 200


@pytest.mark.parametrize("with_next_obs", [True, False])
def test_self_resetting_env_transitions(with_next_obs):
    config = SACConfig(
        num_envs=1, num_timesteps=100, batch_size=4, hidden_sizes=(4,), buffer_size=100,
        learning_starts=50, epochs_per_chunk=6, episode_length=1000,
    )
    trainer = get_trainer(SelfResettingEnv(with_next_obs), config)
    state, _ = trainer.run_chunk(trainer.init(jax.random.PRNGKey(0)), 6)
    data = jax.tree.map(lambda x: np.asarray(x[:6]), state.buffer.data)
    np.testing.assert_array_equal(data.obs[:, 0], [0, 1, 2, 0, 1, 2])
    # Time-limit ends are truncations: bootstrapped (discount 1), never terminal.
    np.testing.assert_array_equal(data.discount, np.ones(6))
    if with_next_obs:  # the true successor [3] from info["next_obs"], not the new episode's [0]
        np.testing.assert_array_equal(data.next_obs[:, 0], [1, 2, 3, 1, 2, 3])
        np.testing.assert_array_equal(data.weight, np.ones(6))
    else:  # no true successor available: the truncated rows leave the critic loss
        np.testing.assert_array_equal(data.next_obs[:, 0], [1, 2, 0, 1, 2, 0])
        np.testing.assert_array_equal(data.weight, [1, 1, 0, 1, 1, 0])
    assert int(state.episodes) == 2


@pytest.mark.parametrize("with_valid", [True, False])
def test_epoch_resets_a_self_resetting_env_only_without_valid_flags(with_valid):
    # A self-resetting env that flags its repaired transitions (info["valid"]) gets no reset
    # from the trainer, so its reset is not compiled into the epoch; without the flag the
    # trainer keeps its fallback reset of non-finite states, which traces env.reset there.
    config = SACConfig(
        num_envs=1, num_timesteps=100, batch_size=4, hidden_sizes=(4,), buffer_size=100,
        learning_starts=50, epochs_per_chunk=6, episode_length=1000,
    )
    env = SelfResettingEnv(with_valid=with_valid)
    trainer = get_trainer(env, config)
    state = trainer.init(jax.random.PRNGKey(0))
    after_init = env.reset_traces
    state, _ = trainer.run_chunk(state, 6)
    assert (env.reset_traces > after_init) == (not with_valid)
    # same transitions either way
    np.testing.assert_array_equal(np.asarray(state.buffer.data.obs[:6, 0]), [0, 1, 2, 0, 1, 2])


def test_time_limit_is_terminal_without_truncation_bootstrap():
    # bootstrap_truncation=False: the time-limit end (every third step) is terminal, discount
    # 0, and the row stays in the critic loss (its successor is not used), even without
    # info["next_obs"].
    config = SACConfig(
        num_envs=1, num_timesteps=100, batch_size=4, hidden_sizes=(4,), buffer_size=100,
        learning_starts=50, epochs_per_chunk=6, episode_length=1000, bootstrap_truncation=False,
    )
    trainer = get_trainer(SelfResettingEnv(with_next_obs=False), config)
    state, _ = trainer.run_chunk(trainer.init(jax.random.PRNGKey(0)), 6)
    data = jax.tree.map(lambda x: np.asarray(x[:6]), state.buffer.data)
    np.testing.assert_array_equal(data.discount, [1, 1, 0, 1, 1, 0])
    np.testing.assert_array_equal(data.weight, np.ones(6))


def test_mask_truncated_leaves_time_limit_rows_out_of_the_critic_loss():
    # SACConfig.mask_truncated (as Brax): the time-limit rows (every third) keep discount 1 but
    # get weight 0; the default bootstraps them with weight 1.
    config = SACConfig(
        num_envs=1, num_timesteps=100, batch_size=4, hidden_sizes=(4,), buffer_size=100,
        learning_starts=50, epochs_per_chunk=6, episode_length=1000,
    )
    for mask, weight in ((False, [1, 1, 1, 1, 1, 1]), (True, [1, 1, 0, 1, 1, 0])):
        trainer = get_trainer(SelfResettingEnv(), dataclasses.replace(config, mask_truncated=mask))
        state, _ = trainer.run_chunk(trainer.init(jax.random.PRNGKey(0)), 6)
        data = jax.tree.map(lambda x: np.asarray(x[:6]), state.buffer.data)
        np.testing.assert_array_equal(data.discount, np.ones(6))
        np.testing.assert_array_equal(data.weight, weight)


def test_simultaneous_update_order_computes_every_update_from_the_starting_parameters():
    # update_order="simultaneous" (Brax's order): one gradient step equals Adam on each loss's
    # gradient at the step's starting actor, critics and temperature, with the keys split in
    # three (temperature sample, next action, actor sample). The sequential default's actor
    # reads the updated critics, so its actor differs.
    import optax

    config = SACConfig(num_envs=2, num_timesteps=100, batch_size=8, hidden_sizes=(8,),
                       buffer_size=100, learning_starts=8, learning_rate=1e-2, episode_length=1000)
    env = SelfResettingEnv()
    trainer = get_trainer(env, dataclasses.replace(config, update_order="simultaneous"))
    s = trainer.init(jax.random.PRNGKey(0))
    obs_size, act_size = trainer.networks.observation_size, trainer.networks.action_size
    k = jax.random.split(jax.random.PRNGKey(1), 4)
    batch = replay.Transition(
        obs=jax.random.normal(k[0], (8, obs_size)), action=jnp.tanh(jax.random.normal(k[1], (8, act_size))),
        reward=jax.random.normal(k[2], (8,)), discount=jnp.ones(8), weight=jnp.ones(8),
        next_obs=jax.random.normal(k[3], (8, obs_size)),
    )
    carry = (s.actor_params, s.critic_params, s.target_critic_params, s.actor_opt_state,
             s.critic_opt_state, s.alpha_opt_state, s.log_alpha)
    key = jax.random.PRNGKey(2)
    (actor, critic, _, _, _, _, log_alpha), _ = trainer._gradient_step(carry, (batch, key))

    nets, shape = trainer.networks, (8, act_size)
    key_alpha, key_next, key_pi = jax.random.split(key, 3)
    mean, log_std = nets.actor_apply(s.actor_params, batch.obs)
    log_prob = sample_squashed(mean, log_std, jax.random.normal(key_alpha, shape))[1]
    g_alpha = jax.grad(losses.alpha_loss)(s.log_alpha, log_prob, trainer.target_entropy)
    g_critic = jax.grad(lambda p: losses.critic_loss(
        p, s.target_critic_params, s.actor_params, s.log_alpha, batch,
        jax.random.normal(key_next, shape), networks=nets, discount=config.discount)[0])(s.critic_params)
    g_actor = jax.grad(lambda p: losses.actor_loss(
        p, s.critic_params, s.log_alpha, batch.obs, jax.random.normal(key_pi, shape),
        networks=nets)[0])(s.actor_params)

    def adam(opt, grads, params, state):
        updates, _ = opt.update(grads, state, params)
        return optax.apply_updates(params, updates)

    want_actor = adam(trainer.actor_opt, g_actor, s.actor_params, s.actor_opt_state)
    want_critic = adam(trainer.critic_opt, g_critic, s.critic_params, s.critic_opt_state)
    want_alpha = adam(trainer.alpha_opt, g_alpha, s.log_alpha, s.alpha_opt_state)
    close = lambda a, b: jax.tree.map(lambda x, y: np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-7), a, b)  # noqa: E731
    close(actor, want_actor)
    close(critic, want_critic)
    close(log_alpha, want_alpha)

    sequential = get_trainer(env, config)
    (seq_actor, *_), _ = sequential._gradient_step(carry, (batch, key))
    moved = lambda a, b: max(float(np.abs(x - y).max()) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))  # noqa: E731
    assert moved(seq_actor, want_actor) > 1e-6, "the sequential actor should read the updated critics"


def test_hook_explore_mask_gives_those_envs_random_actions():
    # EpisodeHook.explore: the masked env acts uniformly at random after learning_starts; the
    # other env's action is the policy's, the same as in a run without the mask. Checked at the
    # first policy epoch, where both runs still hold the same parameters (all data so far was
    # random in both).
    from mjxassembly.sac.train import EpisodeHook

    class ExploreSecond(EpisodeHook):
        def explore(self, extra):
            return jnp.asarray([False, True])

    config = SACConfig(
        num_envs=2, num_timesteps=100, batch_size=4, hidden_sizes=(4,), buffer_size=100,
        learning_starts=8, epochs_per_chunk=5, episode_length=1000,
    )
    env = SelfResettingEnv()
    runs = []
    for hook in (None, ExploreSecond()):
        trainer = get_trainer(env, config, hook)
        state, _ = trainer.run_chunk(trainer.init(jax.random.PRNGKey(0)), 5)
        runs.append(np.asarray(state.buffer.data.action[:10]))
    plain, masked = runs
    np.testing.assert_array_equal(masked[:8], plain[:8])  # random phase: identical
    np.testing.assert_array_equal(masked[8], plain[8])  # env 0 at epoch 4: the policy's action
    assert not np.allclose(masked[9], plain[9])  # env 1: a uniform draw instead


def test_policy_prefill_samples_the_initial_policy_before_learning_starts():
    # SACConfig.prefill="policy" (as Brax): the actions before learning_starts are the initial
    # actor's samples, here with a std of about 1e-5 so they equal tanh(mean) of their
    # observations; the default draws them uniformly, which are not.
    config = SACConfig(
        num_envs=2, num_timesteps=100, batch_size=4, hidden_sizes=(4,), buffer_size=100,
        learning_starts=40, epochs_per_chunk=5, episode_length=1000, log_std_bounds=(-12.0, -11.0),
    )
    env = SelfResettingEnv()
    gap = {}
    for prefill in ("uniform", "policy"):
        trainer = get_trainer(env, dataclasses.replace(config, prefill=prefill))
        state, _ = trainer.run_chunk(trainer.init(jax.random.PRNGKey(0)), 5)
        data = jax.tree.map(lambda x: np.asarray(x[:10]), state.buffer.data)
        mean, _ = trainer.networks.actor_apply(state.actor_params, jnp.asarray(data.obs, jnp.float32))
        gap[prefill] = np.abs(data.action - np.tanh(np.asarray(mean))).max()
    assert gap["policy"] < 1e-3 and gap["uniform"] > 0.1, gap


def test_scripted_exploration_replaces_the_uniform_actions_of_its_share_of_envs():
    # SACConfig.scripted_fraction = 0.5 of 4 envs: envs 0 and 1 take ReachEnv.scripted_action
    # (a noisy move at the nearest goal) in the random phase and reach a goal in most
    # episodes; envs 2 and 3 keep the uniform draws of a run without it, transition for
    # transition. Buffer row = epoch * num_envs + env; in ReachEnv only success is terminal.
    env = ReachEnv(ReachConfig(num_goals=4))
    base = SACConfig(num_envs=4, num_timesteps=4000, batch_size=8, hidden_sizes=(8,),
                     buffer_size=2000, learning_starts=2000, epochs_per_chunk=400,
                     episode_length=50, success_window=2000)
    data, windows = {}, {}
    for fraction in (0.0, 0.5):
        trainer = get_trainer(env, dataclasses.replace(base, scripted_fraction=fraction))
        state, _ = trainer.run_chunk(trainer.init(jax.random.PRNGKey(0)), 400)
        assert int(state.buffer.size) == 1600  # all of it in the random phase
        windows[fraction] = state.window
        data[fraction] = jax.tree.map(lambda x: np.asarray(x[:1600]).reshape(400, 4, *x.shape[1:]),
                                      state.buffer.data)
    plain, mixed = data[0.0], data[0.5]
    np.testing.assert_array_equal(mixed.action[:, 2:], plain.action[:, 2:])
    np.testing.assert_array_equal(mixed.reward[:, 2:], plain.reward[:, 2:])
    assert not np.allclose(mixed.action[:, :2], plain.action[:, :2])
    successes = (mixed.discount == 0).sum(axis=0)
    uniform = (plain.discount == 0).sum(axis=0)
    # a goal is 0.0-1.4 m away at 0.1 m a step: scripted episodes take a few steps each
    assert successes[:2].min() >= 40 and successes[:2].min() >= 5 * max(uniform.max(), 1)
    # The scripted episodes stay out of the success window (LR strategy, curriculum), which is
    # long enough to hold every episode here: its successes are exactly envs 2 and 3's.
    w = windows[0.5]
    assert int(w.count) < int(windows[0.0].count)
    assert round(float(w.success_rate()) * int(w.count)) == int(uniform[2:].sum())
    assert round(float(windows[0.0].success_rate()) * int(windows[0.0].count)) == int(uniform.sum())


def test_scripted_exploration_needs_an_env_that_scripts():
    with pytest.raises(ValueError, match="scripted_action"):
        get_trainer(PendulumEnv(), SACConfig(num_timesteps=100, learning_starts=10,
                                             scripted_fraction=0.5))


# ----- success window and LR strategy ------------------------------------------------------


def test_scan_while_alive_equals_the_full_scan_and_stops_when_all_are_done():
    lifetimes = jnp.array([3, 1, 5])  # env i is done after lifetimes[i] steps

    def step(carry, x):
        t, alive, total, iterations = carry
        total = total + alive * x  # recorded only while alive
        alive = alive * (t + 1 < lifetimes)
        return t + 1, alive, total, iterations + 1

    xs = jnp.arange(1.0, 11.0)  # 10-step limit
    init = (0, jnp.ones(3), jnp.zeros(3), 0)
    full, _ = jax.lax.scan(lambda c, x: (step(c, x), None), init, xs)
    early = jax.jit(lambda c: scan_while_alive(step, c, 10, lambda c: c[1], xs=xs))(init)
    np.testing.assert_array_equal(early[2], full[2])
    np.testing.assert_array_equal(early[2], [1 + 2 + 3, 1, 1 + 2 + 3 + 4 + 5])
    assert int(full[3]) == 10 and int(early[3]) == 5  # the longest episode, not the limit
    capped = scan_while_alive(step, init, 2, lambda c: c[1], xs=xs)
    np.testing.assert_array_equal(capped[2], [1 + 2, 1, 1 + 2])


def test_episode_window_keeps_the_last_w_outcomes():
    w = EpisodeWindow.empty(4)
    w = w.push(jnp.array([True, False, True]), jnp.array([1.0, 9.0, 0.0]), jnp.array([1.0, 9.0, 2.0]))
    assert int(w.count) == 2 and float(w.success_rate()) == 0.5  # (1 + 0) / 2
    # 5 finished at once into a window of 4: the oldest (3.0) and the earlier ones roll out.
    w = w.push(jnp.ones(5, bool), jnp.array([1.0, 1.0, 1.0, 0.0, 1.0]), jnp.arange(3.0, 8.0))
    assert int(w.count) == 4
    assert sorted(np.asarray(w.returns).tolist()) == [4.0, 5.0, 6.0, 7.0]
    assert float(w.success_rate()) == 0.75  # outcomes of returns 4..7: 1, 1, 0, 1


def _lr_trace(env, steps, hook=None):
    config = SACConfig(
        num_envs=1, num_timesteps=steps, batch_size=4, hidden_sizes=(4,), buffer_size=steps,
        learning_starts=steps - 1, learning_rate=1e-3, epochs_per_chunk=1, num_eval_envs=2,
        episode_length=2,
    )
    trace = []
    train(env, config, hook=hook, progress_fn=lambda s, m: trace.append(
        (s, m["training/learning_rate"], m["training/success_rate"], m.get("training/lr_event"))
    ))
    return trace


def test_lr_drops_twice_once_100_episodes_all_succeed():
    trace = _lr_trace(ScriptedEnv(success_prob=1.0), 102)
    lrs = [lr for _, lr, _, _ in trace]
    # One-step episodes: 99 episodes do not fill the window, the 100th does (rate 1.0 passes
    # 0.75 and 0.95): 1e-3 * 0.5 * 0.2 = 1e-4, logged once.
    assert lrs[98] == pytest.approx(1e-3)
    assert lrs[99] == pytest.approx(1e-4)
    assert [s for s, _, _, event in trace if event] == [100]


def test_lr_drops_once_between_thresholds():
    trace = _lr_trace(ScriptedEnv(success_prob=0.85), 300)
    _, lr, rate, _ = trace[-1]
    assert 0.75 <= rate < 0.95
    assert lr == pytest.approx(5e-4)  # 1e-3 * 0.5


def test_lr_strategy_reads_the_hooks_success_rate():
    # EpisodeHook.lr_success replaces the trainer's window (a curriculum: the current stage's
    # episodes only): every episode succeeds, but the hook reports 0.8 -> one drop, not two
    from mjxassembly.sac.train import EpisodeHook

    class Reports80(EpisodeHook):
        def lr_success(self, extra, window):
            return jnp.float32(0.8), window.full()

    trace = _lr_trace(ScriptedEnv(success_prob=1.0), 102, Reports80())
    assert trace[-1][2] == 1.0 and trace[-1][1] == pytest.approx(5e-4)
    assert [s for s, _, _, event in trace if event] == [100]


# ----- NaN guard ---------------------------------------------------------------------------


def test_non_finite_transitions_never_enter_the_buffer():
    env = ScriptedEnv(episode_steps=3, nan_prob=0.3)
    config = SACConfig(
        num_envs=8, num_timesteps=800, batch_size=16, hidden_sizes=(8,), buffer_size=1000,
        learning_starts=64, epochs_per_chunk=100, num_eval_envs=2, episode_length=3,
    )
    trainer_metrics = []
    params, metrics = train(env, config, progress_fn=lambda s, m: trainer_metrics.append(m))
    dropped = sum(m["training/dropped_transitions"] for m in trainer_metrics)
    assert dropped > 0
    assert all(np.isfinite(x).all() for x in jax.tree.leaves(params))
    assert np.isfinite(metrics["training/critic_loss"])


def test_non_finite_loss_stops_training_and_keeps_the_last_checkpoint(tmp_path):
    from mjxassembly.memory import SACCheckpointer

    env = ScriptedEnv(episode_steps=10_000, explode_at=60)
    config = SACConfig(
        num_envs=1, num_timesteps=400, batch_size=16, hidden_sizes=(8,), buffer_size=1000,
        learning_starts=10, epochs_per_chunk=20, checkpoint_interval=20, num_eval_envs=2,
        episode_length=100_000,
    )
    with pytest.raises(NonFiniteError, match=str(tmp_path)):
        train(env, config, checkpoint_dir=str(tmp_path))
    ckpt = SACCheckpointer(tmp_path)
    last = ckpt.latest_step()
    assert last is not None and 20 <= last <= 60  # rewards explode from step 60 on
    meta = ckpt.read_metadata()
    assert meta["env_steps"] == last
    ckpt.close()


# ----- learning ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pendulum_run():
    return train(PENDULUM, PENDULUM_CONFIG)


def test_pendulum_is_solved_in_5000_steps(pendulum_run):
    params, metrics = pendulum_run
    # Random policy: about -1200; RL Zoo SAC after 20k steps: -157 +- 89.
    assert metrics["eval/episode_reward"] > -300
    assert metrics["steps_per_second"] > 0 and metrics["env_steps"] == 5000
    policy = make_inference_fn(PENDULUM_CONFIG, 3, 1)
    action = policy(params, jnp.array([[1.0, 0.0, 0.0]]))
    assert action.shape == (1, 1) and abs(float(action[0, 0])) <= 1.0


def test_same_seed_repeats_and_seeds_differ():
    config = pendulum_config(num_timesteps=1000)
    a, _ = train(PENDULUM, config)
    b, _ = train(PENDULUM, config)
    c, _ = train(PENDULUM, dataclasses.replace(config, seed=1))
    leaves = lambda p: jax.tree.leaves(p)
    assert all(np.array_equal(x, y) for x, y in zip(leaves(a), leaves(b)))
    assert not all(np.array_equal(x, y) for x, y in zip(leaves(a), leaves(c)))


def test_no_evaluation_trains_the_same_and_compiles_none():
    # num_eval_envs 0: no evaluation program and no eval/ metrics; evaluations use their own
    # keys and leave the training state alone, so the parameters are those of a run with them
    config = pendulum_config(num_timesteps=1000, eval_interval=500)
    a, with_eval = train(PENDULUM, config)
    b, without = train(PENDULUM, dataclasses.replace(config, num_eval_envs=0))
    assert all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))
    assert "eval/episode_reward" in with_eval
    assert not [k for k in without if k.startswith("eval/")] and without["env_steps"] == 1000
    trainer = get_trainer(PENDULUM, dataclasses.replace(config, num_eval_envs=0))
    state = trainer.init(jax.random.PRNGKey(0))
    trainer.compile_evaluate(state.actor_params, jax.random.PRNGKey(1))
    assert trainer._evaluate_compiled is None
    with pytest.raises(ValueError, match="num_eval_envs is 0"):
        trainer.evaluate(state.actor_params, jax.random.PRNGKey(1))
    with pytest.raises(ValueError, match="num_eval_envs must be a non-negative integer"):
        pendulum_config(num_eval_envs=-1)
    from mjxassembly.sac import presets

    none = presets.sac_config(presets.INSTALLATION, "cpu", 4000, evaluations=0)
    assert (none.num_eval_envs, none.eval_interval) == (0, 0)
    assert presets.sac_config(presets.INSTALLATION, "cpu", 4000).num_eval_envs > 0
    with pytest.raises(ValueError, match="evaluations >= 0"):
        presets.sac_config(presets.INSTALLATION, "cpu", 4000, evaluations=-1)


def test_fused_optimizer_runs_the_same_adam_on_a_flat_vector():
    # optax.flatten changes the kernels, not the arithmetic: three Adam steps of the trainer's
    # optimisers on the same gradients give the same parameters, leaf by leaf or flat
    config = pendulum_config(num_timesteps=1000)
    plain = get_trainer(PENDULUM, config)
    fused = get_trainer(PENDULUM, dataclasses.replace(config, fused_optimizer=True))
    params = plain.init(jax.random.PRNGKey(0)).critic_params
    keys = iter(jax.random.split(jax.random.PRNGKey(1), 3 * len(jax.tree.leaves(params))))
    grads = [jax.tree.map(lambda p: jax.random.normal(next(keys), p.shape), params) for _ in range(3)]
    out = []
    for trainer in (plain, fused):
        p, state = params, trainer.critic_opt.init(params)
        assert float(state.hyperparams["learning_rate"]) == pytest.approx(config.learning_rate)  # set per epoch
        for g in grads:
            updates, state = trainer.critic_opt.update(g, state, p)
            p = jax.tree.map(lambda a, b: a + b, p, updates)
        out.append(p)
    for x, y in zip(jax.tree.leaves(out[0]), jax.tree.leaves(out[1])):
        np.testing.assert_allclose(x, y, rtol=1e-6, atol=1e-7)
    assert not all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(params), jax.tree.leaves(out[0])))
    # and a run with it trains end to end
    trained, metrics = train(PENDULUM, dataclasses.replace(config, fused_optimizer=True))
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(trained)) and metrics["env_steps"] == 1000


def test_reach_success_is_tracked_and_learned():
    config = SACConfig(
        num_envs=4, num_timesteps=8000, batch_size=64, hidden_sizes=(64, 64),
        learning_rate=1e-3, alpha_learning_rate=1e-3, grad_updates_per_step=4,
        buffer_size=10_000, learning_starts=200, episode_length=50, epochs_per_chunk=250,
        num_eval_envs=32, success_window=20,
    )
    _, metrics = train(ReachEnv(), config)
    assert metrics["eval/success_rate"] >= 0.9
    assert metrics["training/success_rate"] >= 0.75
    assert metrics["training/learning_rate"] < 1e-3  # the LR strategy kicked in


def test_softplus_std_head_is_brax_s():
    # std_param="softplus" (Brax's head): std = softplus(raw) + 0.001, so a zero last layer gives
    # log(log 2 + 0.001) = -0.3651 for every action; the default clamps into log_std_bounds.
    nets = make_networks(5, 3, hidden_sizes=(8,), std_param="softplus")
    actor_params, _ = nets.init(jax.random.PRNGKey(0))
    zeroed = jax.tree_util.tree_map_with_path(
        lambda path, x: jnp.zeros_like(x) if "Dense_1" in jax.tree_util.keystr(path) else x, actor_params)
    _, log_std = nets.actor_apply(zeroed, jnp.ones((4, 5)))
    np.testing.assert_allclose(log_std, np.log(np.log(2.0) + 0.001), rtol=1e-6)
    _, log_std = make_networks(5, 3, hidden_sizes=(8,)).actor_apply(zeroed, jnp.ones((4, 5)))
    np.testing.assert_allclose(log_std, -1.5, rtol=1e-6)  # midpoint of (-5, 2)
    with pytest.raises(ValueError, match="std_param"):
        make_networks(5, 3, std_param="exp")
    with pytest.raises(ValueError, match="std_param"):
        SACConfig(std_param="exp")
