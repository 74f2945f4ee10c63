"""SAC checkpoints: exact resume, atomic saves under SIGKILL, clear errors for bad checkpoints."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sac_fixtures import PENDULUM, pendulum_config

from mjxassembly.memory import CheckpointError, SACCheckpointer
from mjxassembly.sac import get_trainer, train

N = 1000  # env steps of the straight run; the split run stops at N/2 and resumes


def _leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(x, y) for x, y in zip(la, lb))


@pytest.fixture(scope="module")
def straight():
    """Actor parameters of the N-step run without a stop, which the split runs must equal."""
    return train(PENDULUM, pendulum_config(num_timesteps=N))[0]


def test_resume_is_exact(tmp_path, straight):
    config = pendulum_config(num_timesteps=N)
    half = dataclasses.replace(config, num_timesteps=N // 2)
    train(PENDULUM, half, checkpoint_dir=str(tmp_path))
    ckpt = SACCheckpointer(tmp_path)
    assert ckpt.latest_step() == N // 2
    meta = ckpt.read_metadata()
    assert meta["config"]["hidden_sizes"] == [64, 64] and meta["env_steps"] == N // 2
    assert {"jax", "orbax-checkpoint", "mujoco"} <= set(meta["versions"])
    assert meta["device"]["backend"] == jax.default_backend()
    ckpt.close()
    resumed, metrics = train(PENDULUM, config, checkpoint_dir=str(tmp_path), resume=True)
    assert metrics["env_steps"] == N
    assert _leaves_equal(straight, resumed)  # bitwise, not just close


def test_stop_request_checkpoints_and_resume_is_exact(tmp_path, straight):
    # train.py's Ctrl-C / SIGTERM path: stop() asked after each chunk (500 env steps here)
    config = pendulum_config(num_timesteps=N)
    asked = []
    _, metrics = train(PENDULUM, config, checkpoint_dir=str(tmp_path),
                       stop=lambda: asked.append(1) or True)
    assert asked == [1] and metrics["stopped"] == 1.0 and metrics["env_steps"] == N // 2
    ckpt = SACCheckpointer(tmp_path)
    assert ckpt.latest_step() == N // 2  # written although checkpoint_interval is 0
    ckpt.close()
    resumed, metrics = train(PENDULUM, config, checkpoint_dir=str(tmp_path), resume=True,
                             stop=lambda: False)
    assert metrics["env_steps"] == N and "stopped" not in metrics
    assert _leaves_equal(straight, resumed)


def test_checkpoint_holds_the_whole_training_state(tmp_path):
    config = pendulum_config(num_timesteps=N // 2)
    train(PENDULUM, config, checkpoint_dir=str(tmp_path))
    trainer = get_trainer(PENDULUM, config)
    ckpt = SACCheckpointer(tmp_path)
    state, _ = ckpt.restore(trainer.init(jax.random.PRNGKey(123)))
    ckpt.close()
    assert int(state.epoch) == N // 2 and int(state.buffer.size) == N // 2
    assert int(state.grad_steps) == N // 2 - 100 + 1  # updates from learning_starts = 100 on
    assert not _leaves_equal(state.critic_params, state.target_critic_params)
    assert int(state.actor_opt_state.count) == int(state.grad_steps)
    assert float(jnp.abs(state.env_state.obs).sum()) > 0
    # a policy's parts alone, without a template (mjxassembly.runs.load_run)
    ckpt = SACCheckpointer(tmp_path)
    step, parts = ckpt.restore_parts((("actor_params",), ("epoch",)))
    with pytest.raises(CheckpointError, match="cannot read.*no_such_part"):
        ckpt.restore_parts((("no_such_part",),))
    ckpt.close()
    assert step == N // 2 and int(parts["epoch"]) == N // 2
    assert _leaves_equal(jax.tree.leaves(parts["actor_params"]), jax.tree.leaves(state.actor_params))


def test_resume_with_a_different_network_names_the_run_dir(tmp_path):
    config = pendulum_config(num_timesteps=N // 2)
    train(PENDULUM, config, checkpoint_dir=str(tmp_path))
    other = pendulum_config(num_timesteps=N, hidden_sizes=(32, 32))
    with pytest.raises(CheckpointError, match=f"{tmp_path}.*hidden_sizes"):
        train(PENDULUM, other, checkpoint_dir=str(tmp_path), resume=True)


def test_a_field_newer_than_the_checkpoint_counts_as_its_default():
    from mjxassembly.memory import check_config_compatible

    config = pendulum_config(num_timesteps=N)
    saved = json.loads(json.dumps(dataclasses.asdict(config)))
    del saved["fused_optimizer"]  # a checkpoint from before the field existed
    check_config_compatible({"config": saved}, config, "RUN")  # the default: the run's behaviour
    with pytest.raises(CheckpointError, match="RUN.*fused_optimizer: saved False, now True"):
        check_config_compatible({"config": saved}, dataclasses.replace(config, fused_optimizer=True), "RUN")


def test_fresh_run_refuses_a_dir_with_checkpoints(tmp_path):
    config = pendulum_config(num_timesteps=N // 2)
    train(PENDULUM, config, checkpoint_dir=str(tmp_path))
    with pytest.raises(CheckpointError, match=f"{tmp_path}.*resume=True"):
        train(PENDULUM, config, checkpoint_dir=str(tmp_path))


def test_resume_without_checkpoint_names_the_run_dir(tmp_path):
    with pytest.raises(CheckpointError, match=str(tmp_path)):
        train(PENDULUM, pendulum_config(), checkpoint_dir=str(tmp_path / "empty"), resume=True)


def _tree(seed, n=1000):
    rng = np.random.default_rng(seed)
    return {"w": rng.normal(size=(n, 8)).astype(np.float32), "step": np.array(seed, np.int32)}


def test_mismatched_structure_names_the_run_dir(tmp_path):
    ckpt = SACCheckpointer(tmp_path, async_save=False)
    ckpt.save(1, _tree(1), {"note": "test"})
    with pytest.raises(CheckpointError, match=f"{tmp_path}.*'w'.*float32\\[1000, 8\\]"):
        ckpt.restore(_tree(1, n=999))
    ckpt.close()


def test_corrupt_checkpoint_names_the_run_dir(tmp_path):
    ckpt = SACCheckpointer(tmp_path, async_save=False)
    ckpt.save(1, _tree(1), {"note": "test"})
    ckpt.close()
    files = [p for p in (tmp_path / "1" / "state").rglob("*") if p.is_file()]
    assert files
    for p in files:
        p.write_bytes(b"\x00garbage" * 7)
    ckpt = SACCheckpointer(tmp_path)
    with pytest.raises(CheckpointError, match=str(tmp_path)):
        ckpt.restore(_tree(1))
    ckpt.close()


_SAVER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from mjxassembly.memory import SACCheckpointer

    ckpt = SACCheckpointer(sys.argv[1])
    small = {"w": np.full((1000, 8), 1.0, np.float32), "step": np.array(1, np.int32)}
    ckpt.save(1, small, {"note": "first"})
    ckpt.wait()
    big = {"w": np.random.default_rng(0).normal(size=(64_000_000,)).astype(np.float32),
           "step": np.array(2, np.int32)}
    big["w"][: 8000] = 2.0
    print("saving", flush=True)
    ckpt.save(2, {"w": big["w"], "step": big["step"]}, {"note": "second"})
    time.sleep(600)
    """
)


