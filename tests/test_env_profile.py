"""benchmarks/trace_split.py (env_profile.py --trace, sac_vs_brax.py --trace): HLO ops mapped to
named scopes, nested host events counted once."""

import gzip
import json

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


def test_leaves_keep_kernels_whose_timestamps_overlap_without_nesting():
    # an H100 trace of the env step: consecutive CUDA-graph kernels of one stream overlap by
    # ~0.3 us (up to 1.6); dropping the earlier one of each pair lost 90 % of the kernel time
    ev = lambda ts, dur, name: {"ph": "X", "pid": 1, "tid": 14, "ts": ts, "dur": dur,  # noqa: E731
                                "name": name, "args": {"hlo_module": "m", "hlo_op": name}}
    events = [ev(0.0, 2.0, "a"), ev(1.7, 3.0, "b"), ev(4.5, 1.0, "c"), ev(6.0, 1.0, "d")]
    assert sorted(trace_split.kernel_events(events, "m")) == [("a", 2.0), ("b", 3.0), ("c", 1.0), ("d", 1.0)]


def test_repeat_table_groups_ops_by_launches_per_call():
    # 2 calls: "body" ran 3x a call (a loop), "once" 1x; "body2" shares body's class
    events = [("body", 10.0)] * 6 + [("body2", 1.0)] * 6 + [("once", 4.0)] * 2
    rows = trace_split.repeat_table(events, calls=2)
    assert rows == [{"launches_per_call": 3, "ops": 2, "kernel_ms": pytest.approx(0.033)},
                    {"launches_per_call": 1, "ops": 1, "kernel_ms": pytest.approx(0.004)}]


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
    per_module = trace_split.modules(trace_split.op_table(events))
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


def test_op_scopes_gives_a_command_buffer_call_the_scope_of_its_kernels():
    # XLA:GPU's CUDA graphs: call(...), to_apply=%command_buffer, the call without metadata, its
    # fusions' scope read from their own fused computations; a reduce's region gives nothing
    text = '\n'.join([
        '%fused_computation.7 (param_0: f32[4]) -> f32[4] {',
        '  ROOT %add.1 = f32[4]{0} add(%param_0, %param_0), metadata={op_name="jit(step)/vmap(physics)/add"}',
        '}',
        '%command_buffer (p: f32[4]) -> f32[4] {',
        '  %fusion.2 = f32[4]{0} fusion(%p), kind=kLoop, calls=%fused_computation.7',
        '  ROOT %fusion.4 = f32[4]{0} fusion(%fusion.2), kind=kLoop, calls=%fused_computation.7',
        '}',
        '%region_add (a: f32[], b: f32[]) -> f32[] {',
        '  ROOT %add.9 = f32[] add(%a, %b)',
        '}',
        'ENTRY %main (x: f32[4]) -> f32[] {',
        '  %call.3 = f32[4]{0} call(%x), to_apply=%command_buffer',
        '  ROOT %reduce.5 = f32[] reduce(%x, %zero), dimensions={0}, to_apply=%region_add',
        '}',
    ])
    got = trace_split.op_scopes(text, env_profile.STEP_SCOPES)
    assert got["call.3"] == got["fusion.2"] == got["fusion.4"] == "physics"
    assert got.get("reduce.5", "other") == "other"  # (unplaced ops are left out)
    # a tie between two scopes goes to the first by name, whatever the hash seed
    tie = '\n'.join([
        '%fc (p: f32[4]) -> f32[4] {',
        '  %a.1 = f32[4]{0} add(%p, %p), metadata={op_name="jit(step)/observe/add"}',
        '  ROOT %m.1 = f32[4]{0} multiply(%a.1, %p), metadata={op_name="jit(step)/arm_ik/mul"}',
        '}',
        '  %fusion.9 = f32[4]{0} fusion(%x), kind=kLoop, calls=%fc',
    ])
    assert trace_split.op_scopes(tie, env_profile.STEP_SCOPES)["fusion.9"] == "arm_ik"


