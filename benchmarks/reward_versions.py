"""Rewards R1 / R2 / R3 on the thesis's fixed setting (Sec. 4.1, Figs. 26-28), issue 5 exp. 3.

The fixed setting: the ramp at its final position, UR5e-1's tool at [0.06, 0.03, 0] m (X, Y, Z
of `mjxassembly.envs.installation_task.DIST_FIELDS`) from the ramp's handling reference point,
the cup pointing at the surface without rotation, UR5e-2 resting at the screw point. Every
episode starts there (no curriculum). Each reward version is trained with the installation
defaults of ``train.py`` (400 x 300, 100-step limit terminal, temperature 0.1) and the success
rate over the last 100 episodes is drawn against episodes, one line per version, as in the
thesis (R1 unstable, R2 stuck near 0.55, R3 towards 1.0).

    python benchmarks/reward_versions.py --rewards r1 r2 r3 --steps 1000000 --out runs/rewards
    python benchmarks/reward_versions.py --rewards r1 r2 r3 --seeds 0 1 2 --steps 40000 \
        --scripted-explore 0.5 --out DIR   # CPU, one process per reward side by side

Each version compiles its own program (the seeds of a version share it; `sac_run.precompile`,
counted as ``compile_seconds``): about 150 s on an H100, and on an H200 host in 2026-12 six
programs compiling at once took about 340 s each. On a GPU, run the three versions side by
side, one process each (they share ``results.json``), with ``--time-budget`` (wall seconds
from the script's start, compile included: a run ends cleanly at the last chunk that fits, a
seed not started by then is reported as not run), and redraw all with ``--plot-only``:

    for r in r1 r2 r3; do python benchmarks/reward_versions.py --rewards $r --seeds 0 1 2 \
        --steps 40000 --scripted-explore 0.5 --time-budget 1000 --out DIR & done; wait
    python benchmarks/reward_versions.py --plot-only --out DIR

Writes ``<out>/<reward>_s<seed>.csv`` (the training log; ``<reward>.csv`` from before
``--seeds`` is read as seed 0), ``<out>/results.json`` (per version and seed,
``"<reward>_s<seed>"``: `sac_run.run_summary`'s fields (env steps, episodes and success
rate at the end, wall and compile time, whether the time budget ended it, device, ...), the
last deterministic evaluation's success, episode length and env step, the critics' mean Q) and
``<out>/reward_versions.png``: success rate over the last 100 episodes against episodes (one
line per seed, one colour per version) and the evaluation's episode length against episodes.
The second panel tells a policy that ends episodes early by success or failure from one that
runs into the 100-step limit, as R1's does (why: ``installation_task.reward_r1``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import sac_run


def run(reward: str, seed: int, args, deadline: float | None = None, programs: dict | None = None) -> dict:
    """Train ``reward`` with ``seed`` on the fixed setting; ``deadline`` (perf-counter time,
    None: none) ends the run cleanly after the last chunk that fits. ``programs`` maps a reward
    to ``(env, hook, compile seconds)``, filled here on a reward's first run: its later seeds
    reuse the env and hook, so `mjxassembly.sac.train.get_trainer` hands them the program
    compiled for the first (`sac_run.precompile`)."""
    import jax

    from mjxassembly.envs import installation_task as task
    from mjxassembly.runs import installation_env

    gpu = jax.default_backend() == "gpu"
    programs = {} if programs is None else programs
    # 50 chunks, the run rounded up to whole chunks so every chunk runs one compiled program
    config = sac_run.installation_sac_config(
        args.steps, args.num_envs, gpu, seed=seed, grad_updates=args.grad_updates,
        buffer_size=args.buffer_size, reports=50, network=args.network,
        scripted_fraction=args.scripted_explore)
    key = jax.random.PRNGKey(seed)
    t0 = time.perf_counter()
    if reward not in programs:
        env = installation_env({**vars(args), "reward": reward})
        hook = sac_run.fixed_hook(task.make_curriculum((1.0, 0.0, 0.0), ramp=sac_run.FIXED_TOOL))
        programs[reward] = (env, hook, sac_run.precompile(env, config, hook, key))
    env, hook, compile_s = programs[reward]
    rows, stopped, _ = sac_run.train_recorded(env, config, hook, key,
                                              Path(args.out) / f"{reward}_s{seed}.csv", deadline)
    evaluated = [r for r in rows if "eval/success_rate" in r]
    last_eval = evaluated[-1] if evaluated else {}
    return {
        **sac_run.run_summary(rows, stopped, env, config, compile_s),
        "reward": reward, "seed": seed, "planned_env_steps": config.num_timesteps,
        "eval_success_rate": last_eval.get("eval/success_rate"),
        "eval_episode_length": last_eval.get("eval/episode_length"),
        "eval_env_steps": last_eval.get("step"),
        "mean_q": rows[-1].get("training/q") if rows else None,
        "wall_seconds": time.perf_counter() - t0,
    }


def csv_paths(out: Path, reward: str) -> list[tuple[int, Path]]:
    """``(seed, path)`` of the training logs of ``reward`` in ``out``, by seed; a legacy
    ``<reward>.csv`` (written before ``--seeds``) counts as seed 0 unless ``_s0`` exists."""
    found = {}
    for path in out.glob(f"{reward}_s*.csv"):
        tail = path.stem[len(reward) + 2:]
        if tail.isdigit():
            found[int(tail)] = path
    legacy = out / f"{reward}.csv"
    if legacy.exists() and 0 not in found:
        found[0] = legacy
    return sorted(found.items())


def plot(out: Path) -> Path:
    """Draws :func:`figure` from the logs in ``out`` into ``<out>/reward_versions.png``."""
    import matplotlib.pyplot as plt

    fig = figure(out)
    fig.savefig(out / "reward_versions.png", dpi=120)
    plt.close(fig)
    return out / "reward_versions.png"


def figure(out: Path):
    """The two panels of the logs in ``out`` (one line per seed and version in each)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from mjxassembly import report

    fig, (ax, ax_len) = plt.subplots(1, 2, figsize=(12, 4.2))
    for i, reward in enumerate(("r1", "r2", "r3")):
        for j, (seed, path) in enumerate(csv_paths(out, reward)):
            data = report.read_csv(path)
            label = reward.upper() if j == 0 else None
            ax.plot(data["training/episodes"], data["training/success_rate"], color=f"C{i}",
                    alpha=0.85, label=label)
            if "eval/episode_length" in data:
                length = np.asarray(data["eval/episode_length"], float)
                rows = np.isfinite(length)  # evaluated chunks only
                ax_len.plot(np.asarray(data["training/episodes"], float)[rows], length[rows], ".-",
                            color=f"C{i}", alpha=0.85, label=label)
    ax.set_xlabel("episodes")
    ax.set_ylabel("success rate (last 100 episodes)")
    ax.set_title("Rewards on the fixed setting of Sec. 4.1, one line per seed")
    ax.grid(alpha=0.3)
    ax.legend()
    ax_len.set_xlabel("episodes")
    ax_len.set_ylabel("evaluation episode length (steps, limit 100)")
    ax_len.set_title("Deterministic evaluation")
    ax_len.grid(alpha=0.3)
    ax_len.legend()
    fig.tight_layout()
    return fig


