"""SAC and the GA on 1, 2 and 4 emulated CPU devices; writes the results for test_multidevice.py.

The device count is fixed when JAX starts, so `test_multidevice.py` runs this file in a
subprocess with ``XLA_FLAGS=--xla_force_host_platform_device_count=4`` and compares what it
writes to OUT_DIR:

* ``sac_<D>.npz``: every leaf of the SAC `TrainingState` after two chunks on D devices (same
  global batch, key and config); ``sac_seed1.npz``: one device, another seed (a result that
  must differ). ``ga_<D>.npz``: the GA state and record after two stages of two toy runs.
* ``ckpt_restored_<D>.npz``: the checkpoint written by a 4-device run, restored into the state
  of a D-device trainer; ``ckpt_resumed.npz``: actor parameters of the run resumed on 2
  devices (to compare with the uninterrupted run's, in ``sac_4.npz``).
* ``ga_resumed.npz``: a GA memory saved on 4 devices, resumed on 2 for a third stage;
  ``ga_straight.npz``: three stages on one device.
* ``info.json``: devices of the arrays, error messages of bad device counts.

    XLA_FLAGS=--xla_force_host_platform_device_count=4 python tests/multidevice_worker.py OUT
"""

import dataclasses
import json
import sys
from pathlib import Path

import jax
import numpy as np

from mjxassembly.envs.pendulum import PendulumEnv
from mjxassembly.ga import DLO
from mjxassembly.ga.evolve import GA, GAConfig
from mjxassembly.ga.memory import Memory
from mjxassembly.ga.toy import ToyExecutor, toy_path
from mjxassembly.memory import SACCheckpointer
from mjxassembly.sac import SACConfig, get_trainer, train

ENV = PendulumEnv()
# 4 envs x 20 epochs = 80 transitions into 64 rows: the ring wraps across the device blocks;
# episodes of 8 steps end (and reset) 10 times per env; 2 gradient steps an epoch from
# 16 stored transitions on.
SAC = SACConfig(
    num_envs=4, num_timesteps=80, batch_size=16, hidden_sizes=(16, 16), buffer_size=64,
    learning_starts=16, grad_updates_per_step=2, episode_length=8, epochs_per_chunk=10,
    num_eval_envs=4, learning_rate=1e-3, alpha_learning_rate=1e-3,
)
EXECUTOR = ToyExecutor(n_k=32)
GA_CONFIG = GAConfig(n_paths=4, repeats=2)
GA_RUNS = [toy_path()] * 2


def _flat(tree) -> dict[str, np.ndarray]:
    return {
        jax.tree_util.keystr(path): np.asarray(leaf)
        for path, leaf in jax.tree_util.tree_flatten_with_path(jax.device_get(tree))[0]
    }


def _sac_state(devices: int, seed: int = 0):
    trainer = get_trainer(ENV, SAC, devices=devices)
    state = trainer.init(jax.random.PRNGKey(seed))
    for _ in range(SAC.num_epochs // SAC.epochs_per_chunk):
        state, _ = trainer.run_chunk(state, SAC.epochs_per_chunk)
    return state


def _devices_of(x) -> int:
    return len(x.sharding.device_set)


def main(out: Path) -> None:
    if jax.device_count() != 4:
        raise SystemExit(f"expected 4 emulated devices, JAX sees {jax.device_count()}")
    info: dict = {}
    for d in (1, 2, 4):
        state = _sac_state(d)
        np.savez(out / f"sac_{d}.npz", **_flat(state))
        if d == 4:
            info["sac_buffer_devices"] = _devices_of(state.buffer.data.obs)
            shard = state.buffer.data.obs.addressable_shards[0]
            info["sac_buffer_shard_rows"] = shard.data.shape[0]
            info["sac_env_devices"] = _devices_of(state.env_state.obs)
            info["sac_actor_replicated"] = bool(
                jax.tree.leaves(state.actor_params)[0].sharding.is_fully_replicated
            )
    np.savez(out / "sac_seed1.npz", **_flat(_sac_state(1, seed=1)))

    # Checkpoint written on 4 devices, restored and resumed on 2.
    ckpt_dir = out / "ckpt"
    half = dataclasses.replace(SAC, num_timesteps=SAC.num_timesteps // 2)
    train(ENV, half, checkpoint_dir=str(ckpt_dir), devices=4)
    ckpt = SACCheckpointer(ckpt_dir)
    for d in (2, 4):
        restored, meta = ckpt.restore(get_trainer(ENV, SAC, devices=d).init(jax.random.PRNGKey(9)))
        np.savez(out / f"ckpt_restored_{d}.npz", **_flat(restored))
        info[f"ckpt_restored_{d}_buffer_devices"] = _devices_of(restored.buffer.data.obs)
    info["ckpt_saved_devices"] = meta["devices"]
    ckpt.close()
    resumed, _ = train(ENV, SAC, checkpoint_dir=str(ckpt_dir), resume=True, devices=2)
    np.savez(out / "ckpt_resumed.npz", **_flat(resumed))

    for d in (1, 2, 4):
        ga = GA(EXECUTOR, GA_CONFIG, DLO, devices=d)
        state = ga.init(jax.random.PRNGKey(0), GA_RUNS)
        for _ in range(2):
            state, record = ga.stage(state)
        np.savez(out / f"ga_{d}.npz", **_flat((state, record)))
        if d == 4:
            memory = Memory.create(out / "ga_memory", config=GA_CONFIG, paths=GA_RUNS,
                                   n_k=EXECUTOR.n_k, score=DLO.name, executor={"name": "toy"})
            ga.run(ga.init(jax.random.PRNGKey(0), GA_RUNS), max_stages=2, memory=memory)
            memory.close()
        if d == 1:
            np.savez(out / "ga_straight.npz", **_flat(ga.run(state, max_stages=3)))
    ga2 = GA(EXECUTOR, GA_CONFIG, DLO, devices=2)
    memory = Memory.open(out / "ga_memory")
    state = memory.restore(ga2.init(jax.random.PRNGKey(5), GA_RUNS))
    info["ga_restored_devices"] = _devices_of(state.population)
    np.savez(out / "ga_resumed.npz", **_flat(ga2.run(state, max_stages=3)))
    memory.close()

    errors = {}
    for name, make in {
        "sac_num_envs": lambda: get_trainer(ENV, dataclasses.replace(SAC, num_envs=6), devices=4),
        "sac_batch_size": lambda: get_trainer(
            ENV, dataclasses.replace(SAC, batch_size=18), devices=4),
        "ga_executions": lambda: GA(EXECUTOR, GAConfig(n_paths=2), DLO, devices=4).init(
            jax.random.PRNGKey(0), [toy_path()]),
        "too_many_devices": lambda: get_trainer(ENV, SAC, devices=8),
    }.items():
        try:
            make()
            errors[name] = None
        except ValueError as err:
            errors[name] = str(err)
    info["errors"] = errors

    # train.py's default device count: the most of the 4 that split every batch evenly
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import train as train_script

    info["default_devices"] = {
        str(n): train_script._default_devices(dataclasses.replace(SAC, num_envs=n, batch_size=12, buffer_size=48, num_eval_envs=4))
        for n in (1, 2, 3, 4, 8)
    }
    (out / "info.json").write_text(json.dumps(info, indent=2))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
