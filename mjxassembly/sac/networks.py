"""Actor and twin critics for Soft Actor-Critic.

The actor is the tanh-squashed Gaussian policy of Haarnoja et al. (2018), "Soft Actor-Critic:
Off-Policy Maximum Entropy Deep Reinforcement Learning with a Stochastic Actor"
(arXiv:1801.01290), Appendix C; the critics are the two soft Q-functions of Sec. 4.2 there
(clipped double-Q). Both are fully connected ReLU networks; the thesis uses two hidden layers of
400 x 300 neurons for actor and critics alike (Sec. 3.5.2).

An observation that holds an unordered set of equal rows (the installation task's 29
connectors, Table 3-3) can instead pass through `SetEncoder` first: one small network shared by
all rows, then pooling, so the policy and the critics are invariant to the rows' order by
construction (Zaheer et al. 2017, "Deep Sets", arXiv:1703.06114) instead of having to learn the
invariance from shuffled rows (``set_slice`` of `make_networks`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

Params = dict
"""A Flax variables dict (``{"params": ...}``)."""

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


class MLP(nn.Module):
    """Fully connected ReLU network; the last layer is linear.

    Attributes:
        hidden_sizes: widths of the hidden layers.
        out_size: width of the output layer.
    """

    hidden_sizes: Sequence[int]
    out_size: int

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden_sizes:
            x = nn.relu(nn.Dense(width)(x))
        return nn.Dense(self.out_size)(x)


SetSlice = tuple[int, int, int]
"""``(start, count, width)``: ``obs[start : start + count * width]`` is ``count`` rows of
``width`` features each, in no meaningful order. ``()`` means no set."""


def check_set_slice(
    set_slice: Sequence[int], observation_size: int | None = None
) -> SetSlice | tuple[()]:
    """``set_slice`` as a tuple, or ``()``; ``ValueError`` unless it is empty or three positive
    ints whose rows fit in ``observation_size`` (when given)."""
    set_slice = tuple(set_slice)
    if not set_slice:
        return ()
    if (len(set_slice) != 3 or any(isinstance(v, bool) or int(v) != v for v in set_slice)
            or set_slice[0] < 0 or set_slice[1] < 1 or set_slice[2] < 1):
        raise ValueError(
            "set_slice must be () or (start >= 0, count >= 1, width >= 1), got "
            f"{set_slice}")
    start, count, width = (int(v) for v in set_slice)
    if observation_size is not None and start + count * width > observation_size:
        raise ValueError(
            f"set_slice {set_slice} covers observation entries {start}..{start + count * width - 1}"
            f", but the observation has {observation_size}")
    return start, count, width


class SetEncoder(nn.Module):
    """Order-invariant features of an observation with a set of rows.

    ``__call__(obs [..., O]) -> [..., O - count * width + 2 * hidden_sizes[-1]]``: the entries
    outside the set, unchanged, then two poolings of ``h_i = phi(row_i)`` (``phi``: ReLU layers
    ``hidden_sizes`` shared by all rows). The element-wise max over rows (PointNet's pooling)
    says what the set holds; an attention pool ``sum_i softmax_i(w . h_i) h_i`` can pick one row
    out (in the installation task: the connector the tool should go to, which max pooling
    cannot single out). Both are symmetric in the rows, so permuting them changes nothing.
    """

    set_slice: SetSlice
    hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        start, count, width = self.set_slice
        end = start + count * width
        rows = obs[..., start:end].reshape(obs.shape[:-1] + (count, width))
        rest = jnp.concatenate([obs[..., :start], obs[..., end:]], axis=-1)
        h = rows
        for size in self.hidden_sizes:
            h = nn.relu(nn.Dense(size)(h))
        weights = jax.nn.softmax(nn.Dense(1, name="attention")(h)[..., 0], axis=-1)
        attended = jnp.einsum("...n,...nf->...f", weights, h)
        return jnp.concatenate([rest, jnp.max(h, axis=-2), attended], axis=-1)


class Actor(nn.Module):
    """Gaussian policy head before the tanh squash.

    ``__call__(obs [..., O]) -> (mean [..., A], log_std [..., A])``. The log standard deviation
    is squashed smoothly into ``[log_std_min, log_std_max]`` (a clamp that keeps a gradient,
    unlike ``clip``), so the policy can neither collapse to a Dirac nor explode
    (``std_param="log"``, default). ``std_param="softplus"`` is Brax's SAC head instead:
    ``std = softplus(raw) + 0.001`` (0.69 at ``raw = 0``), bounded below only; the bounds are
    then unused.
    """

    action_size: int
    hidden_sizes: Sequence[int]
    log_std_min: float
    log_std_max: float
    set_slice: SetSlice | tuple[()] = ()
    set_hidden_sizes: Sequence[int] = (64, 64)
    std_param: str = "log"

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = obs.astype(jnp.float32)
        if self.set_slice:
            x = SetEncoder(self.set_slice, self.set_hidden_sizes)(x)
        out = MLP(self.hidden_sizes, 2 * self.action_size)(x)
        mean, raw_log_std = jnp.split(out, 2, axis=-1)
        if self.std_param == "softplus":
            return mean, jnp.log(jax.nn.softplus(raw_log_std) + SOFTPLUS_MIN_STD)
        half_range = 0.5 * (self.log_std_max - self.log_std_min)
        log_std = self.log_std_min + half_range * (jnp.tanh(raw_log_std) + 1.0)
        return mean, log_std


SOFTPLUS_MIN_STD = 0.001
"""The floor of ``Actor(std_param="softplus")``'s std (Brax's ``NormalTanhDistribution`` min_std)."""

STD_PARAMS = ("log", "softplus")
"""`Actor` std heads: a clamped log-std (ours) or Brax's softplus."""


