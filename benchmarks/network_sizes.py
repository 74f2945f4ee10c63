"""Network sizes of thesis Table 4-1 on the fixed setting of Sec. 4.1 (issue 5 exp. 4).

Each size trains actor and critics of that width (installation SAC defaults otherwise: reward
R3, 100-step terminal limit, temperature 0.1) on the fixed setting of Sec. 4.1 -- every
episode from the ramp with UR5e-1's tool at [0.06, 0.03, 0] m, no rotation (the
`reward_versions.py` setting) -- and records the episodes and the minutes of training (compile
excluded) until the success rate over the last 100 episodes first reaches 30 %, per seed, then
mean +- std over the seeds that reached it. Seeds of one size run one after another in one
process and share one compiled program; each size compiles its own (about 95 s on an H100).
The runs make no deterministic evaluations (`SACConfig.num_eval_envs` 0): what is measured is
the training success, and the evaluation program was the largest of the three a run compiles
(137 of 318 s on the VM for the installation env, with the initial state and the chunk). Rows
before 2026-12-24 compiled and ran 10 evaluations, which do not change the training.

    python benchmarks/network_sizes.py --sizes 400x300 --seeds 0 1 2 --steps 500000 --time-budget 540 --out runs/netsizes
    python benchmarks/network_sizes.py --stop-at-30 --steps 40000 --time-budget 5400 --out DIR  # CPU
    python benchmarks/network_sizes.py --plot-only --out runs/netsizes
    python benchmarks/network_sizes.py --quick --out /tmp/netsizes   # CPU smoke test

``--parallel N`` runs up to N (size, seed) runs at once, each in a process of its own on the
one device (the issue's "seeds run in parallel"): a training of 64 envs keeps one host thread
busy, so on a GPU host with many cores several of them can share the GPU (how much faster N
runs finish that way there is not measured yet; RESULTS.md has the CPU's). Each child is
this script with one size and one seed, writing to ``<out>/parallel/<size>_s<seed>/`` (its log
in ``log.txt``); the parent merges what each wrote into ``<out>`` as it ends. The children get
``XLA_PYTHON_CLIENT_PREALLOCATE=false`` (unless set), so N of them fit one GPU's memory. Every
child compiles its own program, and their minutes to 30 % are measured while sharing the device
(each result records ``parallel``). With ``--per-size`` a child runs one size with all its seeds
in turn and compiles once (on a GPU the compile, not the training, is most of a run's wall; six
compiles at once took 335-339 s on an H200). On a 2-core CPU, run them one after another (the
default).

    python benchmarks/network_sizes.py --parallel 3 --seeds 0 1 2 --sizes 400x300 --steps 300000 --time-budget 540 --out runs/netsizes
    python benchmarks/network_sizes.py --parallel 6 --per-size --stop-at-30 --scripted-explore 0.5 --steps 100000 --time-budget 950 --out runs/netsizes  # GPU rows

``--time-budget`` (s from the script's start, compile included): a run stops cleanly at the
last chunk that fits; later runs are skipped and reported as not run. Results merge into
``<out>/results.json`` across calls (one entry per size and seed). Writes
``<out>/<size>_s<seed>.csv`` (one row per chunk, with ``wall_seconds``), ``<out>/results.json``
and ``<out>/network_sizes.png`` (success-rate curves; episodes to 30 % against the thesis).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from pathlib import Path

import sac_run

SIZES = ("64x64", "256x256", "400x300", "512x512", "64x64x64", "256x256x256")
"""Thesis Table 4-1's model sizes (hidden layer widths of actor and critics)."""

THRESHOLD = 0.3
"""Table 4-1 measures the episodes and minutes to a 30 % success rate."""

