"""SAC and the GA on 2 and 4 emulated CPU devices give the 1-device result; checkpoints move
between device counts (issue 7).

One subprocess (`multidevice_worker.py`) runs everything with 4 emulated devices, since the
device count is fixed when JAX starts; the tests compare the arrays it writes.

Tolerances: on D devices the batch reductions (losses, gradients, the mean reward) sum in
another order, so SAC floats differ by float32 rounding (measured: <= 1e-6 after 34 gradient
steps); everything else -- integers, the GA (no reduction crosses the devices' executions) and
restored checkpoints (saved unsharded) -- must be equal bit for bit.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

WORKER = Path(__file__).with_name("multidevice_worker.py")
RTOL = ATOL = 1e-5


@pytest.fixture(scope="module")
def out(tmp_path_factory):
    out = tmp_path_factory.mktemp("multidevice")
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
    ).strip()
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run(
        [sys.executable, str(WORKER), str(out)], env=env, capture_output=True, text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out


def _load(out, name):
    with np.load(out / f"{name}.npz") as f:
        return {k: f[k] for k in f.files}


def _info(out):
    return json.loads((out / "info.json").read_text())


def _assert_close(a, b, exact=False):
    assert a.keys() == b.keys()
    for k in a:
        x, y = a[k], b[k]
        assert x.shape == y.shape and x.dtype == y.dtype, k
        if exact or x.dtype.kind not in "fc":
            np.testing.assert_array_equal(x, y, err_msg=k)
        else:
            np.testing.assert_allclose(x, y, rtol=RTOL, atol=ATOL, err_msg=k)


@pytest.mark.parametrize("devices", [2, 4])
def test_sac_on_several_devices_equals_one_device(out, devices):
    one = _load(out, "sac_1")
    # The run did what the comparison needs: 20 epochs of 4 envs, the 64-row ring wrapped,
    # 2 gradient steps an epoch once 16 are stored (epochs 4..20) = 2 * 17 = 34; episodes of
    # 8 steps: 4 envs * floor(20 / 8) = 8 finished.
    assert int(one[".epoch"]) == 20 and int(one[".buffer.size"]) == 64
    assert int(one[".grad_steps"]) == 34 and int(one[".episodes"]) == 8
    _assert_close(one, _load(out, f"sac_{devices}"))


def test_sac_tolerance_separates_seeds(out):
    """The tolerance is far below the difference of a real change (another seed)."""
    one, other = _load(out, "sac_1"), _load(out, "sac_seed1")
    key = ".actor_params['params']['MLP_0']['Dense_0']['kernel']"
    assert np.max(np.abs(one[key] - other[key])) > 100 * ATOL


def test_sac_state_is_split_over_the_devices(out):
    info = _info(out)
    assert info["sac_buffer_devices"] == 4 and info["sac_buffer_shard_rows"] == 64 // 4
    assert info["sac_env_devices"] == 4 and info["sac_actor_replicated"]


def test_sac_checkpoint_restores_on_another_device_count(out):
    info = _info(out)
    assert info["ckpt_saved_devices"] == 4
    assert info["ckpt_restored_2_buffer_devices"] == 2
    assert info["ckpt_restored_4_buffer_devices"] == 4
    _assert_close(_load(out, "ckpt_restored_2"), _load(out, "ckpt_restored_4"), exact=True)
    restored = _load(out, "ckpt_restored_2")
    assert int(restored[".epoch"]) == 10 and int(restored[".buffer.size"]) == 40
    # Resumed on 2 devices = the uninterrupted 4-device run (its actor is in sac_4).
    resumed = _load(out, "ckpt_resumed")
    straight = {k.replace(".actor_params", "", 1): v for k, v in _load(out, "sac_4").items()
                if k.startswith(".actor_params")}
    _assert_close(resumed, straight)


@pytest.mark.parametrize("devices", [2, 4])
def test_ga_on_several_devices_equals_one_device(out, devices):
    one = _load(out, "ga_1")
    assert np.all(one["[0].stage"] == 2) and np.all(np.isfinite(one["[1].scores"]))
    _assert_close(one, _load(out, f"ga_{devices}"), exact=True)


def test_ga_memory_resumes_on_another_device_count(out):
    assert _info(out)["ga_restored_devices"] == 2
    resumed, straight = _load(out, "ga_resumed"), _load(out, "ga_straight")
    assert np.all(straight[".stage"] == 3)
    _assert_close(straight, resumed, exact=True)


def test_bad_device_counts_are_clear_errors(out):
    errors = _info(out)["errors"]
    assert "SACConfig.num_envs (6) must be divisible by the number of devices (4)" in (
        errors["sac_num_envs"])
    assert "SACConfig.batch_size (18)" in errors["sac_batch_size"]
    # 1 run x 2 paths x 1 repeat = 2 executions per stage
    assert "(executions per stage) (2) must be divisible by the number of devices (4)" in (
        errors["ga_executions"])
    assert "devices=8 but JAX sees only 4" in errors["too_many_devices"]


def test_train_script_defaults_to_the_devices_that_split_evenly(out):
    # 4 devices, batch 12, buffer 48, 4 eval envs; the count tried goes 4, 3, 2, 1 until all
    # four sizes divide: num_envs 1 -> 1 (the Pendulum default); 2 -> 2; 3 -> 1 (4 % 3 on the
    # eval envs, 3 % 2 on the envs); 4 -> 4; 8 -> 4.
    assert _info(out)["default_devices"] == {"1": 1, "2": 2, "3": 1, "4": 4, "8": 4}