class TwinCritic(nn.Module):
    """``num_critics`` independent soft Q-networks with stacked parameters.

    ``__call__(obs [..., O], action [..., A]) -> q [..., num_critics]``. Layer ``i`` holds
    ``kernel_i [num_critics, in, out]`` and ``bias_i [num_critics, out]``; each layer of all
    critics runs as one batched matmul (``einsum`` over ``[num_critics, ..., width]``
    activations; the first from the shared input). On an H100 that made the SAC epoch 1.25x
    as fast as one matmul per critic after a fused first layer (benchmarks/RESULTS.md, "SAC vs
    Brax SAC", twenty-sixth session): fewer, larger kernels, no slices of kernels or
    activations. The parameters are the same as that form's, so older runs load unchanged.
    """

    hidden_sizes: Sequence[int]
    num_critics: int = 2

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = jnp.concatenate([obs.astype(jnp.float32), action], axis=-1)
        k = self.num_critics
        kernel_init = nn.initializers.lecun_normal(batch_axis=(0,))
        h = x  # then [k, ..., width]
        for i, width in enumerate(tuple(self.hidden_sizes) + (1,)):
            kernel = self.param(f"kernel_{i}", kernel_init, (k, h.shape[-1], width))
            bias = self.param(f"bias_{i}", nn.initializers.zeros_init(), (k, width))
            if i:
                h = nn.relu(h)
            spec = "...i,kio->k...o" if i == 0 else "k...i,kio->k...o"
            h = jnp.einsum(spec, h, kernel) + jnp.expand_dims(bias, tuple(range(1, x.ndim)))
        return jnp.moveaxis(h[..., 0], 0, -1)


class _SetCritic(nn.Module):
    """One soft Q-network behind its own `SetEncoder`: ``(obs, action) -> q [...]``."""

    hidden_sizes: Sequence[int]
    set_slice: SetSlice
    set_hidden_sizes: Sequence[int]

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        x = SetEncoder(self.set_slice, self.set_hidden_sizes)(obs.astype(jnp.float32))
        return MLP(self.hidden_sizes, 1)(jnp.concatenate([x, action], axis=-1))[..., 0]


class SetTwinCritic(nn.Module):
    """`TwinCritic` for observations with a set of rows: ``num_critics`` independent
    `_SetCritic` networks (encoder included), their parameters stacked on a leading axis by
    ``nn.vmap``. ``__call__(obs [..., O], action [..., A]) -> q [..., num_critics]``."""

    hidden_sizes: Sequence[int]
    num_critics: int
    set_slice: SetSlice
    set_hidden_sizes: Sequence[int] = (64, 64)

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        critics = nn.vmap(
            _SetCritic, variable_axes={"params": 0}, split_rngs={"params": True},
            in_axes=None, out_axes=-1, axis_size=self.num_critics,
        )
        return critics(self.hidden_sizes, self.set_slice, self.set_hidden_sizes,
                       name="critics")(obs, action)


def tanh_log_det_jacobian(u: jax.Array) -> jax.Array:
    """``log(1 - tanh(u)^2)`` elementwise, written as ``2 (log 2 - u - softplus(-2u))``.

    The identity ``1 - tanh(u)^2 = 4 e^{-2u} / (1 + e^{-2u})^2`` gives this form, which stays
    finite where the direct expression underflows to ``log(0)`` (|u| above ~9 in float32).
    """
    return 2.0 * (math.log(2.0) - u - jax.nn.softplus(-2.0 * u))


def squashed_gaussian_log_prob(u: jax.Array, mean: jax.Array, log_std: jax.Array) -> jax.Array:
    """Log density of ``a = tanh(u)``, ``u ~ N(mean, exp(log_std)^2)``, summed over actions.

    Eq. (21) of Haarnoja et al. (2018): ``log pi(a|s) = log mu(u|s) - sum_i log(1 - tanh(u_i)^2)``
    with the stable Jacobian term of `tanh_log_det_jacobian`.

    Args:
        u: pre-squash actions, shape ``[..., A]``.
        mean, log_std: Gaussian parameters, shape ``[..., A]``.

    Returns:
        log pi(tanh(u) | s), shape ``[...]``.
    """
    z = (u - mean) * jnp.exp(-log_std)
    gaussian = -0.5 * jnp.square(z) - log_std - _HALF_LOG_2PI
    return jnp.sum(gaussian - tanh_log_det_jacobian(u), axis=-1)