THESIS_TABLE_4_1 = {
    "64x64": (36394, 2912, 183.12, 10.12),
    "256x256": (10982, 1117, 12.17, 1.61),
    "400x300": (2429, 205, 2.38, 0.19),
    "512x512": (2121, 181, 2.88, 0.29),
    "64x64x64": (1512, 185, 3.09, 0.35),
    "256x256x256": (1269, 149, 2.25, 0.15),
}
"""Thesis Table 4-1: (episodes to 30 % mean, std, minutes to 30 % mean, std)."""


def parse_size(text: str) -> tuple[int, ...]:
    """'400x300' -> (400, 300)."""
    try:
        widths = tuple(int(w) for w in text.lower().split("x"))
    except ValueError:
        widths = ()
    if not widths or any(w <= 0 for w in widths):
        raise ValueError(f"network size must look like 400x300 (positive widths), got {text!r}")
    return widths


def reach(rows, threshold: float = THRESHOLD, window: int = 100, policy_from: int | None = None) -> dict:
    """Episodes and training minutes at the first chunk whose last-``window``-episode success
    rate reaches ``threshold`` over a full window (chunk granularity), or None for both.

    ``policy_from``: an env step (the learning start of a run with scripted exploration): only
    rows at least ``window`` episodes past the first row at or after it count, so the window
    holds the policy's own episodes and none of the scripted ones. (The episode count
    reported still counts every episode, as the thesis's.)"""
    if policy_from is not None:
        start = next((r for r in rows if r["step"] >= policy_from), None)
        if start is None:
            return {"episodes_to_30": None, "minutes_to_30": None}
        rows = [r for r in rows if r["training/episodes"] >= start["training/episodes"] + window]
    row = sac_run.first_reaching(rows, "training/success_rate", threshold,
                                 "training/window_episodes", window)
    if row is None:
        return {"episodes_to_30": None, "minutes_to_30": None}
    return {"episodes_to_30": row["training/episodes"], "minutes_to_30": row["wall_seconds"] / 60}


def summarise(results: dict) -> dict:
    """Per size: seeds run, seeds that reached 30 %, seeds that did not within their
    ``--steps`` (``not_reached``), seeds cut by the time budget before reaching it (``cut``:
    censored, not a failure to learn), and mean / std (sample, n-1; 0 for one seed) of
    episodes and minutes over the seeds that reached it."""
    table = {}
    for size, per_seed in results.items():
        hit = [r for r in per_seed.values() if r["episodes_to_30"] is not None]
        cut = sum(1 for r in per_seed.values()
                  if r["episodes_to_30"] is None and r.get("stopped_by_time_budget"))
        entry = {"seeds": len(per_seed), "reached": len(hit),
                 "not_reached": len(per_seed) - len(hit) - cut, "cut": cut}
        for k in ("episodes_to_30", "minutes_to_30"):
            vals = [r[k] for r in hit]
            entry[k] = (statistics.fmean(vals), statistics.stdev(vals) if len(vals) > 1 else 0.0) if vals else None
        table[size] = entry
    return table


def reach_text(run: dict) -> str:
    """A run's 30 % crossing for the progress lines: episodes / minutes, or 'not reached'."""
    if run["episodes_to_30"] is None:
        return "not reached"
    return f"{run['episodes_to_30']:.0f} episodes / {run['minutes_to_30']:.2f} min"


def save_results(path: Path, results: dict) -> None:
    """``results.json``: the runs per size and seed, and their `summarise` table."""
    path.write_text(json.dumps({"runs": results, "table": summarise(results)}, indent=2))


