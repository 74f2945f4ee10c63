"""Shared SAC test setup: one env instance and one config, so test modules reuse one compiled
trainer (`mjxassembly.sac.get_trainer` caches by env and config)."""

import dataclasses

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State

from mjxassembly.envs.pendulum import PendulumEnv
from mjxassembly.sac import SACConfig

PENDULUM = PendulumEnv()

PENDULUM_CONFIG = SACConfig(
    num_envs=1,
    num_timesteps=5_000,
    batch_size=64,
    hidden_sizes=(64, 64),
    learning_rate=1e-3,
    alpha_learning_rate=1e-3,
    buffer_size=10_000,
    learning_starts=100,
    episode_length=200,
    epochs_per_chunk=500,
    num_eval_envs=8,
)
"""Solves Pendulum-v1 to about -170 in 5,000 steps (measured on this CPU: seeds 0, 1)."""


def pendulum_config(**changes) -> SACConfig:
    return dataclasses.replace(PENDULUM_CONFIG, **changes)


class ScriptedEnv(Env):
    """Episodes of ``episode_steps`` steps whose outcome is fixed at reset.

    ``u ~ U(0, 1)`` is drawn at reset; the episode succeeds if ``u < success_prob``; its
    observations are NaN if ``u > 1 - nan_prob``; rewards become 3e38 (finite, but their squares
    overflow in the critic loss) once the episode step reaches ``explode_at``.
    """

    def __init__(self, episode_steps=1, success_prob=1.0, nan_prob=0.0, explode_at=None):
        self.episode_steps = episode_steps
        self.success_prob = success_prob
        self.nan_prob = nan_prob
        self.explode_at = explode_at

    observation_size = 2
    action_size = 1
    backend = "jax"

    def _obs(self, u, t):
        obs = jnp.stack([u, t / self.episode_steps])
        return jnp.where(u > 1.0 - self.nan_prob, jnp.nan, obs)

    def reset(self, rng: jax.Array) -> State:
        u = jax.random.uniform(rng)
        zero = jnp.zeros(())
        return State(
            pipeline_state=jnp.stack([u, zero]),
            obs=self._obs(u, zero),
            reward=zero,
            done=zero,
            metrics={"success": zero},
            info={"truncation": zero},
        )

    def step(self, state: State, action: jax.Array) -> State:
        u, t = state.pipeline_state[0], state.pipeline_state[1] + 1.0
        done = (t >= self.episode_steps).astype(jnp.float32)
        reward = -jnp.abs(action[0] - u)
        if self.explode_at is not None:
            reward = jnp.where(t >= self.explode_at, 3e38, reward)
        return state.replace(
            pipeline_state=jnp.stack([u, t]),
            obs=self._obs(u, t),
            reward=reward,
            done=done,
            metrics={"success": done * (u < self.success_prob)},
        )


class SelfResettingEnv(Env):
    """Counts steps 1, 2, 3 and starts over by itself (``auto_reset = True``), like the
    installation env: after the time-limit step the returned ``obs`` is the new episode's
    ``[0]`` while ``info["next_obs"]`` holds the true successor ``[3]``;
    ``info["truncation"]`` is 1 there. With ``with_valid`` it also reports ``info["valid"]``
    (it repairs its own broken transitions, as the installation env does).
    ``reset_traces`` counts how often ``reset`` was traced or run."""

    auto_reset = True
    observation_size = 1
    action_size = 1
    backend = "jax"

    def __init__(self, with_next_obs=True, with_valid=False):
        self.with_next_obs = with_next_obs
        self.with_valid = with_valid
        self.reset_traces = 0

    def _info(self, info):
        if self.with_valid:
            info["valid"] = jnp.ones(())
        return info

    def reset(self, rng: jax.Array) -> State:
        self.reset_traces += 1
        zero = jnp.zeros(())
        info = self._info({"truncation": zero})
        if self.with_next_obs:
            info["next_obs"] = jnp.zeros(1)
        return State(pipeline_state=zero, obs=jnp.zeros(1), reward=zero, done=zero, metrics={},
                     info=info)

    def step(self, state: State, action: jax.Array) -> State:
        t = state.pipeline_state + 1.0
        done = (t >= 3).astype(jnp.float32)
        info = self._info({"truncation": done})
        if self.with_next_obs:
            info["next_obs"] = t[None]
        t_new = jnp.where(done > 0, 0.0, t)
        return state.replace(pipeline_state=t_new, obs=t_new[None], reward=-t, done=done,
                             info=info)
