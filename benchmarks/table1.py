"""Table I of the paper: the six cable trajectories learned by the score-based GA, timed.

Pasquali, Galassi, Palli, "A Fast Score-Based Method for Robotic Task-Free Point-to-Point Path
Learning", IEEE/ASME AIM 2023, Sec. III and Table I: trajectories SPC/TPC/EPC x T1/T2, n_T = 11
path points, n_p = 8 paths per stage, each path executed r times with randomised physics
(redundancy, Sec. II-C; the paper does not state r, the default here is 2). The paper's numbers
are `mjxassembly.ga.trajectories.PAPER_TABLE_I` (copied from Table I, cited there).

For each trajectory, ``--seeds`` independent GA runs evolve together: every stage of all of them
(seeds x n_p x r executions) is one call of the compiled stage (`mjxassembly.ga.GA.stage`,
compiled ahead of time so the compile time is reported apart). The six trajectories run one
after the other: they are different scenes (cable groups) or start states (tasks), so they do
not share one program. Stage budget: the paper's "paths performed" / n_p per trajectory (61,
42, 52, 26, 63, 39 stages), or ``--stages``; ``--saturation-stages K`` also stops a run after K
saturated stages. ``--time-budget`` (s, all trajectories together, split evenly over the ones
left) stops a trajectory early and says so in the table.

Paths performed count n_p per stage per run as Table I does (repeats not counted); executions
= paths performed x r. Wall time of a trajectory = the sum of its stages (execution, scoring,
selection, mutation and the host's per-stage bookkeeping), compile and scene setup apart.
Target (issue 6): one trajectory (~500 paths) in <= 10 s on one H100.

Outputs under ``--out``: ``table1.json`` (all numbers, per seed and per stage),
``table1.md`` (Table I beside the paper's, and the timing table) and ``table1.png`` (per
trajectory: Eq. 2 improvement curve of every seed as Fig. 7d, |F|_k of the taught path vs the
last winner of seed 0 as Fig. 7b, explored paths of seed 0 in 3-D as Fig. 8). The files are
rewritten after every trajectory, so a run cut off early still leaves the finished ones.

    python benchmarks/table1.py --quick --out /tmp/table1                # CPU smoke test
    python benchmarks/table1.py --engine c --seeds 1 --out DIR           # host CPU threads
    python benchmarks/table1.py --engine mjx --seeds 16 --out DIR        # GPU

``--engine c`` runs the process on JAX's CPU backend (``JAX_PLATFORMS=cpu``; ``--c-backend
default`` keeps the GPU), so the stage's IK and scoring do not bounce between a GPU and the host
at every control step; MuJoCo steps the batch on all host cores. Compile time = the first
(warm-up) stage call minus the median stage time; the warm-up's result is discarded.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import sys
import time

# `--engine c` runs the whole process on JAX's CPU backend (unless --c-backend default): the
# stage's IK and scoring then stay beside MuJoCo's C++ threads instead of bouncing between a
# GPU and the host at every control step. JAX_PLATFORMS must be set before JAX starts.
_pre = argparse.ArgumentParser(add_help=False)
_pre.add_argument("--engine")
_pre.add_argument("--c-backend", default="cpu")
_pre_args, _ = _pre.parse_known_args()
if _pre_args.engine == "c" and _pre_args.c_backend == "cpu":
    os.environ.setdefault("JAX_PLATFORMS", "cpu")

# On the CPU backend XLA's fusion emitters make MJX's kinematic-tree scans exponentially slow in
# the chain depth, and the multi-threaded Eigen Cholesky was seen to deadlock vmapped MJX on a
# 2-core host (tests/conftest.py sets the same flags). Both are CPU-backend flags only.
from mjxassembly.xla_flags import set_cpu_flags  # noqa: E402  (never imports JAX)

set_cpu_flags()

import jax  # noqa: E402  (after XLA_FLAGS)
import numpy as np  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from mjxassembly.ga.evolve import GA, GAConfig  # noqa: E402
from mjxassembly.ga.report import summary_rows  # noqa: E402
from mjxassembly.ga.score import DLO  # noqa: E402
from mjxassembly.envs import cable  # noqa: E402
from mjxassembly.ga.trajectories import PAPER_TABLE_I, TABLE_I_NAMES, trajectory_path  # noqa: E402

QUICK = {"trajectories": ["SPC_T1", "SPC_T2"], "stages": 2, "seeds": 2, "repeats": 1,
         "duration": 2.0}
"""--quick: two trajectories, 2 stages of 2 seeds, 2-s paths (a smoke test, not a result)."""


class _Recorder:
    """`GA.run`'s memory hook: keeps what the table and the figures need from every stage."""

    def __init__(self):
        self.winner = []  # [S] per stage
        self.improvement = []  # [S] per stage, Eq. (2)
        self.paths = []  # [S, n_p, n_T, 3] per stage
        self.reached = []  # [S, n_p] per stage
        self.nonfinite = 0
        self.unreached = 0

    def save(self, state, record):
        self.winner.append(np.asarray(state.winner_score, float))
        self.improvement.append(np.asarray(state.improvement, float))
        self.paths.append(np.asarray(record.paths, np.float32))
        self.reached.append(np.asarray(record.reached))
        active = np.asarray(record.active)
        self.nonfinite += int(np.sum(np.asarray(record.nonfinite)[active]))
        self.unreached += int(np.sum(~np.asarray(record.reached)[active]))