def run_size(size: str, seeds, args, deadline) -> dict:
    import jax

    from mjxassembly.envs import installation_task as task
    from mjxassembly.runs import installation_env

    gpu = jax.default_backend() == "gpu"
    env = installation_env({**vars(args), "reward": "r3"})
    hook = sac_run.fixed_hook(task.make_curriculum((1.0, 0.0, 0.0), ramp=sac_run.FIXED_TOOL))
    out = Path(args.out)
    results = {}
    compile_s = None
    for seed in seeds:
        if deadline is not None and time.perf_counter() >= deadline:
            print(f"{size} seed {seed}: not run (time budget)")
            continue
        config = sac_run.installation_sac_config(
            args.steps, args.num_envs, gpu, hidden=parse_size(size), seed=seed,
            grad_updates=args.grad_updates, buffer_size=args.buffer_size, network=args.network,
            scripted_fraction=args.scripted_explore, evaluations=0)
        key = jax.random.PRNGKey(seed)
        if compile_s is None:
            compile_s = sac_run.precompile(env, config, hook, key)
        policy_from = config.learning_starts if config.scripted_fraction > 0 else None
        stop = ((lambda rows: reach(rows, policy_from=policy_from)["episodes_to_30"] is not None)
                if args.stop_at_30 else None)
        rows, stopped, _ = sac_run.train_recorded(env, config, hook, key, out / f"{size}_s{seed}.csv",
                                               deadline, stop)
        results[str(seed)] = {**reach(rows, policy_from=policy_from),
                              **sac_run.run_summary(rows, stopped, env, config, compile_s)}
        r = results[str(seed)]
        print(f"{size} seed {seed}: 30 % {reach_text(r)}; {r['episodes']:.0f} episodes, "
              f"success {r['success_rate_last_100']:.3f}, {r['train_wall_seconds']:.0f} s "
              f"(compile {compile_s:.0f} s), {r['steps_per_second']:.0f} steps/s"
              + (" [time budget]" if stopped else ""))
    return results


CHILD_OWN = ("sizes", "seeds", "out", "parallel", "per_size", "plot_only", "quick", "time_budget",
             "help")
"""Options `child_argv` sets itself (or drops) instead of passing the parent's on."""


def child_argv(parser, args, size: str, seeds, out: Path, budget: float | None) -> list[str]:
    """The command line of a ``--parallel`` child: this script with one ``size`` and its
    ``seeds`` (one int, or a sequence with ``--per-size``), output dir ``out``, the parent's
    other options as parsed (``--quick``'s settings spelled out), and ``budget`` (s) as its
    ``--time-budget``, so it ends by the parent's deadline."""
    import sys

    seeds = [seeds] if isinstance(seeds, int) else list(seeds)
    argv = [sys.executable, str(Path(__file__).resolve()), "--sizes", size, "--seeds",
            *map(str, seeds), "--out", str(out)]
    if budget is not None:
        argv += ["--time-budget", f"{budget:.3f}"]
    for action in parser._actions:
        if action.dest in CHILD_OWN or not action.option_strings:
            continue
        value = getattr(args, action.dest)
        if value == action.default:
            continue
        flag = action.option_strings[-1]
        if action.nargs == 0:  # store_true
            argv.append(flag)
        elif isinstance(value, (list, tuple)):
            argv += [flag, *map(str, value)]
        else:
            argv += [flag, str(value)]
    return argv