def test_sigkill_during_save_keeps_the_previous_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-c", _SAVER, str(run_dir)], stdout=subprocess.PIPE, text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    try:
        assert proc.stdout.readline().strip() == "saving"
        # Wait until Orbax has its temporary directory for step 2, i.e. the save is under way.
        deadline = time.monotonic() + 120
        while not any("tmp" in p.name for p in run_dir.iterdir() if p.name.startswith("2")):
            assert time.monotonic() < deadline, "the second save never started"
            assert proc.poll() is None
            time.sleep(0.005)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not (run_dir / "2").exists(), "the save finished before the kill: no test"
    ckpt = SACCheckpointer(run_dir)
    assert ckpt.latest_step() == 1
    state, meta = ckpt.restore({"w": np.zeros((1000, 8), np.float32), "step": np.array(0, np.int32)})
    np.testing.assert_array_equal(state["w"], 1.0)
    assert meta["note"] == "first" and meta["step"] == 1
    ckpt.close()
    assert not any(p.name.startswith("2") for p in Path(run_dir).iterdir())  # tmp dir cleaned


def test_zero_size_and_nested_leaves_round_trip(tmp_path):
    # Orbax refuses zero-size arrays (a scene without sensors has sensordata [N, 0]).
    tree = {"w": np.arange(6.0).reshape(2, 3), "sensordata": np.zeros((4, 0), np.float32),
            "opt": (np.ones(3, np.int32), {"mu": np.full(2, 0.5)})}
    ckpt = SACCheckpointer(tmp_path, async_save=False)
    ckpt.save(3, tree, {})
    template = jax.tree.map(np.zeros_like, tree)
    state, meta = ckpt.restore(template)
    ckpt.close()
    assert meta["step"] == 3
    assert jax.tree.structure(state) == jax.tree.structure(tree)
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(tree)):
        np.testing.assert_array_equal(a, b)
        assert np.shape(a) == np.shape(b)
