"""Split a ``jax.profiler`` trace of a compiled program by the program's ``jax.named_scope``s
(benchmarks/env_profile.py, benchmarks/sac_vs_brax.py).

Each executed HLO op of the trace is mapped to its scope through the ``op_name`` metadata of
the compiled module's text (``compiled.as_text()``); ops outside every scope count as
``other``. Kernel time is the sum of the ops' durations (on a GPU the device's kernels; on
XLA:CPU the host threads' op events, an enclosing ``while`` counted once through its body);
the wall time no kernel covers is launch gaps and host round trips (e.g. the predicate of a
``while`` or ``cond``, which XLA:GPU copies to the host).
"""

from __future__ import annotations

import glob
import gzip
import json
import os
import re
from collections import defaultdict

_HLO_INSTR = re.compile(r"^\s*(?:ROOT\s+)?%?([^\s=]+)\s*=\s")
_HLO_OP_NAME = re.compile(r'metadata=\{[^}]*?op_name="([^"]*)"')
_HLO_CALLS = re.compile(r"(?:calls|to_apply)=%?([^\s,}]+)")
_HLO_COMPUTATION = re.compile(r"^(?:ENTRY\s+)?%?([^\s(]+)\s*\(.*\{\s*$")


def _scope_of(op_name: str, scopes) -> str:
    for part in op_name.split("/"):
        inner = part[part.index("(") + 1:-1] if part.endswith(")") and "(" in part else part
        if inner in scopes:
            return inner
    return "other"


def op_scopes(hlo_text: str, scopes) -> dict[str, str]:
    """``{HLO instruction name: scope}`` of a compiled module's text (``compiled.as_text()``):
    the first path component of the instruction's ``op_name`` that names one of ``scopes``
    (a transform may wrap it, ``vmap(physics)``), else ``"other"``. A fusion without metadata
    takes the most common scope of the computation it calls, and so does a ``call`` (XLA:GPU
    wraps runs of kernels into ``call(...), to_apply=%command_buffer``, a CUDA graph, and
    the trace may name the graph's kernels after that call); an op still without one (XLA:CPU
    drops the metadata of the dots it rewrites) that of the first of its users that has one.
    (A reduction's ``to_apply`` region holds no scoped op, so it gives nothing.)"""
    own, calls, members, users = {}, {}, defaultdict(list), defaultdict(list)
    instructions = set()
    computation = None
    for line in hlo_text.splitlines():
        m = _HLO_COMPUTATION.match(line)
        if m:
            computation = m.group(1)
            continue
        m = _HLO_INSTR.match(line)
        if not m:
            continue
        name = m.group(1)
        instructions.add(name)
        members[computation].append(name)
        op = _HLO_OP_NAME.search(line)
        if op:
            own[name] = _scope_of(op.group(1), scopes)
        c = _HLO_CALLS.search(line)
        if c:
            calls[name] = c.group(1)
        body = re.sub(r"(calls|to_apply|condition|body)=%?[^\s,}]+", "", line.split("=", 1)[1])
        for operand in re.findall(r"%([^\s,)]+)", body):
            users[operand].append(name)
    out = dict(own)
    for _ in range(4):  # a command buffer's fusions may take theirs from their own callees (ties:
        # the first scope by name, so the split does not depend on the hash seed)
        changed = False
        for name, callee in calls.items():
            if out.get(name, "other") == "other":
                inside = [out[i] for i in members.get(callee, []) if out.get(i, "other") != "other"]
                if inside:
                    out[name], changed = max(sorted(set(inside)), key=inside.count), True
        if not changed:
            break
    for _ in range(8):  # along chains of unattributed users
        changed = False
        for name, uses in users.items():
            if name in instructions and out.get(name, "other") == "other":
                scope = next((out[u] for u in uses if out.get(u, "other") != "other"), None)
                if scope:
                    out[name], changed = scope, True
        if not changed:
            break
    return out


def _op_events(trace_events):
    """The executed HLO ops of a Chrome/Perfetto trace: the device's events where the trace has
    device processes (``/device:GPU``), else the host's (XLA:CPU runs ops on host threads),
    an enclosing event counted once through the ones it spans (`_leaves`)."""
    ops = [e for e in trace_events if e.get("ph") == "X" and "hlo_op" in e.get("args", {})]
    device = [e for e in _device_events(trace_events) if "hlo_op" in e.get("args", {})]
    return _leaves(device or ops)


