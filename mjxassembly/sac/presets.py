"""Per-task SAC defaults of ``train.py`` and the issue-5 benchmarks (one source for both).

Installation: the thesis's SAC settings (Sec. 3.5.2: 400 x 300, learning rate 3e-4, tau
0.02, batch 256, buffer 10^6) with many envs on a GPU; its 100-step limit is terminal (the
thesis' done at ep_max; R2/R3 count the steps left, Eq. 3-12), and the temperature starts at
0.1: at alpha = 1 the soft objective's per-step entropy term (-alpha log pi, about -6 alpha at
the target entropy -6) outweighs r_t <= 2, so ending an episode early by a crash pays.
One gradient step per env step on both devices (``grad_updates`` = ``num_envs``): the
update-to-data ratio the learning measurements were made at (benchmarks/RESULTS.md: Task 1
stage 1 in about 36k env steps on a CPU with 8 envs; before that change the GPU default was
64 gradient steps per 256 envs, which was never seen to learn).

Pendulum: RL Zoo's tuned Pendulum-v1 settings.

``num_envs`` and ``grad_updates`` are per device kind (``"gpu"`` for any accelerator, ``"cpu"``).
"""

from __future__ import annotations

from types import MappingProxyType

INSTALLATION = MappingProxyType(dict(
    steps=1_000_000, hidden=(400, 300), lr=3e-4, tau=0.02, batch_size=256,
    buffer_size=1_000_000, learning_starts=10_000, episode_length=100,
    num_envs={"gpu": 256, "cpu": 8}, grad_updates={"gpu": 256, "cpu": 8},
    init_alpha=0.1, bootstrap_truncation=False,
))

PENDULUM = MappingProxyType(dict(
    steps=20_000, hidden=(256, 256), lr=1e-3, tau=0.005, batch_size=256,
    buffer_size=1_000_000, learning_starts=100, episode_length=200,
    num_envs={"gpu": 1, "cpu": 1}, grad_updates={"gpu": 1, "cpu": 1},
    init_alpha=1.0, bootstrap_truncation=True,
))

PRESETS = MappingProxyType({"installation": INSTALLATION, "pendulum": PENDULUM})
"""``train.py --env`` name -> its defaults."""