def sample_squashed(
    mean: jax.Array, log_std: jax.Array, noise: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """Reparameterised sample ``a = tanh(mean + exp(log_std) * noise)`` and its log-probability.

    Eq. (11) of Haarnoja et al. (2018): ``a = f_phi(eps; s)`` with ``eps ~ N(0, I)`` passed in as
    ``noise`` so that losses stay pure functions of arrays (and testable by hand).

    Args:
        mean, log_std, noise: shape ``[..., A]``.

    Returns:
        ``(action [..., A] in (-1, 1), log_prob [...])``.
    """
    u = mean + jnp.exp(log_std) * noise
    return jnp.tanh(u), squashed_gaussian_log_prob(u, mean, log_std)


@dataclasses.dataclass(frozen=True)
class SACNetworks:
    """The actor and twin critic modules for one observation/action size.

    Attributes:
        actor: `Actor` module; ``actor.apply(params, obs) -> (mean, log_std)``.
        critic: `TwinCritic` module; ``critic.apply(params, obs, action) -> q [..., 2]``.
        observation_size, action_size: flat sizes O and A.
    """

    actor: Actor
    critic: TwinCritic | SetTwinCritic
    observation_size: int
    action_size: int

    def init(self, key: jax.Array) -> tuple[Params, Params]:
        """Random ``(actor_params, critic_params)``."""
        key_actor, key_critic = jax.random.split(key)
        obs = jnp.zeros((1, self.observation_size), jnp.float32)
        act = jnp.zeros((1, self.action_size), jnp.float32)
        return self.actor.init(key_actor, obs), self.critic.init(key_critic, obs, act)

    def actor_apply(self, params: Params, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        return self.actor.apply(params, obs)

    def critic_apply(self, params: Params, obs: jax.Array, action: jax.Array) -> jax.Array:
        return self.critic.apply(params, obs, action)


def make_networks(
    observation_size: int,
    action_size: int,
    hidden_sizes: Sequence[int] = (400, 300),
    log_std_bounds: tuple[float, float] = (-5.0, 2.0),
    num_critics: int = 2,
    set_slice: Sequence[int] = (),
    set_hidden_sizes: Sequence[int] = (64, 64),
    std_param: str = "log",
) -> SACNetworks:
    """Actor and twin critics with the same hidden layers (thesis Sec. 3.5.2: 400 x 300).

    ``set_slice`` ``(start, count, width)``: the observation entries ``start`` to
    ``start + count * width`` are ``count`` unordered rows, and actor and critics each read the
    observation through a `SetEncoder` (per-row layers ``set_hidden_sizes``); ``()`` (default)
    feeds the flat observation to the MLPs, as the thesis. ``std_param``: the actor's std head
    (`Actor`).
    """
    if std_param not in STD_PARAMS:
        raise ValueError(f"std_param must be one of {STD_PARAMS}, got {std_param!r}")
    if observation_size <= 0 or action_size <= 0:
        raise ValueError(
            f"observation_size and action_size must be positive, got {observation_size}, "
            f"{action_size}"
        )
    hidden = tuple(int(h) for h in hidden_sizes)
    lo, hi = log_std_bounds
    set_slice = check_set_slice(set_slice, observation_size)
    set_hidden = tuple(int(h) for h in set_hidden_sizes)
    if set_slice and (not set_hidden or any(h <= 0 for h in set_hidden)):
        raise ValueError(f"set_hidden_sizes must be positive ints, got {set_hidden_sizes}")
    critic = (SetTwinCritic(hidden, num_critics, set_slice, set_hidden) if set_slice
              else TwinCritic(hidden, num_critics))
    return SACNetworks(
        actor=Actor(action_size, hidden, float(lo), float(hi), set_slice, set_hidden, std_param),
        critic=critic,
        observation_size=int(observation_size),
        action_size=int(action_size),
    )


def make_inference_fn(
    networks: SACNetworks,
) -> Callable[..., jax.Array]:
    """``policy(actor_params, obs [..., O], key=None) -> action [..., A]`` in [-1, 1].

    With ``key=None`` the policy is deterministic (``tanh(mean)``, as for evaluation); with a key
    it samples from the squashed Gaussian.
    """

    def policy(actor_params: Params, obs: jax.Array, key: jax.Array | None = None) -> jax.Array:
        mean, log_std = networks.actor_apply(actor_params, obs)
        if key is None:
            return jnp.tanh(mean)
        noise = jax.random.normal(key, mean.shape, mean.dtype)
        return sample_squashed(mean, log_std, noise)[0]

    return policy