def _finite(x):
    x = float(x)
    return x if np.isfinite(x) else None


def run_trajectory(name, args, engine, budget_s):
    """Evolve `args.seeds` runs of one trajectory; returns its result dict (JSON-ready)."""
    t0 = time.perf_counter()
    cable_kwargs = {"duration": args.duration} if args.duration is not None else {}
    group, task = name.split("_")
    executor = cable.CableExecutor(cable.CableConfig(group=group, task=task, **cable_kwargs),
                                   engine=engine, nthread=args.nthread)
    description = {"engine": executor.model.engine}
    taught = trajectory_path(name)
    config = GAConfig(n_paths=args.n_paths, repeats=args.repeats,
                      saturation_stages=args.saturation_stages)
    ga = GA(executor, config, DLO)
    keys = jax.vmap(jax.random.PRNGKey)(jax.numpy.arange(args.seed, args.seed + args.seeds))
    state = ga.init(keys, [taught] * args.seeds)
    jax.block_until_ready(state)
    setup_s = time.perf_counter() - t0

    # Warm-up: one stage on a throwaway copy compiles the stage (GA.stage jits inside); the run
    # itself starts again from `state`. compile = this call - the run's median stage time.
    t0 = time.perf_counter()
    jax.block_until_ready(ga.stage(state))
    first_s = time.perf_counter() - t0

    stages = args.stages if args.stages is not None else max(1, PAPER_TABLE_I[name][0] // args.n_paths)
    rec = _Recorder()
    stage_s = []
    stop = "budget"
    while len(stage_s) < stages:
        if not np.any(np.asarray(state.active)):
            stop = "saturated"
            break
        if sum(stage_s) >= budget_s:
            stop = "time budget"
            break
        t = time.perf_counter()
        state = ga.run(state, max_stages=len(stage_s) + 1, memory=rec)
        stage_s.append(time.perf_counter() - t)
    state = jax.device_get(state)
    wall = float(sum(stage_s))
    compile_s = max(first_s - float(np.median(stage_s)), 0.0) if stage_s else first_s
    names = [f"{name}_seed{args.seed + s}" for s in range(args.seeds)]
    per_seed = summary_rows(state, names, args.repeats)
    for row in per_seed:
        for k, v in list(row.items()):
            if isinstance(v, float):
                row[k] = _finite(v)
    executions = int(np.sum(np.asarray(state.paths_performed))) * args.repeats
    cfg = executor.config
    return {
        "trajectory": name,
        "engine": description["engine"],
        "nthread": args.nthread,
        "seeds": args.seeds,
        "repeats": args.repeats,
        "n_paths": args.n_paths,
        "n_k": executor.n_k,
        "control_dt": cfg.control_dt,
        "duration_s": cfg.duration,
        "stages_run": len(stage_s),
        "stage_budget": stages,
        "stop": stop,
        "setup_s": setup_s,
        "compile_s": compile_s,
        "wall_s": wall,
        "stage_s_mean": wall / max(len(stage_s), 1),
        "stage_s": stage_s,
        "executions": executions,
        "executions_per_s": executions / wall if wall > 0 else None,
        "physics_steps_per_s": executions * executor.n_k * cfg.substeps / wall if wall > 0 else None,
        "unreached_paths": rec.unreached,
        "nonfinite_executions": rec.nonfinite,
        "per_seed": per_seed,
        "winner_per_stage": np.stack(rec.winner).T.tolist() if rec.winner else [],
        "improvement_per_stage": np.stack(rec.improvement).T.tolist() if rec.improvement else [],
        # seed 0 only, for the figures (not in the JSON)
        "_initial_force": np.asarray(state.initial_force[0]),
        "_winner_force": np.asarray(state.winner_force[0]),
        "_paths": np.stack([p[0] for p in rec.paths]) if rec.paths else None,
        "_reached": np.stack([r[0] for r in rec.reached]) if rec.reached else None,
        "_final": np.asarray(state.population[0, 0]),
    }


def _mean(rows, key):
    vals = [r[key] for r in rows if r[key] is not None]
    return float(np.mean(vals)) if vals else float("nan")


def markdown(results, header, failures=()) -> str:
    """Table I beside the paper's rows, then the timing table."""
    lines = [header, "",
             "| Path | Paths performed | \\|F\\|max [N] | mu [N] | sigma^2 [N^2] | I_abs | paper: paths | "
             "\\|F\\|max | mu | sigma^2 | I_abs |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in results:
        rows = r["per_seed"]
        paper = PAPER_TABLE_I[r["trajectory"]]
        (fi, mi, vi), (fl, ml, vl) = paper[1], paper[2]
        i_abs = [x["I_abs"] for x in rows if x["I_abs"] is not None]
        if i_abs and len(i_abs) > 1:
            i_txt = f"{np.mean(i_abs):+.2f} % ({min(i_abs):+.1f} .. {max(i_abs):+.1f})"
        elif i_abs:
            i_txt = f"{i_abs[0]:+.2f} %"
        else:
            i_txt = "n/a (taught path unreached)"
        n = r["trajectory"].replace("_", " ")
        performed = rows[0]["paths_performed"] if rows else 0
        lines.append(f"| {n} I | {performed} | {_mean(rows, 'I_Fmax'):.2f} | {_mean(rows, 'I_mu'):.2f} | "
                     f"{_mean(rows, 'I_var'):.2f} | {i_txt} | {paper[0]} | {fi:.2f} | {mi:.2f} | {vi:.2f} | "
                     f"{paper[3]:+.2f} % |")
        lines.append(f"| {n} L | | {_mean(rows, 'L_Fmax'):.2f} | {_mean(rows, 'L_mu'):.2f} | "
                     f"{_mean(rows, 'L_var'):.2f} | | | {fl:.2f} | {ml:.2f} | {vl:.2f} | |")
    lines += ["", "I: the taught path at stage 1; L: the winner of the last stage (means over seeds and "
              "over the r repeats); I_abs = 100 (|1/R_L| - |1/R_I|) / |1/R_I|, mean over seeds "
              "(min .. max). Paths performed = n_p x stages per run, repeats not counted.", "",
              "| trajectory | engine | seeds x r | stages (budget) | stop | executions | compile s | "
              "wall s | s/stage | executions/s | physics steps/s | unreached paths | non-finite |",
              "| --- | --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in results:
        lines.append(
            f"| {r['trajectory']} | {r['engine']} | {r['seeds']} x {r['repeats']} | {r['stages_run']} "
            f"({r['stage_budget']}) | {r['stop']} | {r['executions']} | {r['compile_s']:.1f} | "
            f"{r['wall_s']:.1f} | {r['stage_s_mean']:.2f} | {r['executions_per_s'] or 0:.1f} | "
            f"{r['physics_steps_per_s'] or 0:,.0f} | {r['unreached_paths']} | {r['nonfinite_executions']} |")
    lines += [f"- {f['trajectory']} failed: {f['error']}" for f in failures]
    return "\n".join(lines) + "\n"


def plot(results, out_file):
    """One figure: a column per trajectory; rows Eq. 2 curve, |F|_k first vs best, 3-D paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(results)
    fig = plt.figure(figsize=(4.2 * n, 10.5))
    for c, r in enumerate(results):
        ax = fig.add_subplot(3, n, c + 1)
        curves = np.asarray(r["improvement_per_stage"], float)
        for s, curve in enumerate(curves):
            ax.plot(np.arange(1, len(curve) + 1), curve, lw=1.0, alpha=0.8, label=f"seed {s}" if s < 4 else None)
        ax.set_title(f"{r['trajectory']}: I (Eq. 2)", fontsize=9)
        ax.set_xlabel("stage")
        ax.set_ylabel("I [%]")
        ax.grid(alpha=0.3)
        if c == 0 and len(curves):
            ax.legend(fontsize=7)
        ax = fig.add_subplot(3, n, n + c + 1)
        t = np.arange(1, len(r["_initial_force"]) + 1) * r["control_dt"]
        ax.plot(t, r["_initial_force"], color="tab:red", lw=0.9, label="initial (taught)")
        ax.plot(t, r["_winner_force"], color="tab:green", lw=0.9, label="last winner")
        ax.set_title(f"{r['trajectory']}: |F| seed 0", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("|F| [N]")
        ax.grid(alpha=0.3)
        if c == 0:
            ax.legend(fontsize=7)
        ax = fig.add_subplot(3, n, 2 * n + c + 1, projection="3d")
        if r["_paths"] is not None:
            tested = r["_paths"][r["_reached"]]
            for p in tested[-400:]:
                ax.plot(p[:, 0], p[:, 1], p[:, 2], color="0.6", lw=0.4, alpha=0.5)
            p0 = r["_paths"][0, 0]
            ax.plot(p0[:, 0], p0[:, 1], p0[:, 2], "o-", color="tab:red", ms=2, label="initial")
        f = r["_final"]
        ax.plot(f[:, 0], f[:, 1], f[:, 2], "o-", color="tab:green", ms=2, label="last")
        ax.set_title(f"{r['trajectory']}: explored paths, seed 0", fontsize=9)
        ax.set_xlabel("x [m]", fontsize=7)
        ax.set_ylabel("y [m]", fontsize=7)
        ax.set_zlabel("z [m]", fontsize=7)
        ax.tick_params(labelsize=6)
    fig.tight_layout()
    fig.savefig(out_file, dpi=90)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--engine", choices=("mjx", "c"), default=None, help="default: mjx on a GPU, c on CPU")
    p.add_argument("--trajectories", nargs="+", default=list(TABLE_I_NAMES), choices=list(TABLE_I_NAMES))
    p.add_argument("--stages", type=int, default=None,
                   help="stage budget per trajectory (default: Table I paths performed / n_p)")
    p.add_argument("--seeds", type=int, default=4, help="independent GA runs per trajectory, one program")
    p.add_argument("--seed", type=int, default=0, help="first seed")
    p.add_argument("--repeats", type=int, default=2, help="r, executions per path per stage (redundancy)")
    p.add_argument("--n-paths", type=int, default=8, help="n_p (Table I: 8)")
    p.add_argument("--saturation-stages", type=int, default=0, help="K; 0: stop on the stage budget only")
    p.add_argument("--duration", type=float, default=None, help="path duration, s (default CableConfig's)")
    p.add_argument("--time-budget", type=float, default=None,
                   help="s of stage wall time for all trajectories (split over those left)")
    p.add_argument("--nthread", type=int, default=None,
                   help="c engine threads (default: all CPUs; fewer leaves cores to a concurrent job)")
    p.add_argument("--c-backend", choices=("cpu", "default"), default="cpu",
                   help="with --engine c: run JAX on the CPU backend (default) or the default one")
    p.add_argument("--quick", action="store_true", help=f"CPU smoke test: {QUICK}")
    p.add_argument("--out", type=pathlib.Path, required=True, help="output directory")
    args = p.parse_args(argv)
    if args.quick:
        for k, v in QUICK.items():
            setattr(args, k, v)
    if args.seeds < 1 or (args.stages is not None and args.stages < 1):
        p.error("--seeds and --stages must be >= 1")
    engine = args.engine or ("mjx" if jax.default_backend() == "gpu" else "c")
    args.out.mkdir(parents=True, exist_ok=True)

    device = jax.devices()[0]
    header = (f"Table I reproduction: `python {' '.join(sys.argv)}` | engine {engine} on "
              f"{device.device_kind} ({jax.default_backend()} backend{', MuJoCo C threads' if engine == 'c' else ''}, "
              f"{os.cpu_count()} CPUs) | jax {jax.__version__} | {platform.node()} | "
              f"{datetime.datetime.now():%Y-%m-%d %H:%M}")
    print(header)
    print(f"{'trajectory':<8} {'stages':>7} {'stop':<12} {'compile s':>9} {'wall s':>7} {'s/stage':>8} "
          f"{'exec/s':>8} {'I_abs % (mean)':>15} {'paper I_abs':>11}")
    results, failures = [], []
    start = time.perf_counter()
    for i, name in enumerate(args.trajectories):
        if args.time_budget is None:
            budget = float("inf")
        else:
            used = sum(r["wall_s"] for r in results)
            budget = max(args.time_budget - used, 0.0) / (len(args.trajectories) - i)
        try:
            r = run_trajectory(name, args, engine, budget)
        except Exception as e:  # unattended runs: record the failure, go on with the next one
            failures.append({"trajectory": name, "error": f"{type(e).__name__}: {e}"[:2000]})
            print(f"{name:<8} failed: {failures[-1]['error']}", flush=True)
        else:
            results.append(r)
            i_abs = [x["I_abs"] for x in r["per_seed"] if x["I_abs"] is not None]
            print(f"{name:<8} {r['stages_run']:>7} {r['stop']:<12} {r['compile_s']:>9.1f} {r['wall_s']:>7.1f} "
                  f"{r['stage_s_mean']:>8.2f} {r['executions_per_s'] or 0:>8.1f} "
                  f"{np.mean(i_abs) if i_abs else float('nan'):>15.2f} {PAPER_TABLE_I[name][3]:>11.2f}",
                  flush=True)
        public = [{k: v for k, v in x.items() if not k.startswith("_")} for x in results]
        (args.out / "table1.json").write_text(json.dumps(
            {"header": header, "args": {k: str(v) for k, v in vars(args).items()},
             "device": device.device_kind, "backend": jax.default_backend(),
             "paper_table_i": PAPER_TABLE_I, "trajectories": public, "failures": failures}, indent=1) + "\n")
        (args.out / "table1.md").write_text(markdown(results, header, failures))
        if results:
            plot(results, args.out / "table1.png")
    print(markdown(results, header, failures).split("\n\n", 1)[1])
    print(f"total {time.perf_counter() - start:.0f} s; wrote {args.out}/table1.{{json,md,png}}")
    return results


if __name__ == "__main__":
    main()