def run_parallel(parser, args, results: dict, deadline, results_path: Path, launch=None) -> dict:
    """Run every (size, seed) of ``args`` as a child process (`child_argv`), up to
    ``args.parallel`` at once, and merge each child's result into ``results`` (and
    ``results_path``, after each) and its CSV into ``args.out`` as it ends. With
    ``args.per_size`` a child runs one size with all the seeds in turn (one compile per size).
    A child that fails is reported with its log and the rest go on (a per-size child's seeds
    that did finish are kept); runs not started by the deadline are reported as not run.
    ``launch(argv, env, log)`` starts a child (default `subprocess.Popen`) and returns an
    object with ``poll()``; tests pass their own. Returns ``results``."""
    import os
    import shutil
    import subprocess

    if launch is None:
        launch = lambda argv, env, log: subprocess.Popen(argv, env=env, stdout=log,  # noqa: E731
                                                         stderr=subprocess.STDOUT)
    out = Path(args.out)
    env = {**os.environ}
    env.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    if getattr(args, "per_size", False):
        pending = [(size, tuple(args.seeds)) for size in args.sizes]
    else:
        pending = [(size, (seed,)) for size in args.sizes for seed in args.seeds]
    running: list = []
    failed = []

    def finish(size, seeds, child_out, log, code):
        log.close()
        saved = child_out / "results.json"
        runs = json.loads(saved.read_text()).get("runs", {}).get(size, {}) if saved.exists() else {}
        lost = [seed for seed in seeds if str(seed) not in runs]
        for seed in seeds:
            if str(seed) in runs:
                name = f"{size}_s{seed}"
                shutil.copyfile(child_out / f"{name}.csv", out / f"{name}.csv")
                results.setdefault(size, {})[str(seed)] = {**runs[str(seed)], "parallel": args.parallel}
                print(f"{name}: 30 % {reach_text(runs[str(seed)])} "
                      f"({len(pending) + len(running)} children left)")
        save_results(results_path, results)
        if code != 0 or lost:
            failed.extend([f"{size}_s{seed}" for seed in lost] or [child_out.name])
            tail = (child_out / "log.txt").read_text().splitlines()[-15:]
            print(f"{child_out.name}: child failed (exit {code}); {child_out / 'log.txt'} ends:\n  "
                  + "\n  ".join(tail))

    while pending or running:
        while pending and len(running) < args.parallel:
            size, seeds = pending.pop(0)
            left = None if deadline is None else deadline - time.perf_counter()
            if left is not None and left <= 0:
                print(f"{size} seed {' '.join(map(str, seeds))}: not run (time budget)")
                continue
            child_out = out / "parallel" / f"{size}_s{'-'.join(map(str, seeds))}"
            shutil.rmtree(child_out, ignore_errors=True)
            child_out.mkdir(parents=True)
            log = open(child_out / "log.txt", "w")
            proc = launch(child_argv(parser, args, size, seeds, child_out, left), env, log)
            running.append((size, seeds, child_out, log, proc))
        time.sleep(0.2 if running else 0)
        for job in list(running):
            code = job[4].poll()
            if code is not None:
                running.remove(job)
                finish(*job[:4], code)
    if failed:
        print(f"failed runs: {' '.join(failed)} (see their log.txt under {out / 'parallel'})")
    return results


def plot(out: Path, table: dict) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjxassembly import report

    sizes = list(SIZES) + [s for s in table if s not in SIZES]
    fig, (ax, ax_bar) = plt.subplots(1, 2, figsize=(12, 4.2))
    for i, size in enumerate(sizes):
        for j, path in enumerate(sorted(out.glob(f"{size}_s*.csv"))):
            d = report.read_csv(path)
            ax.plot(d["training/episodes"], d["training/success_rate"], color=f"C{i}", alpha=0.8,
                    label=size if j == 0 else None)
    ax.axhline(THRESHOLD, color="0.5", linestyle="--", linewidth=0.8)
    report.success_axis(ax, "episodes", "success rate (last 100 episodes)",
                        "Fixed setting of Sec. 4.1, one line per seed")
    ax.legend(fontsize="small")
    x = range(len(sizes))
    thesis = [THESIS_TABLE_4_1.get(s, (math.nan, 0.0)) for s in sizes]
    ax_bar.bar([i - 0.2 for i in x], [t[0] for t in thesis], 0.4, yerr=[t[1] for t in thesis],
               label="thesis Table 4-1", color="0.7")
    ours = [table.get(s, {}).get("episodes_to_30") for s in sizes]
    ax_bar.bar([i + 0.2 for i in x], [o[0] if o else math.nan for o in ours], 0.4,
               yerr=[o[1] if o else 0.0 for o in ours], label="this run", color="C0")
    ax_bar.set_xticks(list(x), sizes, rotation=30)
    ax_bar.set_yscale("log")
    ax_bar.set_ylabel("episodes to 30 % success (mean +- std)")
    ax_bar.legend(fontsize="small")
    fig.tight_layout()
    path = out / "network_sizes.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", nargs="+", default=list(SIZES),
                   help=f"hidden widths, e.g. 400x300 (default: {' '.join(SIZES)})")
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--steps", type=int, default=500_000, help="env steps per run (rounded up to whole chunks)")
    p.add_argument("--time-budget", type=float,
                   help="wall seconds from the script's start (compile included) for all runs")
    sac_run.add_training_arguments(p)
    p.add_argument("--out", default="runs/network_sizes", help="output dir")
    p.add_argument("--stop-at-30", action="store_true",
                   help="end each run at the first chunk that reaches 30 %% (what is measured), "
                        "so --steps only caps the runs that do not")
    p.add_argument("--parallel", type=int, default=1, metavar="N",
                   help="run up to N (size, seed) runs at once, one process each on the one "
                        "device (default 1: one after another, in this process)")
    p.add_argument("--per-size", action="store_true",
                   help="with --parallel: one process per size that runs its seeds in turn and "
                        "compiles once, instead of one per (size, seed)")
    p.add_argument("--plot-only", action="store_true", help="only redraw the figure from results.json and the CSVs")
    p.add_argument("--quick", action="store_true",
                   help="CPU smoke test: 64x64 and 64x64x64, seeds 0 1, 400 steps, 4 envs, c engine")
    return p


