"""Soft Actor-Critic training with a compiled epoch (Haarnoja et al. 2019, Alg. 1).

One *epoch* is: act in every env once (uniform random actions until ``learning_starts``
transitions are stored, then samples of the squashed-Gaussian policy), insert the transitions
into the device ring buffer, then ``grad_updates_per_step`` gradient steps in ``lax.scan``.
A *chunk* of epochs is scanned again and compiled once, with the whole `TrainingState` donated,
so the buffer and parameters are updated in place. The Python loop in `train` is host code: it
only runs chunks, evaluates, logs through ``progress_fn`` and checkpoints.

The learning rate follows the thesis strategy (Sec. 3.5.2, Fig. 21): it starts at
``learning_rate`` and is lowered by ``lr_factors`` when the success rate over the last
``success_window`` (100) episodes passes each of ``lr_thresholds`` (0.75, 0.95). The success of
an episode is the env's ``metrics["success"]`` on its last step; envs without that metric keep
the initial learning rate. The outcomes ring lives on the device and the rate is written into
the optimiser state (``optax.inject_hyperparams``), so nothing recompiles when it changes.

Episode ends: ``state.done`` ends an episode; ``info["truncation"]`` (Brax's convention) marks
a time-limit end, which is bootstrapped (unless ``bootstrap_truncation`` is off), while any other
end is terminal. Envs that do not reset
themselves are reset here with fresh keys; envs that do (Brax's ``AutoResetWrapper``, or an env
with ``auto_reset = True`` such as `mjxassembly.envs.installation.InstallationEnv`) keep their
own reset. Their ``obs`` after ``done`` belongs to the new episode, so the stored successor is
``info["next_obs"]`` when the env provides it; otherwise the critic loss ignores their truncated
transitions. A transition with a non-finite value, or with ``info["valid"] == 0``, is never
stored, and its episode is not counted. A self-resetting env gets a reset from the trainer only
where its new state is non-finite, and none at all if it reports ``info["valid"]``: such an env
(the installation env) restarts the envs it flags inside its own step.

Devices: the same program runs on 1..D devices of a 1-D mesh (`mjxassembly.sharding`; ``devices``
of `train` / `Trainer` restricts D). The env batch, the per-env counters and the replay buffer's
rows are split over the devices, the networks, optimiser states and the hook's state are
replicated, and each minibatch is split along its batch axis, so every device computes the
gradients of its slice and XLA's partitioner all-reduces them (the mean over the global
minibatch). Random numbers are drawn for the global batch (actions, resets, minibatch indices),
and the buffer keeps its global ring order (`mjxassembly.sac.buffer`), so D devices compute the
one-device result up to the summation order of the batch reductions. ``num_envs``,
``buffer_size``, ``batch_size`` and ``num_eval_envs`` must be divisible by D.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import logging
import math
import time
from typing import Any, Callable, Mapping

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.envs.base import Env, State
from brax.envs.wrappers.training import AutoResetWrapper
from jax.sharding import PartitionSpec as P

from mjxassembly import sharding
from mjxassembly.sac import buffer as replay
from mjxassembly.sac import losses
from mjxassembly.sac.networks import (
    STD_PARAMS,
    Params,
    SACNetworks,
    check_set_slice,
    make_networks,
    sample_squashed,
)

_log = logging.getLogger(__name__)

ProgressFn = Callable[[int, Mapping[str, float]], None]
PolicyParamsFn = Callable[[int, Mapping[str, float], Any], None]


CHOICE_FIELDS = {
    "std_param": STD_PARAMS,
    "alpha_loss": losses.ALPHA_LOSSES,
    "update_order": ("sequential", "simultaneous"),
    "prefill": ("uniform", "policy"),
}
"""`SACConfig`'s fields that take one of a few names, and those names."""


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """Soft Actor-Critic settings. Defaults follow the thesis (Sec. 3.5.2) where it gives one.

    Attributes:
        num_envs: environments stepped in parallel; one epoch collects ``num_envs`` transitions.
        num_timesteps: total environment steps to train for (rounded up to whole epochs).
        batch_size: minibatch size of each gradient step (thesis: 256).
        hidden_sizes: hidden layer widths shared by actor and critics (thesis: 400 x 300).
        set_slice: ``(start, count, width)`` of an unordered set of observation rows that actor
            and critics read through an order-invariant `~mjxassembly.sac.networks.SetEncoder`
            (the installation task's connectors: ``installation_task.CONNECTOR_SET``); ``()``
            (default): plain MLPs on the flat observation, as the thesis.
        set_hidden_sizes: widths of the per-row layers of the set encoder.
        learning_rate: initial Adam learning rate of actor and critics.
        alpha_learning_rate: Adam learning rate of log(alpha) (not lowered by the LR strategy).
        discount: gamma (thesis: 0.99).
        tau: Polyak rate of the target critics (thesis: 0.02).
        reward_scale: factor applied to rewards in the critic target.
        bootstrap_truncation: whether a time-limit end (``info["truncation"]`` or
            ``episode_length``) is bootstrapped through its successor (True, for a limit that
            only cuts an unbounded task into episodes) or is terminal like any other end
            (False, for a task whose horizon is part of it, e.g. the installation task, whose
            rewards R2/R3 count the steps left to the limit, Eq. (3-12) of the thesis, and
            whose every step pays a positive reward: bootstrapped, never ending is worth about
            as much as succeeding).
        mask_truncated: leave bootstrapped time-limit transitions out of the critic loss (weight
            0), as Brax's SAC, instead of bootstrapping them through their successor (False,
            default). Needs ``bootstrap_truncation`` (without it they are terminal).
        buffer_size: replay capacity in transitions (thesis: 10^6).
        obs_dtype: storage dtype of buffered observations: "float32", "bfloat16" or "float16".
        learning_starts: stored transitions before gradient steps begin; until then actions are
            uniform random in [-1, 1] (see ``prefill``).
        prefill: the actions until ``learning_starts``: "uniform" (default, as SB3 and the
            thesis) draws them uniformly in [-1, 1] (mean |a| 0.5), "policy" samples the
            initial policy, as Brax's SAC fills its buffer (mean |a| about 0.17 at the default
            ``log_std_bounds``, std 0.22 before the squash; 0.44 at Brax's initial std 0.69).
            With "policy" there are no uniform draws before ``learning_starts`` for
            ``scripted_fraction`` to replace: it acts only where the hook's ``explore`` asks.
        scripted_fraction: share of the envs (the first ``round(f * num_envs)``) whose
            exploration actions -- before ``learning_starts`` and where the hook's ``explore``
            asks for them -- come from the env's ``scripted_action(state, key) -> [A]`` (e.g.
            `InstallationEnv.scripted_action`, a noisy straight approach) instead of uniform
            random actions. 0 (default): uniform only, as the thesis and SB3. Episodes that end on
            a scripted action are not the policy's: they stay out of the success window and the
            hook's episode counts (LR strategy, curriculum advancement), and count only in
            ``training/episodes``.
        grad_updates_per_step: gradient steps per epoch (per ``num_envs`` new transitions).
        target_entropy: entropy target Hbar of the temperature loss; None means -|A|.
        alpha_loss: the temperature loss's form, `mjxassembly.sac.losses.alpha_loss`:
            "log_alpha" (default, as SB3) or "alpha" (Eq. 18 as written, as Brax).
        update_order: the order of one gradient step's updates. "sequential" (default, as
            Haarnoja et al.'s Alg. 1 and SB3): the critics, then the actor on the updated
            critics, then the temperature on the actor's sample. "simultaneous" (as Brax's
            SAC): the temperature (on a policy sample of its own), the critics and the actor
            each from the step's starting parameters and temperature.
        init_alpha: initial temperature alpha (> 0).
        log_std_bounds: (min, max) of the actor's log standard deviation.
        std_param: the actor's std head: "log" (default, a log-std clamped smoothly into
            ``log_std_bounds``) or "softplus" (Brax's: ``softplus(raw) + 0.001``, 0.69 at
            the start; the bounds are unused).
        episode_length: time limit in env steps: longer episodes are truncated (bootstrapped)
            by the trainer unless the env resets itself; evaluation rollouts run this long.
        success_window: episodes in the success-rate window of the LR strategy (thesis: 100).
        lr_thresholds: success rates at which the learning rate is lowered (thesis: 0.75, 0.95),
            strictly increasing in (0, 1].
        lr_factors: factor applied to the learning rate at each threshold, in (0, 1]. The thesis
            figure with its values is lost in the text; 0.5 then 0.2 (1e-3 -> 5e-4 -> 1e-4) is
            our choice.
        epochs_per_chunk: epochs compiled into one device call; the host logs between chunks.
        eval_interval: env steps between evaluations (0: only at the end).
        num_eval_envs: parallel episodes of each evaluation; 0: no evaluation at all (the
            metrics hold no ``eval/`` keys and no evaluation program is compiled, e.g. where
            only the training success is measured and the compile is what costs).
        checkpoint_interval: env steps between checkpoints when a checkpoint dir is given
            (0: only at the end).
        max_checkpoints: checkpoints kept on disk.
        seed: seed of the run's PRNG key (when ``train`` gets no key).
        fused_optimizer: run the actor's and the critics' Adam on one flat vector each
            (``optax.flatten``) instead of leaf by leaf: the same arithmetic per parameter in
            fewer, larger kernels (on a GPU small networks are launch-bound). Changes the
            optimiser state's layout, so a run resumes only with the setting it was written with.
    """

    num_envs: int = 1
    num_timesteps: int = 1_000_000
    batch_size: int = 256
    hidden_sizes: tuple[int, ...] = (400, 300)
    set_slice: tuple[int, ...] = ()
    set_hidden_sizes: tuple[int, ...] = (64, 64)
    learning_rate: float = 3e-4
    alpha_learning_rate: float = 3e-4
    discount: float = 0.99
    tau: float = 0.02
    reward_scale: float = 1.0
    bootstrap_truncation: bool = True
    mask_truncated: bool = False
    buffer_size: int = 1_000_000
    obs_dtype: str = "float32"
    learning_starts: int = 1_000
    prefill: str = "uniform"
    scripted_fraction: float = 0.0
    grad_updates_per_step: int = 1
    target_entropy: float | None = None
    alpha_loss: str = "log_alpha"
    update_order: str = "sequential"
    init_alpha: float = 1.0
    log_std_bounds: tuple[float, float] = (-5.0, 2.0)
    std_param: str = "log"
    episode_length: int = 1_000
    success_window: int = 100
    lr_thresholds: tuple[float, ...] = (0.75, 0.95)
    lr_factors: tuple[float, ...] = (0.5, 0.2)
    epochs_per_chunk: int = 200
    eval_interval: int = 0
    num_eval_envs: int = 16
    checkpoint_interval: int = 0
    max_checkpoints: int = 3
    seed: int = 0
    fused_optimizer: bool = False

    def __post_init__(self):
        for name in ("hidden_sizes", "set_slice", "set_hidden_sizes", "log_std_bounds",
                     "lr_thresholds", "lr_factors"):
            object.__setattr__(self, name, tuple(getattr(self, name)))

        def fail(msg: str):
            raise ValueError(f"SACConfig: {msg}")

        for name in ("fused_optimizer", "bootstrap_truncation", "mask_truncated"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                fail(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.mask_truncated and not self.bootstrap_truncation:
            fail("mask_truncated leaves bootstrapped time-limit transitions out of the critic "
                 "loss; with bootstrap_truncation=False they are terminal: set one of them")
        for name, choices in CHOICE_FIELDS.items():
            if getattr(self, name) not in choices:
                fail(f"{name} must be one of {choices}, got {getattr(self, name)!r}")
        for name in (
            "num_envs", "num_timesteps", "batch_size", "buffer_size", "grad_updates_per_step",
            "episode_length", "success_window", "epochs_per_chunk", "max_checkpoints",
        ):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value <= 0:
                fail(f"{name} must be a positive integer, got {value!r}")
        for name in ("learning_starts", "eval_interval", "num_eval_envs", "checkpoint_interval",
                     "seed"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 0:
                fail(f"{name} must be a non-negative integer, got {value!r}")
        for name in ("hidden_sizes", "set_hidden_sizes"):
            sizes = getattr(self, name)
            if not sizes or any(int(h) != h or h <= 0 for h in sizes):
                fail(f"{name} must be a non-empty sequence of positive ints, got {sizes}")
        try:
            check_set_slice(self.set_slice)
        except ValueError as e:
            fail(str(e))
        if self.batch_size > self.buffer_size:
            fail(f"batch_size ({self.batch_size}) is larger than buffer_size ({self.buffer_size})")
        if self.num_envs > self.buffer_size:
            fail(f"num_envs ({self.num_envs}) is larger than buffer_size ({self.buffer_size})")
        if self.learning_starts > self.buffer_size:
            fail(
                f"learning_starts ({self.learning_starts}) is larger than buffer_size "
                f"({self.buffer_size}): training would never start"
            )
        if self.learning_starts >= self.num_timesteps:
            fail(
                f"learning_starts ({self.learning_starts}) >= num_timesteps "
                f"({self.num_timesteps}): no gradient step would happen"
            )
        for name in ("learning_rate", "alpha_learning_rate", "init_alpha", "reward_scale"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                fail(f"{name} must be positive and finite, got {value!r}")
        if not (isinstance(self.scripted_fraction, (int, float)) and not isinstance(self.scripted_fraction, bool)
                and 0.0 <= self.scripted_fraction <= 1.0):
            fail(f"scripted_fraction must be in [0, 1], got {self.scripted_fraction!r}")
        if not 0.0 < self.tau <= 1.0:
            fail(f"tau must be in (0, 1], got {self.tau!r}")
        if not 0.0 <= self.discount <= 1.0:
            fail(f"discount must be in [0, 1], got {self.discount!r}")
        if self.target_entropy is not None and not math.isfinite(self.target_entropy):
            fail(f"target_entropy must be finite or None, got {self.target_entropy!r}")
        if self.obs_dtype not in replay.OBS_DTYPES:
            fail(f"obs_dtype must be one of {replay.OBS_DTYPES}, got {self.obs_dtype!r}")
        if len(self.log_std_bounds) != 2 or not self.log_std_bounds[0] < self.log_std_bounds[1]:
            fail(f"log_std_bounds must be (min, max) with min < max, got {self.log_std_bounds}")
        if len(self.lr_thresholds) != len(self.lr_factors):
            fail(
                f"lr_thresholds {self.lr_thresholds} and lr_factors {self.lr_factors} must have "
                "the same length"
            )
        if any(not 0.0 < t <= 1.0 for t in self.lr_thresholds) or any(
            b <= a for a, b in zip(self.lr_thresholds, self.lr_thresholds[1:])
        ):
            fail(f"lr_thresholds must be strictly increasing in (0, 1], got {self.lr_thresholds}")
        if any(not 0.0 < f <= 1.0 for f in self.lr_factors):
            fail(f"lr_factors must be in (0, 1], got {self.lr_factors}")

    @property
    def num_epochs(self) -> int:
        """Epochs to reach ``num_timesteps`` env steps."""
        return -(-self.num_timesteps // self.num_envs)


def networks_for(config: SACConfig, observation_size: int, action_size: int) -> SACNetworks:
    """The actor and critics ``config`` describes for these sizes (`make_networks`)."""
    return make_networks(
        observation_size, action_size, config.hidden_sizes, config.log_std_bounds,
        set_slice=config.set_slice, set_hidden_sizes=config.set_hidden_sizes,
        std_param=config.std_param,
    )


@flax.struct.dataclass
class EpisodeWindow:
    """Ring of the last W episode outcomes (on the device).

    Attributes:
        success: 1.0 for a successful episode, else 0.0, ``[W]``.
        returns: undiscounted episode returns, ``[W]``.
        write: next slot, int32 ``[]``.
        count: filled slots (at most W), int32 ``[]``.
    """

    success: jax.Array
    returns: jax.Array
    write: jax.Array
    count: jax.Array

    @classmethod
    def empty(cls, size: int) -> "EpisodeWindow":
        zeros = jnp.zeros((size,), jnp.float32)
        return cls(zeros, zeros, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))

    def push(self, finished: jax.Array, success: jax.Array, returns: jax.Array) -> "EpisodeWindow":
        """Append the episodes with ``finished`` set (``[N]`` arrays), in env order."""
        size = self.success.shape[0]
        finished = finished.astype(jnp.int32)
        rank = jnp.cumsum(finished) - 1
        n_new = jnp.sum(finished)
        keep = (finished > 0) & (rank >= n_new - size)
        index = jnp.where(keep, (self.write + rank) % size, size + jnp.arange(finished.shape[0]))
        put = functools.partial(_scatter, index)
        return EpisodeWindow(
            success=put(self.success, success),
            returns=put(self.returns, returns),
            write=(self.write + n_new) % size,
            count=jnp.minimum(self.count + n_new, size),
        )

    def success_rate(self) -> jax.Array:
        return jnp.sum(self.success) / jnp.maximum(self.count, 1)

    def mean_return(self) -> jax.Array:
        return jnp.sum(self.returns) / jnp.maximum(self.count, 1)

    def full(self) -> jax.Array:
        return self.count >= self.success.shape[0]


def _scatter(index: jax.Array, store: jax.Array, values: jax.Array) -> jax.Array:
    return store.at[index].set(values.astype(store.dtype), mode="drop", unique_indices=True)


class EpisodeHook:
    """Extension point for a curriculum (or any per-episode logic); the default does nothing.

    Its state lives in ``TrainingState.extra`` and is checkpointed with everything else. All
    methods run inside the compiled epoch and must be pure and jittable.
    """

    def init(self, key: jax.Array) -> Any:
        """Initial ``extra`` pytree."""
        del key
        return ()

    def reset(self, env: Env, extra: Any, keys: jax.Array) -> State:
        """Fresh env states for ``keys [N, 2]`` (e.g. sampled from the current stage)."""
        del extra
        return jax.vmap(env.reset)(keys)

    def eval_reset(self, env: Env, extra: Any, keys: jax.Array) -> State:
        """Fresh env states for the ``num_eval_envs`` evaluation episodes, ``keys [M, 2]``
        (e.g. drawn from the current stage)."""
        del extra
        return jax.vmap(env.reset)(keys)

    def update(
        self,
        extra: Any,
        env_state: State,
        finished: jax.Array,
        metrics: Mapping[str, jax.Array],
        window: EpisodeWindow,
    ) -> tuple[Any, State, jax.Array]:
        """Called after every env step, before envs that ended are reset.

        Args:
            extra: the hook's state.
            env_state: batched env state after the step (e.g. to write a new curriculum into
                every env's ``info``).
            finished: ``[N]`` bool, envs whose episode ended with a valid transition.
            metrics: the env's ``metrics`` of the step, each ``[N]``.
            window: the success window, already holding the finished episodes.

        Returns:
            ``(extra, env_state, restart)``; ``restart`` (bool ``[]``) clears the success window
            and restores the initial learning rate (a new curriculum stage starts afresh).
        """
        del finished, metrics, window
        return extra, env_state, jnp.zeros((), bool)

    def explore(self, extra: Any) -> jax.Array | None:
        """Envs (bool ``[N]``) to act uniformly at random this epoch, as all do before
        ``learning_starts`` (e.g. the episodes of a task a curriculum has just introduced);
        None: none."""
        return None

    def lr_success(self, extra: Any, window: EpisodeWindow) -> tuple[jax.Array, jax.Array]:
        """``(success rate, full)`` the LR strategy compares with ``lr_thresholds``;
        ``full`` (bool ``[]``) says the rate covers ``success_window`` episodes. Default: the
        trainer's ``window`` of the last episodes of all envs (a curriculum narrows it to the
        stage being learnt)."""
        del extra
        return window.success_rate(), window.full()

    def metrics(self, extra: Any) -> dict[str, jax.Array]:
        """Scalars to log (e.g. the current stage)."""
        del extra
        return {}

    def after_chunk(self, extra: Any, env_steps: int) -> Any:
        """Host code between compiled chunks (e.g. logging a stage change, rebuilding tables);
        must return ``extra`` with unchanged shapes and dtypes."""
        del env_steps
        return extra


@flax.struct.dataclass
class TrainingState:
    """Everything a run needs to continue exactly (checkpointed as one pytree).

    Attributes:
        actor_params, critic_params, target_critic_params: network parameters.
        actor_opt_state, critic_opt_state, alpha_opt_state: Adam states (the first two with the
            injected learning rate).
        log_alpha: log temperature, ``[]``.
        buffer: the replay ring.
        env_state: batched env state, leading dimension ``num_envs``.
        episode_return: running return of each env's episode, ``[N]``.
        episode_length: steps of each env's episode so far, int32 ``[N]``.
        window: outcomes of the last ``success_window`` episodes.
        lr_level: how many LR thresholds have been passed, int32 ``[]``.
        key: PRNG key of the run.
        epoch: epochs done, int32 ``[]`` (env steps = epoch * num_envs).
        grad_steps: gradient steps done, int32 ``[]``.
        episodes: episodes finished, int32 ``[]``.
        nonfinite: a loss or parameter became NaN/Inf, bool ``[]``.
        extra: the `EpisodeHook`'s state (e.g. the curriculum).
    """

    actor_params: Params
    critic_params: Params
    target_critic_params: Params
    actor_opt_state: Any
    critic_opt_state: Any
    alpha_opt_state: Any
    log_alpha: jax.Array
    buffer: replay.ReplayBuffer
    env_state: State
    episode_return: jax.Array
    episode_length: jax.Array
    window: EpisodeWindow
    lr_level: jax.Array
    key: jax.Array
    epoch: jax.Array
    grad_steps: jax.Array
    episodes: jax.Array
    nonfinite: jax.Array
    extra: Any


@dataclasses.dataclass
class BestPolicy:
    """A `train` ``policy_params_fn`` that keeps a host copy of the actor of the chunk that
    scored best so far, e.g. by its success windows, for runs whose success keeps moving after
    it has levelled off (Task 2's final stage trades the hardware against each other).

    ``score(metrics)`` rates a chunk from its host metrics (those ``progress_fn`` gets), or
    returns None where the chunk does not qualify (not yet at the final stage, a window not
    yet full). A later chunk replaces the kept actor only with a strictly higher score. The
    score is measured on the training episodes, so the kept actor's success must be measured
    again on fresh episodes (``mjxassembly.runs.evaluate``): the best of many noisy windows
    is biased upwards.

    Attributes:
        score: ``metrics -> float | None``.
        value: the best score so far (-inf before any chunk qualified).
        step: env step of the kept actor (None before).
        params: the kept actor parameters (numpy), or None.
    """

    score: Callable[[Mapping[str, float]], float | None]
    value: float = -math.inf
    step: int | None = None
    params: Any = None

    def __call__(self, env_steps: int, metrics: Mapping[str, float], actor_params: Params) -> None:
        value = self.score(metrics)
        if value is None or not value > self.value:  # NaN never qualifies
            return
        self.value, self.step = float(value), int(env_steps)
        # a copy, not a view: on the CPU backend np.asarray may alias the buffer the next chunk
        # donates
        self.params = jax.tree.map(lambda a: np.array(a, copy=True), actor_params)


class NonFiniteError(FloatingPointError):
    """Training produced a NaN/Inf loss or parameter; the run was stopped."""


def resets_itself(env: Env) -> bool:
    """Whether ``env.step`` starts a new episode by itself after ``done``."""
    e = env
    while e is not None:
        if isinstance(e, AutoResetWrapper) or getattr(e, "auto_reset", False):
            return True
        e = getattr(e, "env", None)
    return False


def _select(mask: jax.Array, new: Any, old: Any) -> Any:
    def where(n, o):
        m = mask.reshape(mask.shape + (1,) * (o.ndim - 1))
        return jnp.where(m, n.astype(o.dtype), o)

    return jax.tree.map(where, new, old)


def _adam_step(opt: optax.GradientTransformation, grads: Any, opt_state: Any, params: Any):
    """One optimiser step: ``(params, opt_state)`` after it."""
    updates, opt_state = opt.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state


def _step_metrics(critic_loss, actor_loss, alpha_loss, log_alpha, log_prob, aux) -> dict:
    """A gradient step's `_UPDATE_METRICS` (``log_alpha`` after the step, ``log_prob`` of the
    actor loss's samples)."""
    return dict(
        critic_loss=critic_loss, actor_loss=actor_loss, alpha_loss=alpha_loss,
        alpha=jnp.exp(log_alpha), entropy=-jnp.mean(log_prob), q=aux.q, target_q=aux.target_q,
    )


def _tree_finite(tree: Any) -> jax.Array:
    leaves = [jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(tree)]
    return jnp.logical_and.reduce(jnp.stack(leaves))


SPLIT_FIELDS = ("num_envs", "buffer_size", "batch_size", "num_eval_envs")
"""`SACConfig` fields whose batches are split over the devices: each must be divisible by D."""

_UPDATE_METRICS = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "entropy", "q", "target_q")

EPOCH_SCOPES = ("act", "env_step", "insert", "bookkeeping", "sample", "critic_update",
                "actor_update", "alpha_update", "target_update")
"""The ``jax.named_scope`` blocks of a training epoch and its gradient steps (what a profile of
the chunk is split by, ``benchmarks/sac_vs_brax.py --trace``)."""


def scan_while_alive(step: Callable[[Any, Any], Any], carry: Any, length: int,
                     alive: Callable[[Any], jax.Array], xs: Any = None) -> Any:
    """``carry`` after ``step(carry, x)`` applied for ``t = 0 .. length - 1`` (``x`` is
    ``xs[t]``, or None), stopping early once ``alive(carry)`` (a per-env mask) is zero for
    every env: `jax.lax.scan` without outputs, for evaluation rollouts whose step only changes
    what an alive env records. The result equals the full scan's whenever ``step`` leaves the
    recorded values of dead envs alone (an episode shorter than the limit then costs its own
    length, not ``length``). A `jax.lax.while_loop`, so not reverse-differentiable."""

    def cond(c):
        t, inner = c
        return (t < length) & jnp.any(alive(inner) > 0)

    def body(c):
        t, inner = c
        x = None if xs is None else jax.tree.map(lambda a: a[t], xs)
        return t + 1, step(inner, x)

    return jax.lax.while_loop(cond, body, (jnp.asarray(0, jnp.int32), carry))[1]


class Trainer:
    """The compiled pieces of SAC for one (env, config, hook); reused across seeds.

    Use `train` unless you need the pieces: ``init(key) -> TrainingState``,
    ``run_chunk(state, n) -> (state, metrics)`` (donates ``state``),
    ``evaluate(actor_params, key, extra=()) -> metrics`` (ahead of time by
    ``compile_evaluate``, optionally on a thread), ``place(state)`` (lay a state, e.g. a
    restored one, out over this trainer's devices).

    Args:
        env, config, hook: as for `train`.
        devices: number of devices to split the batch over (the first ones of
            ``jax.devices()``); None: all of them.

    Raises:
        ValueError: ``num_envs``, ``buffer_size``, ``batch_size`` or ``num_eval_envs`` is not
            divisible by the device count.
    """

    def __init__(
        self, env: Env, config: SACConfig, hook: EpisodeHook | None = None,
        devices: int | None = None,
    ):
        self.mesh = sharding.data_mesh(devices)
        for name in SPLIT_FIELDS:
            sharding.check_divisible(
                f"SACConfig.{name}", getattr(config, name), self.mesh,
                "pass devices (train.py --devices) to use fewer devices",
            )
        obs_size = env.observation_size
        if not isinstance(obs_size, (int, np.integer)):
            raise ValueError(
                f"SAC needs a flat observation vector, got observation_size {obs_size!r}"
            )
        self.env = env
        self.config = config
        self.hook = hook if hook is not None else EpisodeHook()
        self.self_resetting = resets_itself(env)
        if config.scripted_fraction > 0 and not callable(getattr(env, "scripted_action", None)):
            raise ValueError(
                f"SACConfig.scripted_fraction={config.scripted_fraction} needs an env with "
                f"scripted_action(state, key); {type(env).__name__} has none"
            )
        self.networks: SACNetworks = networks_for(config, obs_size, env.action_size)
        self.target_entropy = (
            float(-env.action_size) if config.target_entropy is None else config.target_entropy
        )
        adam = optax.inject_hyperparams(optax.adam)
        # optax.flatten keeps the inner state (InjectHyperparamsState) as the state, so the
        # epoch sets the learning rate the same way either way
        fuse = optax.flatten if config.fused_optimizer else (lambda opt: opt)
        self.actor_opt = fuse(adam(learning_rate=config.learning_rate))
        self.critic_opt = fuse(adam(learning_rate=config.learning_rate))
        self.alpha_opt = optax.adam(config.alpha_learning_rate)
        # LR after passing 0, 1, 2, ... thresholds (Sec. 3.5.2, Fig. 21).
        self.lr_schedule = config.learning_rate * np.cumprod((1.0,) + config.lr_factors)
        probe = jax.eval_shape(env.reset, jax.ShapeDtypeStruct((2,), jnp.uint32))
        self.has_success = "success" in probe.metrics
        self._vstep = jax.vmap(env.step)
        self.state_sharding = self._state_sharding()
        self.init = jax.jit(self._init, out_shardings=self.state_sharding)
        self._compiled: dict[int, Any] = {}
        self._evaluate_jit = jax.jit(self._evaluate, out_shardings=sharding.replicated(self.mesh))
        self._evaluate_compiled: Any = None  # from compile_evaluate: the executable, or its future
        split, whole = P(sharding.DATA_AXIS), P()
        rows = replay.ReplayBuffer(data=split, write=whole, size=whole)
        shape = (config.grad_updates_per_step, config.batch_size)
        # write and size come from the all-gathered valid flags, so they are the same on every
        # device; the replication checker cannot see that through all_gather.
        self._insert = jax.shard_map(
            functools.partial(replay.insert, axis_name=sharding.DATA_AXIS), mesh=self.mesh,
            in_specs=(rows, split, split), out_specs=rows, check_vma=False,
        )
        self._sample = jax.shard_map(
            functools.partial(replay.sample, batch_size=shape, axis_name=sharding.DATA_AXIS),
            mesh=self.mesh, in_specs=(rows, whole), out_specs=P(None, sharding.DATA_AXIS),
        )

    def _state_sharding(self) -> TrainingState:
        """`TrainingState` of shardings: env batch, per-env counters and buffer rows split over
        the devices; everything else (networks, optimisers, hook state, counters) replicated."""
        shapes = jax.eval_shape(self._init, jax.ShapeDtypeStruct((2,), jnp.uint32))
        split, whole = sharding.batch_sharding(self.mesh), sharding.replicated(self.mesh)
        out = jax.tree.map(lambda _: whole, shapes)
        return out.replace(
            buffer=out.buffer.replace(data=jax.tree.map(lambda _: split, shapes.buffer.data)),
            env_state=jax.tree.map(lambda _: split, shapes.env_state),
            episode_return=split,
            episode_length=split,
        )

    def place(self, state: TrainingState) -> TrainingState:
        """``state`` laid out over this trainer's devices (a no-op for one from `init`)."""
        return jax.device_put(state, self.state_sharding)

    # ----- state -----------------------------------------------------------------------------

    def _init(self, key: jax.Array) -> TrainingState:
        c = self.config
        key_net, key_env, key_hook, key_run = jax.random.split(key, 4)
        actor_params, critic_params = self.networks.init(key_net)
        log_alpha = jnp.asarray(math.log(c.init_alpha), jnp.float32)
        extra = self.hook.init(key_hook)
        env_state = self.hook.reset(self.env, extra, jax.random.split(key_env, c.num_envs))
        n = c.num_envs
        return TrainingState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=critic_params,
            actor_opt_state=self.actor_opt.init(actor_params),
            critic_opt_state=self.critic_opt.init(critic_params),
            alpha_opt_state=self.alpha_opt.init(log_alpha),
            log_alpha=log_alpha,
            buffer=replay.init(
                c.buffer_size, self.networks.observation_size, self.networks.action_size,
                c.obs_dtype,
            ),
            env_state=env_state,
            episode_return=jnp.zeros((n,), jnp.float32),
            episode_length=jnp.zeros((n,), jnp.int32),
            window=EpisodeWindow.empty(c.success_window),
            lr_level=jnp.zeros((), jnp.int32),
            key=key_run,
            epoch=jnp.zeros((), jnp.int32),
            grad_steps=jnp.zeros((), jnp.int32),
            episodes=jnp.zeros((), jnp.int32),
            nonfinite=jnp.zeros((), bool),
            extra=extra,
        )

    # ----- one gradient step -----------------------------------------------------------------

    def _gradient_step(self, carry: tuple, inputs: tuple[replay.Transition, jax.Array]):
        c = self.config
        batch, key = inputs
        if c.update_order == "simultaneous":
            return self._simultaneous_step(carry, batch, key)
        actor, critic, target, actor_opt, critic_opt, alpha_opt, log_alpha = carry
        shape = (c.batch_size, self.networks.action_size)
        key_next, key_pi = jax.random.split(key)
        critic_loss, aux, critic, critic_opt = self._critic_update(
            critic, critic_opt, target, actor, log_alpha, batch, jax.random.normal(key_next, shape))
        actor_loss, log_prob, actor, actor_opt = self._actor_update(
            actor, actor_opt, critic, log_alpha, batch.obs, jax.random.normal(key_pi, shape))
        alpha_loss, log_alpha, alpha_opt = self._alpha_update(log_alpha, alpha_opt, log_prob)
        with jax.named_scope("target_update"):
            target = losses.polyak_update(target, critic, c.tau)
        metrics = _step_metrics(critic_loss, actor_loss, alpha_loss, log_alpha, log_prob, aux)
        return (actor, critic, target, actor_opt, critic_opt, alpha_opt, log_alpha), metrics

    def _critic_update(self, critic, critic_opt, target, actor, log_alpha, batch, next_noise):
        """The critics' Adam step on `losses.critic_loss`:
        ``(critic_loss, aux, critic, critic_opt)`` after it."""
        c = self.config
        with jax.named_scope("critic_update"):
            critic_grad_fn = jax.value_and_grad(losses.critic_loss, has_aux=True)
            (critic_loss, aux), grads = critic_grad_fn(
                critic, target, actor, log_alpha, batch, next_noise,
                networks=self.networks, discount=c.discount, reward_scale=c.reward_scale,
            )
            critic, critic_opt = _adam_step(self.critic_opt, grads, critic_opt, critic)
        return critic_loss, aux, critic, critic_opt

    def _actor_update(self, actor, actor_opt, critic, log_alpha, obs, noise):
        """The actor's Adam step on `losses.actor_loss` against ``critic``:
        ``(actor_loss, log_prob, actor, actor_opt)`` after it."""
        with jax.named_scope("actor_update"):
            actor_grad_fn = jax.value_and_grad(losses.actor_loss, has_aux=True)
            (actor_loss, log_prob), grads = actor_grad_fn(
                actor, critic, log_alpha, obs, noise, networks=self.networks)
            actor, actor_opt = _adam_step(self.actor_opt, grads, actor_opt, actor)
        return actor_loss, log_prob, actor, actor_opt

    def _alpha_update(self, log_alpha: jax.Array, alpha_opt: Any, log_prob: jax.Array):
        """The temperature's Adam step on `losses.alpha_loss` of ``log_prob``:
        ``(alpha_loss, log_alpha, alpha_opt)`` after it."""
        with jax.named_scope("alpha_update"):
            alpha_loss, grad = jax.value_and_grad(losses.alpha_loss)(
                log_alpha, log_prob, self.target_entropy, self.config.alpha_loss
            )
            log_alpha, alpha_opt = _adam_step(self.alpha_opt, grad, alpha_opt, log_alpha)
        return alpha_loss, log_alpha, alpha_opt

    def _simultaneous_step(self, carry: tuple, batch: replay.Transition, key: jax.Array):
        """`_gradient_step` with ``update_order="simultaneous"``: temperature, critics and actor
        each computed from the step's starting parameters (the order of Brax's SAC)."""
        c = self.config
        actor, critic, target, actor_opt, critic_opt, alpha_opt, log_alpha = carry
        key_alpha, key_next, key_pi = jax.random.split(key, 3)
        shape = (c.batch_size, self.networks.action_size)
        with jax.named_scope("alpha_update"):  # the temperature's own policy sample
            mean, log_std = self.networks.actor_apply(actor, batch.obs)
            alpha_log_prob = sample_squashed(mean, log_std, jax.random.normal(key_alpha, shape))[1]
        alpha_loss, new_log_alpha, new_alpha_opt = self._alpha_update(log_alpha, alpha_opt, alpha_log_prob)

        critic_loss, aux, new_critic, new_critic_opt = self._critic_update(
            critic, critic_opt, target, actor, log_alpha, batch, jax.random.normal(key_next, shape))
        # the actor reads the critics from before this step's update
        actor_loss, log_prob, new_actor, new_actor_opt = self._actor_update(
            actor, actor_opt, critic, log_alpha, batch.obs, jax.random.normal(key_pi, shape))
        with jax.named_scope("target_update"):
            new_target = losses.polyak_update(target, new_critic, c.tau)
        metrics = _step_metrics(critic_loss, actor_loss, alpha_loss, new_log_alpha, log_prob, aux)
        return (new_actor, new_critic, new_target, new_actor_opt, new_critic_opt, new_alpha_opt,
                new_log_alpha), metrics

    # ----- one epoch -------------------------------------------------------------------------

    def _reset_where(self, env_state: State, mask: jax.Array, key: jax.Array, extra: Any) -> State:
        def reset(_):
            fresh = self.hook.reset(self.env, extra, jax.random.split(key, mask.shape[0]))
            return _select(mask, fresh, env_state)

        return jax.lax.cond(jnp.any(mask), reset, lambda _: env_state, None)

    def _epoch(self, s: TrainingState, _) -> tuple[TrainingState, dict]:
        c = self.config
        key, key_act, key_random, key_reset, key_update = jax.random.split(s.key, 5)

        with jax.named_scope("act"):
            # Act: uniform random until learning_starts transitions are in (as SB3), then pi;
            # with prefill="policy", pi from the start (as Brax).
            obs = s.env_state.obs
            mean, log_std = self.networks.actor_apply(s.actor_params, obs)
            policy_action = sample_squashed(mean, log_std, jax.random.normal(key_act, mean.shape))[0]
            random_action = jax.random.uniform(key_random, mean.shape, minval=-1.0, maxval=1.0)
            n = mean.shape[0]
            prefilling = (s.buffer.size < c.learning_starts) & (c.prefill == "uniform")
            explore = jnp.broadcast_to(prefilling, (n,))
            hook_explore = self._hook("explore")(s.extra)
            if hook_explore is not None:
                explore = explore | hook_explore
            scripted_now = jnp.zeros((n,), bool)
            n_scripted = round(c.scripted_fraction * n)
            if n_scripted:
                use = jnp.arange(n) < n_scripted
                scripted_now = explore & use

                def script(uniform):  # its key is folded out of key_random: runs without stay bit-identical
                    keys = jax.random.split(jax.random.fold_in(key_random, 1), n)
                    scripted = jax.vmap(self.env.scripted_action)(s.env_state, keys)
                    return jnp.where(use[:, None], scripted.astype(uniform.dtype), uniform)

                # only while some scripted env explores (the random phase), not every epoch after
                random_action = jax.lax.cond(jnp.any(scripted_now), script, lambda u: u, random_action)
            action = jnp.where(explore[:, None], random_action, policy_action)
        with jax.named_scope("env_step"):
            nxt = self._vstep(s.env_state, action)

        with jax.named_scope("insert"):
            # Classify episode ends: truncation (time limit) bootstraps, anything else is terminal.
            done = nxt.done > 0
            zeros = jnp.zeros_like(done)
            truncated = (nxt.info["truncation"] > 0) if "truncation" in nxt.info else zeros
            length = s.episode_length + 1
            if not self.self_resetting:
                time_up = (length >= c.episode_length) & ~done
                truncated = truncated | time_up
                done = done | time_up
            if not c.bootstrap_truncation:  # the horizon is part of the task: its end is terminal
                truncated = zeros
            terminal = done & ~truncated
            # A self-resetting env's obs after `done` is the new episode's: bootstrap through the
            # true successor in info["next_obs"] if the env provides it, else drop truncated rows
            # from the critic loss (as mask_truncated does for any env).
            next_obs = nxt.info.get("next_obs", nxt.obs)
            weight = jnp.ones_like(done)
            if c.mask_truncated or (self.self_resetting and "next_obs" not in nxt.info):
                weight = ~truncated
            transition = replay.Transition(
                obs=obs, action=action, reward=nxt.reward,
                discount=1.0 - terminal.astype(jnp.float32), weight=weight.astype(jnp.float32),
                next_obs=next_obs,
            )
            valid = replay.finite_rows(transition)
            if "valid" in nxt.info:  # the env flags transitions that are not (e.g. diverged physics)
                valid = valid & (nxt.info["valid"] > 0)
            buffer = self._insert(s.buffer, transition, valid)

        with jax.named_scope("bookkeeping"):
            # Episode bookkeeping; envs with non-finite transitions are reset and not counted.
            returns = s.episode_return + nxt.reward
            finished = done & valid
            # An episode that ends on a scripted action is not the policy's: it stays out of the
            # success window and the hook's counts (LR strategy, curriculum advancement).
            counted = finished & ~scripted_now
            success = nxt.metrics["success"] if self.has_success else zeros.astype(jnp.float32)
            success = (success > 0).astype(jnp.float32)
            window = s.window.push(counted, success, returns)
            extra, nxt, restart = self.hook.update(s.extra, nxt, counted, nxt.metrics, window)
            window = jax.tree.map(
                lambda e, w: jnp.where(restart, e, w), EpisodeWindow.empty(c.success_window), window
            )
            rate, full = self._hook("lr_success")(extra, window)
            passed = sum((rate >= t).astype(jnp.int32) for t in c.lr_thresholds)
            level = jnp.where(restart, 0, s.lr_level)
            level = jnp.maximum(level, jnp.where(full, passed, 0))

        # Restarts (module docstring): ours for an env that does not reset itself; for one that
        # does, ours only for a broken new state, unless it flags info["valid"] (it has repaired
        # those itself, and the epoch holds no second copy of its reset program: for the MJX
        # installation env a 20k-line graph, a large share of the epoch's compile time).
        if not self.self_resetting:
            env_state = self._reset_where(nxt, done | ~valid, key_reset, extra)
        elif "valid" not in nxt.info:
            broken = ~jnp.all(jnp.isfinite(nxt.obs.reshape(nxt.obs.shape[0], -1)), axis=-1)
            env_state = self._reset_where(nxt, broken, key_reset, extra)
        else:
            env_state = nxt
        ended = done | ~valid

        lr = jnp.asarray(self.lr_schedule, jnp.float32)[level]
        actor_opt = s.actor_opt_state._replace(
            hyperparams={**s.actor_opt_state.hyperparams, "learning_rate": lr}
        )
        critic_opt = s.critic_opt_state._replace(
            hyperparams={**s.critic_opt_state.hyperparams, "learning_rate": lr}
        )

        carry = (
            s.actor_params, s.critic_params, s.target_critic_params, actor_opt, critic_opt,
            s.alpha_opt_state, s.log_alpha,
        )

        def updates(carry):
            # All G minibatches [G, B] in one gather (fewer, larger kernels than one per step),
            # each split over the devices along B.
            with jax.named_scope("sample"):
                key_sample, key_steps = jax.random.split(key_update)
                batches = self._sample(buffer, key_sample)
            keys = jax.random.split(key_steps, c.grad_updates_per_step)

            def step(inner, inputs):  # metrics summed in the carry: nothing stacked per step
                carry, m = self._gradient_step(inner[0], inputs)
                # as one vector: one add per step, not one kernel per metric (GPU trace)
                return (carry, inner[1] + jnp.stack([m[k] for k in _UPDATE_METRICS])), None

            zeros = jnp.zeros((len(_UPDATE_METRICS),), jnp.float32)
            (carry, total), _ = jax.lax.scan(step, (carry, zeros), (batches, keys))
            total = dict(zip(_UPDATE_METRICS, total))
            # a sum is non-finite where any of its terms is (or where it overflows float32)
            finite = (jnp.isfinite(total["critic_loss"]) & jnp.isfinite(total["actor_loss"])
                      & jnp.isfinite(total["alpha_loss"]))
            return carry, {k: v / c.grad_updates_per_step for k, v in total.items()}, finite

        def no_updates(carry):
            zeros = {k: jnp.zeros((), jnp.float32) for k in _UPDATE_METRICS}
            return carry, zeros, jnp.ones((), bool)

        do_update = buffer.size >= jnp.maximum(c.learning_starts, 1)
        carry, update_metrics, finite = jax.lax.cond(do_update, updates, no_updates, carry)
        actor, critic, target, actor_opt, critic_opt, alpha_opt, log_alpha = carry

        new = TrainingState(
            actor_params=actor, critic_params=critic, target_critic_params=target,
            actor_opt_state=actor_opt, critic_opt_state=critic_opt, alpha_opt_state=alpha_opt,
            log_alpha=log_alpha, buffer=buffer, env_state=env_state,
            episode_return=jnp.where(ended, 0.0, returns),
            episode_length=jnp.where(ended, 0, length),
            window=window, lr_level=level, key=key, epoch=s.epoch + 1,
            grad_steps=s.grad_steps + jnp.where(do_update, c.grad_updates_per_step, 0),
            episodes=s.episodes + jnp.sum(finished.astype(jnp.int32)),
            nonfinite=s.nonfinite | ~finite, extra=extra,
        )
        new = jax.lax.with_sharding_constraint(new, self.state_sharding)
        metrics = dict(
            update_metrics,
            updated=do_update.astype(jnp.float32),
            reward=jnp.sum(jnp.where(valid, nxt.reward, 0.0)) / jnp.maximum(jnp.sum(valid), 1),
            dropped=jnp.sum((~valid).astype(jnp.float32)),
        )
        return new, metrics

    def _chunk(self, s: TrainingState, n: int) -> tuple[TrainingState, dict]:
        s, ms = jax.lax.scan(self._epoch, s, None, length=n)
        finite = _tree_finite((s.actor_params, s.critic_params, s.log_alpha))
        s = s.replace(nonfinite=s.nonfinite | ~finite)
        updated = ms["updated"]
        n_updated = jnp.maximum(jnp.sum(updated), 1.0)
        summary = {f"training/{k}": jnp.sum(ms[k] * updated) / n_updated for k in _UPDATE_METRICS}
        summary.update({
            "training/reward": jnp.mean(ms["reward"]),
            "training/dropped_transitions": jnp.sum(ms["dropped"]),
            "training/success_rate": s.window.success_rate(),
            "training/episode_reward": s.window.mean_return(),
            "training/window_episodes": s.window.count,
            "training/episodes": s.episodes,
            "training/learning_rate": jnp.asarray(self.lr_schedule, jnp.float32)[s.lr_level],
            "training/lr_level": s.lr_level,
            "training/buffer_size": s.buffer.size,
            "training/grad_steps": s.grad_steps,
            "nonfinite": s.nonfinite,
        })
        summary.update({f"curriculum/{k}": v for k, v in self.hook.metrics(s.extra).items()})
        return s, summary

    def run_chunk(self, state: TrainingState, n: int) -> tuple[TrainingState, dict]:
        """Run ``n`` epochs (compiled once per distinct ``n``); ``state`` is donated and must
        be laid out as `place` does."""
        return self.compile_chunk(state, n)(state)

    def compile_chunk(self, state: TrainingState, n: int):
        """Ahead-of-time compiled chunk of ``n`` epochs for states shaped like ``state``."""
        if n not in self._compiled:
            fn = jax.jit(
                functools.partial(self._chunk, n=n),
                in_shardings=(self.state_sharding,),
                out_shardings=(self.state_sharding, sharding.replicated(self.mesh)),
                donate_argnums=0,
            )
            self._compiled[n] = fn.lower(state).compile()
        return self._compiled[n]

    # ----- evaluation ------------------------------------------------------------------------

    def evaluate(self, actor_params: Params, key: jax.Array, extra: Any = ()) -> dict:
        """Metrics of the deterministic policy on fresh episodes (see `_evaluate`), by the
        executable of `compile_evaluate` where the arguments match the ones it was compiled
        for (waiting for a compile still running), by the jitted function otherwise."""
        if self.config.num_eval_envs == 0:
            raise ValueError("SACConfig.num_eval_envs is 0: this trainer has no evaluation")
        compiled = self._evaluate_compiled
        if isinstance(compiled, concurrent.futures.Future):
            compiled = self._evaluate_compiled = compiled.result()
        if compiled is not None:
            try:
                return compiled(actor_params, key, extra)
            except (TypeError, ValueError):  # other shapes or layouts than it was compiled for
                pass
        return self._evaluate_jit(actor_params, key, extra)

    def compile_evaluate(self, actor_params: Params, key: jax.Array, extra: Any = (),
                         background: bool = False) -> None:
        """Ahead-of-time compile `evaluate` for arguments shaped like these.

        The lowering (tracing) runs here. With ``background`` the XLA compile runs on a thread
        of its own and this returns once lowered, so training can start while the evaluation
        compiles (XLA compiles outside the GIL; on a GPU the host is otherwise idle during a
        chunk); the first `evaluate` waits for it. Nothing runs on that thread but the compile.
        With ``num_eval_envs`` 0 there is nothing to compile.
        """
        if self.config.num_eval_envs == 0:
            return
        lowered = self._evaluate_jit.lower(actor_params, key, extra)
        if not background:
            self._evaluate_compiled = lowered.compile()
            return
        pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="sac-evaluate-compile")
        self._evaluate_compiled = pool.submit(lowered.compile)
        pool.shutdown(wait=False)  # the thread ends with the compile

    def _hook(self, name: str):
        """The hook's method ``name``, or `EpisodeHook`'s default for a hook (duck-typed, e.g.
        `mjxassembly.curriculum.CurriculumHook`) that leaves it out."""
        method = getattr(self.hook, name, None)
        return method if method is not None else getattr(EpisodeHook, name).__get__(self.hook)

    def _evaluate(self, actor_params: Params, key: jax.Array, extra: Any = ()) -> dict:
        """Deterministic policy (tanh of the mean) on ``num_eval_envs`` fresh episodes of at
        most ``episode_length`` steps, started by the hook's ``eval_reset`` with ``extra`` (if
        it has one); the loop ends once every episode has. Returns the mean return, length and
        success rate."""
        c = self.config
        keys = jax.random.split(key, c.num_eval_envs)
        state = self._hook("eval_reset")(self.env, extra, keys)
        state = sharding.constrain_batch(state, self.mesh)

        def step(carry, _):
            state, alive, ret, length, success = carry
            mean, _ = self.networks.actor_apply(actor_params, state.obs)
            state = self._vstep(state, jnp.tanh(mean))
            ret = ret + alive * state.reward
            length = length + alive
            if self.has_success:
                success = jnp.where(alive > 0, (state.metrics["success"] > 0), success)
            alive = alive * (1.0 - (state.done > 0))
            return state, alive, ret, length, success

        ones = jnp.ones((c.num_eval_envs,), jnp.float32)
        init = (state, ones, 0.0 * ones, 0.0 * ones, jnp.zeros((c.num_eval_envs,), bool))
        _, _, ret, length, success = scan_while_alive(step, init, c.episode_length,
                                                      lambda carry: carry[1])
        out = {
            "eval/episode_reward": jnp.mean(ret),
            "eval/episode_reward_std": jnp.std(ret),
            "eval/episode_length": jnp.mean(length),
        }
        if self.has_success:
            out["eval/success_rate"] = jnp.mean(success.astype(jnp.float32))
        return out


_STATE_FIELDS_FREE = frozenset(
    {"num_timesteps", "eval_interval", "num_eval_envs", "checkpoint_interval", "max_checkpoints",
     "epochs_per_chunk"}
)
"""Config fields that may differ between a checkpointed run and its resumption."""


@functools.lru_cache(maxsize=8)
def _cached_trainer(
    env: Env, config: SACConfig, hook: EpisodeHook | None, devices: int
) -> Trainer:
    return Trainer(env, config, hook, devices)


def get_trainer(
    env: Env, config: SACConfig, hook: EpisodeHook | None = None, devices: int | None = None
) -> Trainer:
    """The `Trainer` for ``(env, config, hook, devices)``; runs that differ only in seed,
    length, evaluation or checkpoint settings share one (and its compiled functions)."""
    key_config = dataclasses.replace(
        config, seed=0, num_timesteps=max(config.learning_starts + 1, 1), eval_interval=0,
        checkpoint_interval=0, max_checkpoints=1,
    )
    return _cached_trainer(env, key_config, hook, sharding.data_mesh(devices).size)


def _host_metrics(m: Mapping[str, Any], has_success: bool) -> dict[str, float]:
    out = {k: float(v) for k, v in m.items() if k != "nonfinite"}
    if not has_success:
        out.pop("training/success_rate")
    return out


def train(
    env: Env,
    config: SACConfig,
    progress_fn: ProgressFn | None = None,
    key: jax.Array | None = None,
    checkpoint_dir: str | None = None,
    resume: bool = False,
    hook: EpisodeHook | None = None,
    run_info: Mapping[str, Any] | None = None,
    devices: int | None = None,
    stop: Callable[[], bool] | None = None,
    policy_params_fn: PolicyParamsFn | None = None,
) -> tuple[Params, dict[str, float]]:
    """Train SAC on ``env`` for ``config.num_timesteps`` env steps (host code, not jittable).

    Args:
        env: an unbatched `brax.envs.Env` (``reset(rng)``, ``step(state, action)``, flat
            ``observation_size``, ``action_size``, actions in [-1, 1]).
        config: `SACConfig`.
        progress_fn: called as ``progress_fn(env_steps, metrics)`` after every chunk.
        key: PRNG key of the run; default ``jax.random.PRNGKey(config.seed)``.
        checkpoint_dir: if given, checkpoints of the whole `TrainingState` are written there
            every ``config.checkpoint_interval`` env steps and at the end.
        resume: continue from the latest checkpoint in ``checkpoint_dir`` (must exist).
        hook: an `EpisodeHook` (e.g. a curriculum); default none.
        run_info: extra JSON-serialisable facts stored in each checkpoint's sidecar.
        devices: devices to split the env batch, buffer and minibatches over (the first ones of
            ``jax.devices()``); None: all. A checkpoint restores on any device count.
        stop: asked after every chunk (after ``progress_fn`` has its report); True ends the run
            there, early, with a checkpoint (when ``checkpoint_dir`` is given) from which
            ``resume`` continues exactly as if the run had never stopped (``train.py`` sets it
            on SIGINT / SIGTERM).
        policy_params_fn: called as ``policy_params_fn(env_steps, metrics, actor_params)``
            after every chunk (after ``progress_fn``), as Brax's ``policy_params_fn``. The
            parameters are the live device arrays of the training state, which the next chunk
            donates: copy what is kept, as `BestPolicy` does.

    Returns:
        ``(actor_params, metrics)``; ``metrics`` holds the last chunk's training metrics, the
        final evaluation (``eval/episode_reward``, ...; none with ``num_eval_envs`` 0) and
        ``steps_per_second`` (env steps per
        second of the compiled chunks, compile time excluded; ``compile_seconds`` separately);
        ``stopped`` is 1.0 when ``stop`` ended the run early.

    Raises:
        NonFiniteError: a loss or parameter became non-finite; the last checkpoint written
            before is kept.
    """
    from mjxassembly import memory  # local: memory imports this module for TrainingState

    if resume and checkpoint_dir is None:
        raise ValueError("resume=True needs a checkpoint_dir")
    trainer = get_trainer(env, config, hook, devices)
    c = config
    if key is None:
        key = jax.random.PRNGKey(c.seed)
    t_start = time.perf_counter()
    state = trainer.init(key)

    checkpointer = None
    if checkpoint_dir is not None:
        checkpointer = memory.SACCheckpointer(checkpoint_dir, max_to_keep=c.max_checkpoints)
        existing = checkpointer.latest_step()
        if not resume and existing is not None:
            checkpointer.close()
            raise memory.CheckpointError(
                f"run dir {checkpoint_dir} already holds checkpoints (latest: env step "
                f"{existing}): pass resume=True to continue it, or use a new dir"
            )
    try:
        if resume:
            memory.check_config_compatible(
                checkpointer.read_metadata(), c, checkpoint_dir, _STATE_FIELDS_FREE
            )
            state, _ = checkpointer.restore(state)
            state = trainer.place(state)
            _log.info("resumed %s at env step %d", checkpoint_dir, int(state.epoch) * c.num_envs)

        def sidecar(env_steps: int) -> dict:
            return {
                "config": dataclasses.asdict(c),
                "env": type(env).__name__,
                "observation_size": trainer.networks.observation_size,
                "action_size": trainer.networks.action_size,
                "env_steps": env_steps,
                "epoch": env_steps // c.num_envs,
                "devices": trainer.mesh.size,
                **(dict(run_info) if run_info else {}),
            }

        epoch = int(state.epoch)
        compile_s = 0.0
        run_s = 0.0
        run_steps = 0
        metrics: dict[str, float] = {}
        level = int(state.lr_level)
        last_eval = last_ckpt = epoch * c.num_envs
        eval_index = 0
        eval_key = jax.random.fold_in(key, 0x5EED)
        evaluating = c.num_eval_envs > 0
        while epoch < c.num_epochs:
            n = min(c.epochs_per_chunk, c.num_epochs - epoch)
            t0 = time.perf_counter()
            fn = trainer.compile_chunk(state, n)
            t1 = time.perf_counter()
            state, m = fn(state)
            m = jax.device_get(m)
            t2 = time.perf_counter()
            compile_s += t1 - t0
            run_s += t2 - t1
            run_steps += n * c.num_envs
            epoch += n
            env_steps = epoch * c.num_envs
            if bool(m["nonfinite"]):
                where = "no checkpoint was written"
                if checkpointer is not None:
                    checkpointer.wait()
                    last = checkpointer.latest_step()
                    if last is not None:
                        where = f"the last good checkpoint (env step {last}) is in {checkpoint_dir}"
                raise NonFiniteError(
                    f"SAC training became non-finite (NaN/Inf loss or parameter) in the chunk "
                    f"ending at env step {env_steps}; stopped, {where}"
                )
            after_chunk = getattr(trainer.hook, "after_chunk", None)
            if after_chunk is not None:
                state = trainer.place(state.replace(extra=after_chunk(state.extra, env_steps)))
            metrics = _host_metrics(m, trainer.has_success)
            metrics["env_steps"] = float(env_steps)
            metrics["steps_per_second"] = run_steps / max(run_s, 1e-9)
            if int(m["training/lr_level"]) != level:
                metrics["training/lr_event"] = 1.0
                _log.info(
                    "env step %d: success rate %.3f over the last %d episodes: learning rate %g "
                    "-> %g", env_steps, metrics.get("training/success_rate", float("nan")),
                    c.success_window, trainer.lr_schedule[level],
                    trainer.lr_schedule[int(m["training/lr_level"])],
                )
                level = int(m["training/lr_level"])
            final = epoch >= c.num_epochs
            due = final or (c.eval_interval and env_steps - last_eval >= c.eval_interval)
            if evaluating and due:
                ev = trainer.evaluate(
                    state.actor_params, jax.random.fold_in(eval_key, eval_index), state.extra
                )
                metrics.update({k: float(v) for k, v in jax.device_get(ev).items()})
                eval_index += 1
                last_eval = env_steps
            if progress_fn is not None:
                progress_fn(env_steps, metrics)
            if policy_params_fn is not None:
                policy_params_fn(env_steps, metrics, state.actor_params)
            stopping = not final and stop is not None and stop()  # sees this chunk's report
            if checkpointer is not None and (
                final or stopping or (c.checkpoint_interval and env_steps - last_ckpt >= c.checkpoint_interval)
            ):
                checkpointer.save(env_steps, state, sidecar(env_steps))
                last_ckpt = env_steps
            if stopping:
                _log.info("stopped early at env step %d%s", env_steps,
                          f"; checkpoint in {checkpoint_dir}" if checkpointer else "")
                metrics["stopped"] = 1.0
                break
        if evaluating and "eval/episode_reward" not in metrics:  # resumed at the end: none ran
            ev = trainer.evaluate(state.actor_params, eval_key, state.extra)
            metrics.update({k: float(v) for k, v in jax.device_get(ev).items()})
        metrics["compile_seconds"] = compile_s
        metrics["wall_seconds"] = time.perf_counter() - t_start
        if checkpointer is not None:
            checkpointer.wait()
        return jax.device_get(state.actor_params), metrics
    finally:
        if checkpointer is not None:
            checkpointer.close()
