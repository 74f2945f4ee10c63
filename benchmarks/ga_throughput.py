"""Throughput of the score-based GA: paths evaluated per second and the GA's own overhead.

For each engine of ``--engines`` (the cable scene on ``mjx`` and/or ``c``; or the analytic toy
executor), in one run:

* one path at a time, the paper's workflow (a real robot executes one path after the other):
  the compiled executor called with a batch of 1, sequentially (``--single-paths`` calls);
* a whole stage batched: ``runs x n_p x repeats`` executions in one executor call inside the
  full compiled GA stage (scoring, selection, mutation), for each ``--runs``; paths/s =
  executions / stage wall time; the compile time of the stage is reported apart;
* GA bookkeeping: the same GA stage with an executor that returns precomputed forces at no
  cost (physics randomisation still drawn), as a fraction of the real stage's time (target
  < 5 %), and the Orbax memory's save time per stage (host side, not in the fraction);
* the time one Table I trajectory would take at that stage time: the paper's stage count for
  ``--trajectory`` (paths performed / n_p, e.g. 488 / 8 = 61 for SPC T1) x stage s (target
  <= 10 s on one H100);
* with ``--executor-timing``, the executor alone at the stage's batch (one more compile).

The ``c`` engine's MuJoCo runs on the host's C++ threads (all cores); its stage is placed on the
CPU device (``jax.default_device``) unless the GA places it on a device mesh itself (the JSON
records ``stage_device``); ``mjx`` runs on the default device (the GPU). The stage compile time
is its first call minus the median stage time. Outputs under ``--out``:
``ga_throughput.json`` and ``ga_throughput.md``, rewritten after every row.

    python benchmarks/ga_throughput.py --executor toy --runs 1 64 --out /tmp/ga
    python benchmarks/ga_throughput.py --executor cable --engines c --runs 1 --single-paths 2 --out /tmp/ga
    python benchmarks/ga_throughput.py --executor cable --engines mjx c --runs 1 16 --out DIR   # GPU host
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import sys
import tempfile
import time

# CPU-backend flags (see tests/conftest.py): no fusion emitters (MJX's tree scans), no
# multi-threaded Eigen (a vmapped-Cholesky deadlock seen on 2 cores). Set before JAX starts.
from mjxassembly.xla_flags import set_cpu_flags  # noqa: E402  (never imports JAX)

set_cpu_flags()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from mjxassembly.ga.evolve import GA, GAConfig  # noqa: E402
from mjxassembly.ga.memory import Memory  # noqa: E402
from mjxassembly.ga.trajectories import PAPER_TABLE_I, make_executor, trajectory_path  # noqa: E402

BOOKKEEPING_TARGET = 0.05
"""Issue 6: GA bookkeeping (selection, mutation, scoring) under 5 % of a stage's time."""
TRAJECTORY_TARGET_S = 10.0
"""Issue 6: one Table I trajectory (~500 paths with redundancy) in <= 10 s on one H100."""


class _Replay:
    """Executor returning fixed forces (from one real execution): isolates the GA's own cost."""

    def __init__(self, executor, forces):
        self.n_k = executor.n_k
        self._executor = executor
        self._forces = jnp.asarray(forces)

    def sample_params(self, key, batch):
        return self._executor.sample_params(key, batch)

    def execute(self, waypoints, key, physics_params=None):
        b = waypoints.shape[0]
        # Depend on the waypoints so XLA cannot hoist the stage's bookkeeping away.
        wobble = 1.0 + 1e-3 * jnp.sum(waypoints, axis=(1, 2))[:, None, None]
        return jnp.broadcast_to(self._forces, (b,) + self._forces.shape) * wobble, jnp.ones(b, bool)


