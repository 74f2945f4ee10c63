"""benchmarks/trace_split.py (env_profile.py --trace, sac_vs_brax.py --trace): HLO ops mapped to
named scopes, nested host events counted once."""

import jax
import jax.numpy as jnp
import pytest
from script_modules import load

env_profile = load("benchmarks/env_profile.py")
trace_split = load("benchmarks/trace_split.py")


def test_leaves_drop_an_event_that_encloses_others():
    ev = lambda ts, dur, name, tid=1: {"ph": "X", "pid": 1, "tid": tid, "ts": ts, "dur": dur,  # noqa: E731
                                       "name": name, "args": {"hlo_module": "m", "hlo_op": name}}
    events = [ev(0, 10, "while.1"), ev(1, 3, "body_a"), ev(5, 4, "body_b"), ev(12, 2, "after"),
              ev(0, 5, "other_thread", tid=2)]
    got = trace_split.kernel_events(events, "m")
    assert sorted(got) == [("after", 2.0), ("body_a", 3.0), ("body_b", 4.0), ("other_thread", 5.0)]


def test_trace_splits_a_jitted_function_by_named_scope(tmp_path):
    def f(x):
        with jax.named_scope("physics"):  # three transcendentals per element of 512 x 512
            y = jnp.sin(jnp.cos(x) * jnp.exp(x))
        with jax.named_scope("observe"):  # a running sum over 16 x 512
            z = jnp.cumsum(y[:16], 0) * 2.0
        return y, z + 1.0  # (y whole: else XLA computes only the rows that z reads)

    x = jnp.ones((512, 512))[None]
    compiled = jax.jit(jax.vmap(f)).lower(x).compile()
    jax.block_until_ready(compiled(x))
    out = env_profile.trace_step(compiled, (x,), 3, str(tmp_path))
    assert out["calls"] == 3 and out["kernel_ms"] > 0
    assert out["wall_ms"] >= out["kernel_ms"] * 0.5  # kernels overlap threads at most a little
    # the costliest fusion lies in the physics scope (an elementwise one: XLA:CPU drops the
    # metadata of dots, which op_scopes then gives their users' scope)
    assert max(out["scopes"], key=lambda k: out["scopes"][k]["kernel_ms"]) == "physics"
    assert "observe" in out["scopes"]
    assert sum(s["kernel_ms"] for s in out["scopes"].values()) == pytest.approx(out["kernel_ms"])
    events, _ = trace_split.load_events(str(tmp_path))
    per_module = trace_split.modules(events)
    assert per_module[out["module"]]["launches"] == pytest.approx(
        3 * sum(s["launches"] for s in out["scopes"].values()))


def test_op_scopes_reads_the_first_scope_of_op_name():
    text = '\n'.join([
        '  %fusion.3 = f32[4]{0} fusion(%p), kind=kLoop, metadata={op_name="jit(step)/vmap(physics)/while/body/add"}',
        '  ROOT %copy.2 = f32[4]{0} copy(%x), metadata={op_name="jit(step)/observe/physics/mul"}',
        '  %tuple.1 = (f32[4]) tuple(%x)',
        '  %neg.1 = f32[4]{0} negate(%x), metadata={op_name="jit(step)/other_thing/neg"}',
    ])
    assert trace_split.op_scopes(text, env_profile.STEP_SCOPES) == {"fusion.3": "physics", "copy.2": "observe", "neg.1": "other"}
