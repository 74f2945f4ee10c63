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


def grad_updates(preset, num_envs: int) -> int:
    """Gradient steps per epoch of ``num_envs`` new transitions at the preset's update-to-data
    ratio (at least one)."""
    return max(1, round(preset["update_to_data"] * num_envs))
