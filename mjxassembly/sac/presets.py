"""Per-task SAC defaults of ``train.py`` and the issue-5 benchmarks (one source for both).

Installation: the thesis's SAC settings (Sec. 3.5.2: 400 x 300, learning rate 3e-4, tau
0.02, batch 256, buffer 10^6) with many envs on a GPU; its 100-step limit is terminal (the
thesis' done at ep_max; R2/R3 count the steps left, Eq. 3-12), and the temperature starts at
0.1: at alpha = 1 the soft objective's per-step entropy term (-alpha log pi, about -6 alpha at
the target entropy -6) outweighs r_t <= 2, so ending an episode early by a crash pays.
One gradient step per env step on both devices (``update_to_data`` 1.0: ``grad_updates``
defaults to ``num_envs``), the ratio the CPU learning runs used (benchmarks/RESULTS.md: Task 1
stage 1 in about 36k env steps with 8 envs). The GPU default is 64 envs, not 256. At 256 envs
and the same ratio, the first H100 curriculum run's temperature rose from 0.1 to 2.6 and its
q to 3,640 within 200k env steps. Stage 1 then took 600k env steps. The 2-core CPU
reproduced that with the C engine: q 351 and rising at 22k steps, against 107 and 13 %
success at 23k with 64 envs (RESULTS, "Env count on the CPU"). With UTD 1 the gradient steps,
not the physics, bound the GPU's env steps/s, so fewer envs cost little speed.

Pendulum: RL Zoo's tuned Pendulum-v1 settings.

``num_envs`` is per device kind (``"gpu"`` for any accelerator, ``"cpu"``); the gradient steps
per epoch follow from it, `grad_updates`.
"""

from __future__ import annotations

from types import MappingProxyType

INSTALLATION = MappingProxyType(dict(
    steps=1_000_000, hidden=(400, 300), lr=3e-4, tau=0.02, batch_size=256,
    buffer_size=1_000_000, learning_starts=10_000, episode_length=100,
    num_envs={"gpu": 64, "cpu": 8}, update_to_data=1.0,
    init_alpha=0.1, bootstrap_truncation=False,
))

PENDULUM = MappingProxyType(dict(
    steps=20_000, hidden=(256, 256), lr=1e-3, tau=0.005, batch_size=256,
    buffer_size=1_000_000, learning_starts=100, episode_length=200,
    num_envs={"gpu": 1, "cpu": 1}, update_to_data=1.0,
    init_alpha=1.0, bootstrap_truncation=True,
))

PRESETS = MappingProxyType({"installation": INSTALLATION, "pendulum": PENDULUM})
"""``train.py --env`` name -> its defaults."""


NETWORKS = ("mlp", "set")
"""``--network`` choices of ``train.py`` and the benchmarks (`network_fields`)."""


def network_fields(network: str) -> dict:
    """`SACConfig` fields of ``--network``: ``{}`` for ``"mlp"`` (the thesis's networks on the
    flat observation), the installation observation's connector rows as ``set_slice`` for
    ``"set"`` (an order-invariant encoder in front, `mjxassembly.sac.networks.SetEncoder`)."""
    if network not in NETWORKS:
        raise ValueError(f"network must be one of {NETWORKS}, got {network!r}")
    if network == "mlp":
        return {}
    from mjxassembly.envs.installation_task import CONNECTOR_SET

    return {"set_slice": CONNECTOR_SET}


def grad_updates(preset, num_envs: int) -> int:
    """Gradient steps per epoch of ``num_envs`` new transitions at the preset's update-to-data
    ratio (at least one)."""
    return max(1, round(preset["update_to_data"] * num_envs))


def sac_config(preset, device: str, steps: int | None = None, *, num_envs: int | None = None,
               reports: int = 20, evaluations: int = 20, whole_chunks: bool = False, **overrides):
    """The `mjxassembly.sac.SACConfig` of ``preset`` (a mapping above) on ``device``
    (``"gpu"`` or ``"cpu"``), as ``train.py`` and the issue-5 benchmarks build it.

    ``steps``, ``num_envs``: None takes the preset's; the gradient steps per epoch follow
    from the env count at the preset's update-to-data ratio (`grad_updates`) unless
    ``grad_updates_per_step`` is given. ``reports``: about how many chunks (progress
    lines, CSV rows, curriculum checks) the run is split into, at most 1,000 epochs each;
    ``evaluations``: about how many deterministic evaluations it logs (0: none, no evaluation
    program compiled: ``num_eval_envs`` 0, `mjxassembly.sac.SACConfig`). ``whole_chunks`` rounds
    the run up to a multiple of the chunk (at most one chunk longer), so every chunk runs the
    same compiled program. ``overrides``: any other `SACConfig` field; the learning rate sets
    the temperature's too unless ``alpha_learning_rate`` is given. The learning start is at
    most half the run.
    """
    from mjxassembly.sac.train import SACConfig

    if device not in ("gpu", "cpu"):
        raise ValueError(f"device must be 'gpu' or 'cpu', got {device!r}")
    steps = preset["steps"] if steps is None else steps
    num_envs = preset["num_envs"][device] if num_envs is None else num_envs
    if steps < 2 or num_envs < 1 or reports < 1 or evaluations < 0:
        raise ValueError(f"need steps >= 2, num_envs >= 1, reports >= 1, evaluations >= 0; "
                         f"got {steps}, {num_envs}, {reports}, {evaluations}")
    epochs = -(-steps // num_envs)
    chunk = max(1, min(1000, epochs // reports))
    if whole_chunks:
        steps = -(-epochs // chunk) * chunk * num_envs
    lr = overrides.pop("learning_rate", preset["lr"])
    fields = dict(
        num_envs=num_envs, num_timesteps=steps, batch_size=preset["batch_size"],
        hidden_sizes=tuple(preset["hidden"]), learning_rate=lr, alpha_learning_rate=lr,
        tau=preset["tau"], init_alpha=preset["init_alpha"],
        bootstrap_truncation=preset["bootstrap_truncation"], buffer_size=preset["buffer_size"],
        learning_starts=min(preset["learning_starts"], steps // 2),
        grad_updates_per_step=grad_updates(preset, num_envs),
        episode_length=preset["episode_length"], epochs_per_chunk=chunk,
        eval_interval=max(steps // evaluations, num_envs) if evaluations else 0,
    )
    if not evaluations:  # none at all, and no evaluation program compiled
        fields["num_eval_envs"] = 0
    unknown = set(overrides) - set(SACConfig.__dataclass_fields__)
    if unknown:
        raise TypeError(f"unknown SACConfig fields: {sorted(unknown)}")
    fields.update(overrides)
    if "hidden_sizes" in overrides:
        fields["hidden_sizes"] = tuple(overrides["hidden_sizes"])
    return SACConfig(**fields)
