"""Soft Actor-Critic (Haarnoja et al. 2018/2019) with a compiled training epoch.

``params, metrics = train(env, SACConfig(...))`` trains on any unbatched `brax.envs.Env`;
``make_inference_fn(config, observation_size, action_size)`` turns the returned actor
parameters into a policy.
"""

from mjxassembly.sac.networks import SACNetworks, make_networks
from mjxassembly.sac.train import (
    BestPolicy,
    EpisodeHook,
    EpisodeWindow,
    NonFiniteError,
    SACConfig,
    Trainer,
    TrainingState,
    get_trainer,
    train,
)


def make_inference_fn(config: SACConfig, observation_size: int, action_size: int):
    """``policy(actor_params, obs [..., O], key=None) -> action [..., A]`` for ``config``'s
    network sizes; deterministic (tanh of the mean) without a key."""
    from mjxassembly.sac.networks import make_inference_fn as _make
    from mjxassembly.sac.train import networks_for

    return _make(networks_for(config, observation_size, action_size))


__all__ = [
    "BestPolicy",
    "EpisodeHook",
    "EpisodeWindow",
    "NonFiniteError",
    "SACConfig",
    "SACNetworks",
    "Trainer",
    "TrainingState",
    "get_trainer",
    "make_inference_fn",
    "make_networks",
    "train",
]