def _time(fn, repeats, warmup):
    """Median wall time of fn() (which must block) over `repeats` calls, after `warmup` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _compile(fn, *args):
    t0 = time.perf_counter()
    out = jax.jit(fn).lower(*args).compile()
    return out, time.perf_counter() - t0


def bench_engine(name, engine, args, deadline, on_row=lambda single, rows: None):
    """All rows of one engine: (description dict, single-path dict, list of batched rows).

    `on_row(single, rows)` is called after the single-path row and after every batched row."""
    kwargs = {"duration": args.duration} if args.duration is not None and name != "toy" else {}
    executor, description = make_executor(name, engine, **kwargs)
    taught = trajectory_path(name)
    points = jnp.asarray(taught.points, jnp.float32)
    config = GAConfig(n_paths=args.n_paths, repeats=args.repeats)
    key = jax.random.PRNGKey(0)
    label = description.get("engine", "toy")

    params1 = executor.sample_params(key, 1)
    single, single_compile = _compile(executor.execute, points[None], key, params1)
    forces0, _ = single(points[None], key, params1)

    def run_single():
        for i in range(args.single_paths):
            k = jax.random.fold_in(key, i)
            jax.block_until_ready(single(points[None], k, executor.sample_params(k, 1)))

    t_single = _time(run_single, 1, args.warmup)
    single_row = {"engine": label, "paths": args.single_paths, "paths_per_s": args.single_paths / t_single,
                  "s_per_path": t_single / args.single_paths, "compile_s": single_compile,
                  "n_k": executor.n_k}
    print(f"[{label}] one path at a time: {single_row['paths_per_s']:.2f} paths/s "
          f"({single_row['s_per_path']:.3f} s a path; compile {single_compile:.1f} s)", flush=True)

    rows = []
    on_row(single_row, rows)
    for runs in args.runs:
        if time.perf_counter() > deadline:
            print(f"[{label}] time budget spent: runs={runs} skipped", flush=True)
            rows.append({"engine": label, "runs": runs, "skipped": "time budget"})
            on_row(single_row, rows)
            continue
        batch = runs * args.n_paths * args.repeats
        ga = GA(executor, config)
        state = ga.init(key, [taught] * runs)
        # GA.stage is jitted inside (and may place the state on a device mesh): time its first
        # call, compile + one stage, and report compile = first call - the median stage.
        t0 = time.perf_counter()
        new_state, record = jax.block_until_ready(ga.stage(state))
        t_first = time.perf_counter() - t0
        t_stage = _time(lambda: jax.block_until_ready(ga.stage(state)), args.timing_repeats,
                        max(args.warmup - 1, 0))
        stage_compile = max(t_first - t_stage, 0.0)
        replay = GA(_Replay(executor, forces0[0]), config)
        rstate = replay.init(key, [taught] * runs)
        t_book = _time(lambda: jax.block_until_ready(replay.stage(rstate)), max(args.timing_repeats, 5), 1)
        with tempfile.TemporaryDirectory() as tmp:
            mem = Memory.create(pathlib.Path(tmp) / "m", config=config, paths=[taught] * runs,
                                n_k=executor.n_k, score="dlo", executor=description)
            mem.save(new_state, record)
            t_save = _time(lambda: mem.save(new_state, record), 3, 0)
            mem.close()
        row = {
            "engine": label,
            "runs": runs,
            "batch": batch,
            "stage_device": str(sorted(jax.tree.leaves(new_state)[0].devices(), key=str)),
            "stage_compile_s": stage_compile,
            "stage_s": t_stage,
            "stage_paths_per_s": batch / t_stage,
            "bookkeeping_s": t_book,
            "bookkeeping_fraction": t_book / t_stage,
            "memory_save_s": t_save,
            "speedup_vs_single": (batch / t_stage) / single_row["paths_per_s"],
        }
        if name in PAPER_TABLE_I:
            row["paper_stages"] = PAPER_TABLE_I[name][0] // args.n_paths
            row["trajectory_s_estimate"] = row["paper_stages"] * t_stage
        if args.executor_timing:
            flat = jnp.broadcast_to(points, (batch,) + points.shape)
            params = executor.sample_params(key, batch)
            ex, _ = _compile(executor.execute, flat, key, params)
            t_exec = _time(lambda: jax.block_until_ready(ex(flat, key, params)), args.timing_repeats, args.warmup)
            row["executor_paths_per_s"] = batch / t_exec
        rows.append(row)
        on_row(single_row, rows)
        print(f"[{label}] runs {runs}: stage {t_stage:.3f} s ({batch / t_stage:.1f} paths/s), bookkeeping "
              f"{100 * t_book / t_stage:.2f} %, compile {stage_compile:.1f} s", flush=True)
    return description, single_row, rows


def markdown(results) -> str:
    lines = [f"{results['device']} ({results['backend']}, {results['cpus']} CPUs) | {results['date']} | "
             f"`{results['command']}` | n_k={results['n_k']} n_p={results['n_paths']} r={results['repeats']}", "",
             "| engine | mode | runs | batch (executions) | paths/s | s a stage | x one-at-a-time | bookkeeping "
             "| memory save ms | est. Table I trajectory s | compile s |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for e in results["engines"]:
        if "error" in e:
            lines.append(f"| {e['executor']['engine'] or e['executor']['name']} | failed: {e['error'][:200]} "
                         "| | | | | | | | | |")
        if "single" not in e:
            continue
        s = e["single"]
        lines.append(f"| {s['engine']} | one at a time | - | 1 | {s['paths_per_s']:.2f} | - | 1.0 | - | - | - | "
                     f"{s['compile_s']:.1f} |")
        for r in e["batched"]:
            if "skipped" in r:
                lines.append(f"| {r['engine']} | stage | {r['runs']} | | skipped ({r['skipped']}) | | | | | | |")
                continue
            est = f"{r['trajectory_s_estimate']:.1f} ({r['paper_stages']} stages)" if "trajectory_s_estimate" in r else "-"
            lines.append(f"| {r['engine']} | stage | {r['runs']} | {r['batch']} | {r['stage_paths_per_s']:.1f} | "
                         f"{r['stage_s']:.3f} | {r['speedup_vs_single']:.1f} | {100 * r['bookkeeping_fraction']:.2f} % | "
                         f"{1e3 * r['memory_save_s']:.1f} | {est} | {r['stage_compile_s']:.1f} |")
    lines += ["", f"Targets (issue 6): bookkeeping < {100 * BOOKKEEPING_TARGET:.0f} % of a stage; one Table I "
              f"trajectory <= {TRAJECTORY_TARGET_S:.0f} s on one H100 (estimate = paper's stages x s a stage)."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--executor", choices=("toy", "cable"), default="toy")
    parser.add_argument("--trajectory", default="SPC_T1", help="Table I name for --executor cable")
    parser.add_argument("--engines", nargs="+", choices=("mjx", "c"), default=None,
                        help="cable engines to compare (default: mjx and c on a GPU, c on CPU)")
    parser.add_argument("--duration", type=float, default=None,
                        help="cable path duration, s (default CableConfig's; shorter: smoke tests only)")
    parser.add_argument("--n-paths", type=int, default=8, help="n_p")
    parser.add_argument("--repeats", type=int, default=2, help="r, executions per path per stage")
    parser.add_argument("--runs", type=int, nargs="+", default=[1, 16],
                        help="numbers of GA runs evolved together (stage batch = runs*n_p*repeats)")
    parser.add_argument("--single-paths", type=int, default=4,
                        help="paths executed one at a time for the sequential rate")
    parser.add_argument("--timing-repeats", type=int, default=2, help="timed stage calls (median)")
    parser.add_argument("--warmup", type=int, default=1, help="untimed calls before timing (after compile)")
    parser.add_argument("--executor-timing", action="store_true",
                        help="also time the executor alone at each stage batch (one more compile each)")
    parser.add_argument("--time-budget", type=float, default=None,
                        help="s; no new batched row starts after this (per engine, split evenly)")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="output directory")
    args = parser.parse_args(argv)
    if min(args.runs) < 1 or args.single_paths < 1 or args.timing_repeats < 1 or args.warmup < 0:
        parser.error("--runs, --single-paths, --timing-repeats must be >= 1, --warmup >= 0")

    if args.executor == "toy":
        plan = [("toy", None)]
    else:
        engines = args.engines or (["mjx", "c"] if jax.default_backend() == "gpu" else ["c"])
        plan = [(args.trajectory, e) for e in engines]
    results = {
        "device": jax.devices()[0].device_kind,
        "backend": jax.default_backend(),
        "cpus": os.cpu_count(),
        "host": platform.node(),
        "jax": jax.__version__,
        "date": time.strftime("%Y-%m-%d %H:%M"),
        "command": "python " + " ".join(sys.argv),
        "n_paths": args.n_paths,
        "repeats": args.repeats,
        "engines": [],
    }
    start = time.perf_counter()
    for i, (name, engine) in enumerate(plan):
        if args.time_budget is None:
            deadline = float("inf")
        else:
            deadline = start + args.time_budget * (i + 1) / len(plan)
        device = jax.devices("cpu")[0] if engine == "c" else jax.devices()[0]
        entry = {"executor": {"name": name, "engine": engine}, "device": device.device_kind}
        results["engines"].append(entry)

        def write(single, rows):
            entry.update(single=single, batched=rows)
            results["n_k"] = single["n_k"]
            if args.out is not None:
                args.out.mkdir(parents=True, exist_ok=True)
                (args.out / "ga_throughput.json").write_text(json.dumps(results, indent=2) + "\n")
                (args.out / "ga_throughput.md").write_text(markdown(results))

        try:
            with jax.default_device(device):
                description, single, rows = bench_engine(name, engine, args, deadline, write)
        except Exception as e:  # unattended runs: record the failure, go on with the next engine
            entry["error"] = f"{type(e).__name__}: {e}"[:2000]
            print(f"[{engine or name}] failed: {entry['error']}", flush=True)
            if "single" in entry:
                write(entry["single"], entry["batched"])
            continue
        entry["executor"] = description
        write(single, rows)
    print(markdown(results))
    return results


if __name__ == "__main__":
    main()