def _device_events(trace_events):
    """The complete (``"X"``) events of the trace's device processes (``/device:``)."""
    names = {e["pid"]: e["args"].get("name", "") for e in trace_events
             if e.get("ph") == "M" and e.get("name") == "process_name"}
    return [e for e in trace_events
            if e.get("ph") == "X" and "/device:" in names.get(e.get("pid"), "")]


def device_activity(trace_events, calls: float, wall_s: float | None) -> dict | None:
    """Everything the trace's device processes (``/device:``) ran, per call, whether or not an
    event names an HLO op: ``events``; ``busy_ms``, the union of their intervals over all
    streams; ``idle_ms``, the wall time no device event covers (host work, launch gaps, syncs;
    None without a ``wall_s``, e.g. for a trace that spans a compile);
    ``unattributed`` (events without ``hlo_op``, e.g. library kernels or copies the split by
    scope cannot place) and ``memcpy`` (copies, e.g. a ``while`` predicate to the host), each
    ``{"events", "ms"}``, and ``memcpy_by_name`` (the copies by event name, e.g. ``MemcpyDtoH``
    against ``MemcpyDtoD``). ``None`` when the trace has no device process (XLA:CPU)."""
    evs = _device_events(trace_events)
    if not evs:
        return None
    spans = sorted((float(e["ts"]), float(e["ts"]) + float(e.get("dur", 0.0))) for e in evs)
    busy, (lo, hi) = 0.0, spans[0]
    for a, b in spans[1:]:
        if a > hi:
            busy, lo, hi = busy + hi - lo, a, b
        else:
            hi = max(hi, b)
    busy += hi - lo

    def events_ms(sel):  # count and ms per call
        return {"events": len(sel) / calls, "ms": sum(float(e.get("dur", 0.0)) for e in sel) / 1e3 / calls}

    busy_ms = busy / 1e3 / calls
    copies = [e for e in evs if "memcpy" in e.get("name", "").lower()]
    return {"events": len(evs) / calls, "busy_ms": busy_ms,
            "idle_ms": None if wall_s is None else 1e3 * wall_s / calls - busy_ms,
            "unattributed": events_ms([e for e in evs if "hlo_op" not in e.get("args", {})]),
            "memcpy": events_ms(copies),
            # by the event's name, which tells the direction (device to host, device to device)
            "memcpy_by_name": {n: events_ms([e for e in copies if e.get("name") == n])
                               for n in sorted({e.get("name", "") for e in copies})}}


def describe_device(dev: dict, per: str = "call") -> str:
    """One line of `device_activity`'s result, its numbers per ``per``."""
    idle = "" if dev["idle_ms"] is None else f", idle {dev['idle_ms']:.2f} ms"
    return (f"device streams per {per}: busy {dev['busy_ms']:.2f} ms (union){idle}, "
            f"{dev['events']:.0f} events; without an HLO op {dev['unattributed']['events']:.0f} "
            f"({dev['unattributed']['ms']:.2f} ms); memcpy {dev['memcpy']['events']:.0f} "
            f"({dev['memcpy']['ms']:.2f} ms)" + "".join(
                f"; {name} {row['events']:.0f}" for name, row in dev["memcpy_by_name"].items()))


def kernel_events(trace_events, module: str):
    """``(name, duration us)`` of the executed ops of HLO module ``module`` (`_op_events`)."""
    return [(e["args"]["hlo_op"], float(e.get("dur", 0.0))) for e in _op_events(trace_events)
            if e["args"].get("hlo_module") == module]


def _leaves(events):
    """The events that enclose no other event of their thread (a host ``while`` op's event
    spans its body's ops; counting both would count the body twice).

    Enclosing means containing the next event whole. Consecutive kernels of a GPU stream
    overlap by up to a few microseconds in the trace's timestamps (CUDA-graph kernels); an
    overlap that ends later is not a nesting, and both events count."""
    by_thread = defaultdict(list)
    for e in events:
        by_thread[(e["pid"], e["tid"])].append(e)
    out = []
    for evs in by_thread.values():
        evs.sort(key=lambda e: (e["ts"], -e.get("dur", 0.0)))
        for e, nxt in zip(evs, evs[1:] + [None]):
            end = e["ts"] + e.get("dur", 0.0)
            if nxt is None or nxt["ts"] >= end or nxt["ts"] + nxt.get("dur", 0.0) > end:
                out.append(e)
    return out