def test_saved_op_table_splits_as_the_trace_does(tmp_path):
    meta = [{"ph": "M", "name": "process_name", "pid": 7, "args": {"name": "/device:GPU:0"}}]
    ev = lambda ts, dur, op, module="jit_step": {  # noqa: E731
        "ph": "X", "pid": 7, "tid": 1, "ts": ts, "dur": dur, "name": op,
        "args": {"hlo_op": op, "hlo_module": module}}
    events = meta + [ev(0, 4, "fusion.3"), ev(10, 6, "fusion.3"), ev(20, 2, "copy.2"),
                     ev(30, 5, "neg.1"), ev(40, 3, "fusion.1", "jit_other")]
    table = trace_split.op_table(events)
    assert table == {"jit_step": {"fusion.3": [2, pytest.approx(0.010)], "copy.2": [1, pytest.approx(0.002)],
                                  "neg.1": [1, pytest.approx(0.005)]},
                     "jit_other": {"fusion.1": [1, pytest.approx(0.003)]}}
    text = '\n'.join([
        'HloModule jit_step, entry_computation_layout={()->f32[4]}',
        '  %fusion.3 = f32[4]{0} fusion(%p), kind=kLoop, metadata={op_name="jit(step)/vmap(physics)/while/body/add"}',
        '  ROOT %copy.2 = f32[4]{0} copy(%x), metadata={op_name="jit(step)/observe/physics/mul"}',
        '  %neg.1 = f32[4]{0} negate(%x), metadata={op_name="jit(step)/other_thing/neg"}',
    ])
    with gzip.open(tmp_path / "ops.json.gz", "wt") as f:
        json.dump(table, f)
    with gzip.open(tmp_path / "jit_step.hlo.txt.gz", "wt") as f:
        f.write(text)
    saved = trace_split.saved_split(str(tmp_path), env_profile.STEP_SCOPES)
    live = trace_split.scope_table(trace_split.kernel_events(events, "jit_step"),
                                   trace_split.op_scopes(text, env_profile.STEP_SCOPES), 1, 0.0)
    assert list(saved) == ["jit_step"]  # no HLO text saved for jit_other
    for scope, row in live["scopes"].items():
        assert saved["jit_step"]["scopes"][scope]["launches"] == row["launches"]
        assert saved["jit_step"]["scopes"][scope]["kernel_ms"] == pytest.approx(row["kernel_ms"])
    assert saved["jit_step"]["scopes"]["physics"]["kernel_ms"] == pytest.approx(0.010)


def test_device_activity_counts_every_device_event_once_in_the_busy_union():
    meta = [{"ph": "M", "name": "process_name", "pid": 7, "args": {"name": "/device:GPU:0"}},
            {"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/host:CPU"}}]
    ev = lambda pid, tid, ts, dur, name, op=True: {  # noqa: E731
        "ph": "X", "pid": pid, "tid": tid, "ts": ts, "dur": dur, "name": name,
        "args": {"hlo_op": name, "hlo_module": "m"} if op else {}}
    events = meta + [
        ev(7, 1, 0, 10, "fusion.1"), ev(7, 2, 5, 10, "gemm", op=False),  # two streams: 0-15 busy
        ev(7, 1, 30, 2, "Memcpy DtoH", op=False),  # 30-32
        ev(1, 1, 0, 100, "host_thunk"),  # host events never count
    ]
    got = trace_split.device_activity(events, calls=2, wall_s=100e-6)
    # union 15 + 2 = 17 us over 2 calls = 0.0085 ms; wall 100 us / 2 = 0.05 ms per call
    assert got["busy_ms"] == pytest.approx(0.0085) and got["idle_ms"] == pytest.approx(0.05 - 0.0085)
    assert got["events"] == 1.5
    assert got["unattributed"] == {"events": 1.0, "ms": pytest.approx(0.006)}  # (10 + 2) us / 2
    assert got["memcpy"] == {"events": 0.5, "ms": pytest.approx(0.001)}
    assert got["memcpy_by_name"] == {"Memcpy DtoH": {"events": 0.5, "ms": pytest.approx(0.001)}}
    assert trace_split.device_activity(meta[1:] + [events[-1]], 1, 1.0) is None  # XLA:CPU trace
    spanning = trace_split.device_activity(events, calls=2, wall_s=None)  # e.g. a compile inside
    assert spanning["idle_ms"] is None and spanning["busy_ms"] == pytest.approx(0.0085)
    assert "idle" not in trace_split.describe_device(spanning) and \
        "idle 0.04 ms" in trace_split.describe_device(got)
    once = trace_split.device_activity(events, calls=1, wall_s=None)  # the copies by name too
    assert trace_split.describe_device(once).endswith("memcpy 1 (0.00 ms); Memcpy DtoH 1")


def test_trace_window_profiles_from_the_first_report_at_its_step_to_the_next(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(jax.profiler, "start_trace", lambda d, **k: calls.append(("start", d)))
    monkeypatch.setattr(jax.profiler, "stop_trace", lambda: calls.append(("stop",)))
    with trace_split.TraceWindow(str(tmp_path), start_step=10) as w:
        for step in (0, 8, 16, 24, 32):
            w.at(step)
    assert calls == [("start", str(tmp_path)), ("stop",)] and w.window == (16, 24)
    calls.clear()
    with pytest.raises(RuntimeError):  # a run that fails inside the window stops the profiler
        with trace_split.TraceWindow(str(tmp_path), start_step=10) as w:
            w.at(16)
            raise RuntimeError("cut off")
    assert calls == [("start", str(tmp_path)), ("stop",)] and w.window is None
    calls.clear()
    with trace_split.TraceWindow(str(tmp_path), start_step=40) as w:  # never reached
        for step in (16, 32):
            w.at(step)
    assert calls == [] and w.window is None


def test_command_buffers_are_listed_per_call_costliest_first():
    table = {"jit__chunk": {"command_buffer_1": [64, 2.0], "fusion.3": [8, 9.0], "command_buffer_2": [8, 4.0]},
             "jit__evaluate": {"fusion.1": [4, 1.0]}}
    assert trace_split.command_buffers(table, 4) == {
        "jit__chunk": [["command_buffer_2", 2.0, 1.0], ["command_buffer_1", 16.0, 0.5]]}
