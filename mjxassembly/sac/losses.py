"""Soft Actor-Critic losses and the Polyak target update.

Equations from Haarnoja et al. (2019), "Soft Actor-Critic Algorithms and Applications"
(arXiv:1812.05905), the version with an automatically tuned temperature that the thesis uses
(Sec. 2.2.3, objective Eq. (2-4): ``J(pi) = E[sum_t r(s_t, a_t) - alpha log pi(a_t|s_t)]``).

All losses are pure functions of parameters and arrays. The Gaussian noise of the
reparameterised samples is an argument (``noise``, standard normal, ``[B, A]``), not a key, so
that the losses are deterministic and can be checked against hand-computed values.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mjxassembly.sac.buffer import Transition
from mjxassembly.sac.networks import Params, SACNetworks, sample_squashed


class CriticAux(NamedTuple):
    """Diagnostics of the critic loss (means over the batch)."""

    q: jax.Array
    target_q: jax.Array


def critic_loss(
    critic_params: Params,
    target_critic_params: Params,
    actor_params: Params,
    log_alpha: jax.Array,
    batch: Transition,
    next_noise: jax.Array,
    *,
    networks: SACNetworks,
    discount: float,
    reward_scale: float = 1.0,
) -> tuple[jax.Array, CriticAux]:
    """Twin soft Q loss, Eq. (5)-(6) of Haarnoja et al. (2019) with clipped double-Q.

    ``y = s r + gamma d (min_j Qbar_j(s', a') - alpha log pi(a'|s'))``, ``a' ~ pi(.|s')``
    (Eq. (3): the soft value of s' estimated with one sample), and
    ``J_Q = mean_b w_b sum_j 1/2 (Q_j(s_b, a_b) - y_b)^2``,
    where ``Qbar`` are the Polyak-averaged target critics, ``d`` the transition's discount flag
    (0 at a terminal state), ``s`` the reward scale and ``w`` the per-transition weight (0 masks
    a transition whose next observation is not the true successor state). The target is held
    constant (stop-gradient).

    Args:
        batch: transitions with leading batch dimension B.
        next_noise: standard normal noise for ``a'``, shape ``[B, A]``.

    Returns:
        ``(loss [], CriticAux)``.
    """
    alpha = jnp.exp(log_alpha)
    next_mean, next_log_std = networks.actor_apply(actor_params, batch.next_obs)
    next_action, next_log_prob = sample_squashed(next_mean, next_log_std, next_noise)
    next_q = networks.critic_apply(target_critic_params, batch.next_obs, next_action)
    next_v = jnp.min(next_q, axis=-1) - alpha * next_log_prob
    target = reward_scale * batch.reward + discount * batch.discount * next_v
    target = jax.lax.stop_gradient(target)
    q = networks.critic_apply(critic_params, batch.obs, batch.action)
    sq_err = 0.5 * jnp.sum(jnp.square(q - target[:, None]), axis=-1)
    loss = jnp.sum(batch.weight * sq_err) / jnp.maximum(jnp.sum(batch.weight), 1.0)
    return loss, CriticAux(q=jnp.mean(q), target_q=jnp.mean(target))


def actor_loss(
    actor_params: Params,
    critic_params: Params,
    log_alpha: jax.Array,
    obs: jax.Array,
    noise: jax.Array,
    *,
    networks: SACNetworks,
) -> tuple[jax.Array, jax.Array]:
    """Policy loss, Eq. (7) of Haarnoja et al. (2019) with the reparameterisation of Eq. (8)-(9).

    ``J_pi = mean_b [alpha log pi(f(eps_b; s_b) | s_b) - min_j Q_j(s_b, f(eps_b; s_b))]``;
    the temperature is held constant here (it has its own loss, `alpha_loss`).

    Args:
        obs: observations, shape ``[B, O]``.
        noise: standard normal noise, shape ``[B, A]``.

    Returns:
        ``(loss [], log_prob [B])``; ``log_prob`` (no gradient) feeds `alpha_loss`.
    """
    alpha = jax.lax.stop_gradient(jnp.exp(log_alpha))
    mean, log_std = networks.actor_apply(actor_params, obs)
    action, log_prob = sample_squashed(mean, log_std, noise)
    q = networks.critic_apply(critic_params, obs, action)
    loss = jnp.mean(alpha * log_prob - jnp.min(q, axis=-1))
    return loss, jax.lax.stop_gradient(log_prob)


ALPHA_LOSSES = ("log_alpha", "alpha")
"""The forms of `alpha_loss`."""


def alpha_loss(log_alpha: jax.Array, log_prob: jax.Array, target_entropy: float,
               form: str = "log_alpha") -> jax.Array:
    """Temperature loss, Eq. (18) of Haarnoja et al. (2019), optimised over ``log alpha``.

    Eq. (18) is ``J(alpha) = E[-alpha log pi(a|s) - alpha Hbar]``. We descend on ``log alpha``
    (alpha stays positive without a constraint) with
    ``J = -log_alpha * mean(log pi(a|s) + Hbar)`` (``form="log_alpha"``, the default, as
    Stable-Baselines3): its gradient ``-(mean log pi + Hbar)`` has the sign of Eq. (18)'s
    gradient in alpha, so alpha grows while the policy entropy ``-log pi`` is below the target
    ``Hbar`` and shrinks while above. ``form="alpha"`` is Eq. (18) itself,
    ``J = -alpha * mean(log pi + Hbar)`` with ``alpha = exp(log_alpha)``, as Brax's SAC: the
    same sign, its gradient in ``log alpha`` scaled by alpha.

    Args:
        log_alpha: scalar.
        log_prob: log pi of fresh policy samples, shape ``[B]`` (treated as constant).
        target_entropy: Hbar (default in `SACConfig`: -|A|).
        form: "log_alpha" or "alpha" (above).
    """
    gap = jnp.mean(jax.lax.stop_gradient(log_prob) + target_entropy)
    if form == "log_alpha":
        return -log_alpha * gap
    if form == "alpha":
        return -jnp.exp(log_alpha) * gap
    raise ValueError(f"alpha loss form must be one of {ALPHA_LOSSES}, got {form!r}")


def polyak_update(target: Params, online: Params, tau: float) -> Params:
    """``target <- (1 - tau) target + tau online`` leaf by leaf (Haarnoja et al. 2019, Alg. 1).

    The thesis uses ``tau = 0.02`` (Sec. 3.5.2).
    """
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)