def tally(events) -> dict[str, list]:
    """``{op: [launches, kernel ms]}`` of ``(name, duration us)`` pairs (`kernel_events`)."""
    out = defaultdict(lambda: [0, 0.0])
    for name, dur in events:
        row = out[name]
        row[0] += 1
        row[1] += dur / 1e3
    return dict(out)


def scope_table(events, scopes: dict[str, str], calls: int, wall_s: float) -> dict:
    """Kernel time and launches per call by scope, and the wall time per call not covered
    (``events``: `kernel_events`; ``scopes``: `op_scopes`)."""
    return scope_table_of(tally(events), scopes, calls, wall_s)


def scope_table_of(ops: dict[str, list], scopes: dict[str, str], calls: int, wall_s: float) -> dict:
    """`scope_table` from one module's ``{op: [launches, kernel ms]}`` (`tally`, a module of
    `op_table`)."""
    ms, count, op_ms = defaultdict(float), defaultdict(int), defaultdict(float)
    for name, (n, total) in ops.items():
        scope = scopes.get(name, "other")
        ms[scope] += total / calls
        count[scope] += n
        op_ms[(scope, name)] += total / calls
    kernel_ms = sum(ms.values())
    wall_ms = 1e3 * wall_s / calls
    return {"calls": calls, "wall_ms": wall_ms, "kernel_ms": kernel_ms,
            "uncovered_ms": wall_ms - kernel_ms,
            "scopes": {k: {"kernel_ms": ms[k], "launches": count[k] / calls,
                           "top_ops": top_ops(op_ms, k)}
                       for k in sorted(ms, key=ms.get, reverse=True)}}


def repeat_table(events, calls: int) -> list[dict]:
    """Kernel time per call grouped by how often an op runs per call (``events``:
    `kernel_events`), costliest first: ``{"launches_per_call", "ops", "kernel_ms"}``. Without
    scope metadata this still places an op: in a step of ``n`` substeps, ops run ``n`` times
    are the substep loop's, ops run once the step's own logic, other counts inner loops
    (a solver's iterations, taken as the batch's worst env under vmap)."""
    rows = defaultdict(lambda: {"ops": 0, "kernel_ms": 0.0})
    for n, total in tally(events).values():
        row = rows[round(n / calls, 1)]
        row["ops"] += 1
        row["kernel_ms"] += total / calls
    return [{"launches_per_call": k, **v} for k, v in sorted(rows.items(), key=lambda kv: -kv[1]["kernel_ms"])]


def top_ops(op_ms, scope: str, n: int = 8) -> list:
    """The ``n`` costliest ``[op, ms per call]`` of ``scope``."""
    rows = sorted(((name, t) for (sc, name), t in op_ms.items() if sc == scope), key=lambda r: -r[1])
    return [[name, t] for name, t in rows[:n]]


def _options():
    import jax

    options = jax.profiler.ProfileOptions()
    options.python_tracer_level = 0
    return options


def trace(out_dir: str):
    """``jax.profiler.trace`` into ``out_dir`` with a Perfetto JSON and without the Python
    tracer (its events of tracing and compiling fill the JSON's 1M-event cap before the
    program's ops)."""
    import jax

    return jax.profiler.trace(out_dir, create_perfetto_trace=True, profiler_options=_options())


class TraceWindow:
    """Profile one stretch of a training run between two of its progress reports, as `trace`
    does a whole block: call ``at(step)`` from the run's progress callback. The profiler
    starts at the first report at or after ``start_step`` and stops at the next, so the
    window holds the chunk of epochs between them (and the evaluation before that report, a
    module of its own), not the run's compile, first evaluations or prefill epochs. A whole
    traced run of the installation env (16,384 env steps, four evaluations) filled the
    profiler's 2,097,152 activity events on an H200 and dropped the rest (mostly the later,
    gradient-step epochs); one chunk does not. ``window`` is ``(first, last)`` env step, or
    None while the profiler never ran; leaving the ``with`` block stops a running one."""

    def __init__(self, out_dir: str, start_step: int):
        self.out_dir, self.start_step = out_dir, start_step
        self.first = self.last = None

    @property
    def window(self):
        return None if self.last is None else (self.first, self.last)

    def at(self, step) -> None:
        import jax

        step = int(step)
        if self.first is None and step >= self.start_step:
            jax.profiler.start_trace(self.out_dir, create_perfetto_trace=True,
                                     profiler_options=_options())
            self.first = step
        elif self.first is not None and self.last is None and step > self.first:
            jax.profiler.stop_trace()
            self.last = step

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.first is not None and self.last is None:  # the run ended (or failed) inside it
            import jax

            jax.profiler.stop_trace()
            self.first = None  # no window: a partial chunk is not a chunk
        return False


