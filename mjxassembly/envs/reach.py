"""A point mass that must reach a goal in the plane: a seconds-fast learning check for SAC.

Not a task of the thesis: a tiny stand-in with the same interface as the installation env
(``metrics["success"]``, terminal success, time-limit truncation) so the trainer's success
tracking and learning can be tested on a CPU in seconds. With ``num_goals > 1`` any of several
goals will do and their rows are shuffled every step, as the installation task's 29 connectors
(thesis Sec. 3.4.5): the small version of the problem `mjxassembly.sac.networks.SetEncoder`
is for.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State


@dataclasses.dataclass(frozen=True)
class ReachConfig:
    """Point-mass reach settings.

    Attributes:
        arena: half width of the square arena [-arena, arena]^2, m.
        max_step: displacement for action 1.0 per step, m.
        goal_radius: success when the distance to the goal is below this, m.
        max_episode_steps: time limit in steps (truncation).
        num_goals: goals per episode; reaching any one succeeds. With more than one their
            observation rows come in a new random order every step.
    """

    arena: float = 1.0
    max_step: float = 0.1
    goal_radius: float = 0.1
    max_episode_steps: int = 50
    num_goals: int = 1

    def __post_init__(self):
        for name in ("arena", "max_step", "goal_radius", "max_episode_steps", "num_goals"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ReachConfig.{name} must be positive, got {getattr(self, name)}")
        if int(self.num_goals) != self.num_goals:
            raise ValueError(f"ReachConfig.num_goals must be an int, got {self.num_goals}")


class ReachEnv(Env):
    """Observation ``[pos (2), goal_1 - pos (2), ..., goal_K - pos (2)]`` (``K = num_goals``,
    goal rows shuffled every step when ``K > 1``), action ``[2]`` in [-1, 1] (displacement).

    Reward ``-min_k |goal_k - pos|`` (m) per step; reaching a goal ends the episode (terminal,
    with ``metrics["success"] = 1``); otherwise the episode is truncated after
    ``max_episode_steps``.
    """

    def __init__(self, config: ReachConfig | None = None):
        self.config = config if config is not None else ReachConfig()

    @property
    def observation_size(self) -> int:
        return 2 + 2 * self.config.num_goals

    @property
    def goal_set(self) -> tuple[int, int, int]:
        """``(start, count, width)`` of the goal rows in the observation
        (``SACConfig.set_slice``)."""
        return 2, int(self.config.num_goals), 2

    @property
    def action_size(self) -> int:
        return 2

    @property
    def backend(self) -> str:
        return "jax"

    def _observe(self, pos: jax.Array, goals: jax.Array, key: jax.Array | None) -> jax.Array:
        rel = goals - pos
        if key is not None:
            rel = jax.random.permutation(key, rel)
        return jnp.concatenate([pos, rel.reshape(-1)])

    def reset(self, rng: jax.Array) -> State:
        a = self.config.arena
        k = int(self.config.num_goals)
        key_pos, key_goal = jax.random.split(rng)
        key_obs = jax.random.fold_in(rng, 1) if k > 1 else None  # shuffles the goal rows
        pos = jax.random.uniform(key_pos, (2,), minval=-a, maxval=a)
        goals = jax.random.uniform(key_goal, (k, 2), minval=-a, maxval=a)
        zero = jnp.zeros(())
        info = {"elapsed_steps": jnp.zeros((), jnp.int32), "truncation": zero}
        if key_obs is not None:
            info["key"] = key_obs
        return State(
            pipeline_state=jnp.concatenate([pos, goals.reshape(-1)]),
            obs=self._observe(pos, goals, key_obs),
            reward=zero,
            done=zero,
            metrics={"success": zero},
            info=info,
        )

    def scripted_action(self, state: State, key: jax.Array) -> jax.Array:
        """A noisy move at the nearest goal (``SACConfig.scripted_fraction``): full speed, the
        last step shortened to land on it, plus Gaussian noise of 0.3 per entry, clipped."""
        c = self.config
        pos, goals = state.pipeline_state[:2], state.pipeline_state[2:].reshape(-1, 2)
        rel = goals - pos
        dist = jnp.linalg.norm(rel, axis=-1)
        k = jnp.argmin(dist)
        action = rel[k] / jnp.maximum(dist[k], 1e-9) * jnp.minimum(1.0, dist[k] / c.max_step)
        return jnp.clip(action + 0.3 * jax.random.normal(key, (2,), action.dtype), -1.0, 1.0)

    def step(self, state: State, action: jax.Array) -> State:
        c = self.config
        pos, goals = state.pipeline_state[:2], state.pipeline_state[2:].reshape(-1, 2)
        pos = jnp.clip(pos + c.max_step * jnp.clip(action, -1.0, 1.0), -c.arena, c.arena)
        dist = jnp.min(jnp.linalg.norm(goals - pos, axis=-1))
        success = (dist < c.goal_radius).astype(jnp.float32)
        steps = state.info["elapsed_steps"] + 1
        truncation = (1.0 - success) * (steps >= c.max_episode_steps)
        info = {**state.info, "elapsed_steps": steps, "truncation": truncation}
        key = None
        if "key" in info:
            info["key"], key = jax.random.split(info["key"])
        return state.replace(
            pipeline_state=jnp.concatenate([pos, goals.reshape(-1)]),
            obs=self._observe(pos, goals, key),
            reward=-dist,
            done=jnp.maximum(success, truncation),
            metrics={"success": success},
            info=info,
        )