def main(argv=None) -> int:
    t_script = time.perf_counter()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rewards", nargs="+", choices=("r1", "r2", "r3"), default=["r1", "r2", "r3"])
    p.add_argument("--steps", type=int, default=1_000_000,
                   help="env steps per reward version (rounded up to whole chunks)")
    sac_run.add_training_arguments(p)
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--time-budget", type=float,
                   help="wall seconds from the script's start (compile included) for all runs: "
                        "a run ends cleanly at the last chunk that fits, later ones are not run")
    p.add_argument("--out", default="runs/reward_versions", help="output dir")
    p.add_argument("--plot-only", action="store_true", help="only redraw the figure from the CSVs")
    args = sac_run.parse_training_args(p, argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.json"
    if args.time_budget is not None and args.time_budget <= 0:
        p.error(f"--time-budget must be > 0, got {args.time_budget}")
    deadline = t_script + args.time_budget if args.time_budget else None
    programs: dict = {}
    if not args.plot_only:
        for reward in args.rewards:
            for seed in args.seeds:
                if deadline is not None and time.perf_counter() >= deadline:
                    print(f"{reward} seed {seed}: not run (time budget)")
                    continue
                r = run(reward, seed, args, deadline, programs)
                # read again right before writing: processes side by side share the file
                results = json.loads(results_path.read_text()) if results_path.exists() else {}
                results[f"{reward}_s{seed}"] = r
                results_path.write_text(json.dumps(results, indent=2))
                print(f"{reward} seed {seed}: success {r['success_rate_last_100']:.3f} (eval "
                      f"{r['eval_success_rate']}, eval length {r['eval_episode_length']}) after "
                      f"{r['episodes']:.0f} episodes / {r['env_steps']} env steps, mean Q "
                      f"{r['mean_q']}, {r['wall_seconds']:.0f} s (compile {r['compile_seconds']:.0f} s), "
                      f"{r['steps_per_second']:.0f} steps/s"
                      + (" [time budget]" if r["stopped_by_time_budget"] else ""))
    print(plot(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