def load_events(out_dir: str) -> tuple[list, str]:
    """``(trace events, path)`` of the newest ``perfetto_trace.json.gz`` under ``out_dir``
    (``jax.profiler.trace(out_dir, create_perfetto_trace=True)``)."""
    paths = sorted(glob.glob(os.path.join(out_dir, "**", "perfetto_trace.json.gz"), recursive=True),
                   key=os.path.getmtime)
    if not paths:
        raise RuntimeError(f"jax.profiler wrote no perfetto_trace.json.gz under {out_dir}")
    with gzip.open(paths[-1]) as f:
        trace = json.load(f)
    return (trace["traceEvents"] if isinstance(trace, dict) else trace), paths[-1]


def module_name(hlo_text: str) -> str:
    return re.search(r"HloModule\s+([^\s,]+)", hlo_text).group(1)


def split(out_dir: str, hlo_text: str, scopes, calls: int, wall_s: float) -> dict:
    """`scope_table` of the module of ``hlo_text`` in the trace under ``out_dir``."""
    trace_events, path = load_events(out_dir)
    module = module_name(hlo_text)
    events = kernel_events(trace_events, module)
    if not events:
        raise RuntimeError(f"the trace under {out_dir} has no executed ops of module {module}")
    return {"module": module, "trace": path,
            **scope_table(events, op_scopes(hlo_text, scopes), calls, wall_s),
            "repeats": repeat_table(events, calls),
            "device": device_activity(trace_events, calls, wall_s)}


def op_table(trace_events) -> dict[str, dict[str, list]]:
    """``{HLO module: {op: [launches, kernel ms]}}`` of a trace (`_op_events`): what the scope
    split reads (`scope_table_of`), small enough to keep where the trace itself is too large
    to move."""
    by_module = defaultdict(list)
    for e in _op_events(trace_events):
        by_module[e["args"].get("hlo_module", "?")].append((e["args"]["hlo_op"], float(e.get("dur", 0.0))))
    return {m: tally(events) for m, events in by_module.items()}


def saved_split(side_dir: str, scopes) -> dict[str, dict]:
    """`scope_table` (per traced run) of every module with a ``<module>.hlo.txt.gz`` next to
    the ``ops.json.gz`` in ``side_dir`` (as ``benchmarks/sac_vs_brax.py --trace`` writes
    them), without the trace."""
    with gzip.open(os.path.join(side_dir, "ops.json.gz"), "rt") as f:
        table = json.load(f)
    out = {}
    for module, ops in table.items():
        path = os.path.join(side_dir, f"{module}.hlo.txt.gz")
        if os.path.exists(path):
            with gzip.open(path, "rt") as f:
                out[module] = scope_table_of(ops, op_scopes(f.read(), scopes), 1, 0.0)
    return out


def modules(table: dict[str, dict[str, list]]) -> dict[str, dict]:
    """Kernel launches and kernel ms of every HLO module of an `op_table`, costliest first."""
    out = {m: {"launches": sum(n for n, _ in ops.values()), "kernel_ms": sum(t for _, t in ops.values())}
           for m, ops in table.items()}
    return dict(sorted(out.items(), key=lambda kv: -kv[1]["kernel_ms"]))


def command_buffers(table: dict[str, dict[str, list]], calls: float) -> dict[str, list]:
    """``{module: [[buffer, kernel launches, kernel ms], ...]}`` per ``calls`` (e.g. epochs),
    costliest first, of the command buffers (CUDA graphs) in an `op_table`. XLA:GPU builds them
    after the HLO that ``compiled.as_text()`` prints, so `op_scopes` cannot place them; their
    launches per call say what they hold (the H200 trace of the forty-first session: ours' 32
    gradient steps of an epoch were one buffer of 82 kernels a step)."""
    out = {}
    for module, ops in table.items():
        rows = [[op, n / calls, t / calls] for op, (n, t) in ops.items() if op.startswith("command_buffer")]
        if rows:
            out[module] = sorted(rows, key=lambda r: -r[2])
    return out