def main(argv=None) -> int:
    t_script = time.perf_counter()
    p = build_parser()
    args = sac_run.parse_training_args(p, argv)
    if args.quick:
        args.sizes, args.seeds, args.steps, args.num_envs, args.engine = ["64x64", "64x64x64"], [0, 1], 400, 4, "c"
        args.grad_updates, args.buffer_size = 2, 4096
    for size in args.sizes:
        try:
            parse_size(size)
        except ValueError as e:
            p.error(str(e))
    if args.time_budget is not None and args.time_budget <= 0:
        p.error(f"--time-budget must be > 0, got {args.time_budget}")
    if args.parallel < 1:
        p.error(f"--parallel must be >= 1, got {args.parallel}")
    if args.per_size and args.parallel == 1:
        p.error("--per-size needs --parallel N > 1 (without it every size already runs its "
                "seeds in turn in this process)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.json"
    saved = json.loads(results_path.read_text()) if results_path.exists() else {}
    results = saved.get("runs", {})
    deadline = t_script + args.time_budget if args.time_budget else None
    if not args.plot_only and args.parallel > 1:
        run_parallel(p, args, results, deadline, results_path)
    elif not args.plot_only:
        for size in args.sizes:
            if deadline is not None and time.perf_counter() >= deadline:
                print(f"{size}: not run (time budget)")
                continue
            results[size] = {**results.get(size, {}), **run_size(size, args.seeds, args, deadline)}
            save_results(results_path, results)
    table = summarise(results)
    print(f"{'size':>12} {'seeds':>5} {'reached':>7} {'not':>4} {'cut':>4} {'episodes to 30 %':>18} "
          f"{'minutes to 30 %':>16} {'thesis episodes':>16} {'thesis min':>12}   (not: not reached "
          "within --steps; cut: stopped by the time budget before reaching it)")
    fmt = lambda v, f: "-" if v is None else f"{v[0]:{f}} +- {v[1]:{f}}"  # noqa: E731
    for size, e in table.items():
        th = THESIS_TABLE_4_1.get(size)
        print(f"{size:>12} {e['seeds']:>5} {e['reached']:>7} {e['not_reached']:>4} {e['cut']:>4} "
              f"{fmt(e['episodes_to_30'], '.0f'):>18} "
              f"{fmt(e['minutes_to_30'], '.2f'):>16} {fmt(th[:2] if th else None, '.0f'):>16} "
              f"{fmt(th[2:] if th else None, '.2f'):>12}")
    print(plot(out, table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
