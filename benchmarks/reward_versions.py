"""Rewards R1 / R2 / R3 on the thesis's fixed setting (Sec. 4.1, Figs. 26-28), issue 5 exp. 3.

The fixed setting: the ramp at its final position, UR5e-1's tool at [0.06, 0.03, 0] m (X, Y, Z
of `mjxassembly.envs.installation_task.DIST_FIELDS`) from the ramp's handling reference point,
the cup pointing at the surface without rotation, UR5e-2 resting at the screw point. Every
episode starts there (no curriculum). Each reward version is trained with the installation
defaults of ``train.py`` (400 x 300, 100-step limit terminal, temperature 0.1) and the success
rate over the last 100 episodes is drawn against episodes, one line per version, as in the
thesis (R1 unstable, R2 stuck near 0.55, R3 towards 1.0).

    python benchmarks/reward_versions.py --rewards r1 r2 r3 --steps 1000000 --out runs/rewards

Each version compiles its own training program (about 150 s on an H100), so on one GPU call
of ~8 minutes run one version per call (``--rewards r3``) and merge with ``--plot-only``:

    python benchmarks/reward_versions.py --plot-only --out runs/rewards

Writes ``<out>/<reward>.csv`` (the training log), ``<out>/results.json`` (per version: final
success rate, episodes, wall and compile time, device) and ``<out>/reward_versions.png``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import sac_run


def run(reward: str, args) -> dict:
    import jax

    from mjxassembly import report
    from mjxassembly.envs import installation_task as task
    from mjxassembly.envs.installation import InstallationConfig, InstallationEnv
    from mjxassembly.sac import train

    gpu = jax.default_backend() == "gpu"
    env = InstallationEnv(InstallationConfig(engine=args.engine, reward=reward,
                                             shaping_target=args.shaping_target,
                                             connector_order=args.connector_order))
    vector = task.make_curriculum((1.0, 0.0, 0.0), ramp=sac_run.FIXED_TOOL)
    # 50 chunks, the run rounded up to whole chunks so every chunk runs one compiled program
    config = sac_run.installation_sac_config(
        args.steps, args.num_envs, gpu, seed=args.seed, grad_updates=args.grad_updates,
        buffer_size=args.buffer_size, reports=50, network=args.network,
        scripted_fraction=args.scripted_explore)
    out = Path(args.out)
    csv = out / f"{reward}.csv"
    if csv.exists():
        csv.unlink()
    sink = report.CSVSink(csv)
    t0 = time.perf_counter()
    _, metrics = train(env, config, progress_fn=sink, hook=sac_run.fixed_hook(vector))
    return {
        "reward": reward, "device": sac_run.device_name(), "shaping_target": args.shaping_target,
        "connector_order": args.connector_order, "network": args.network,
        "env_steps": config.num_timesteps, "num_envs": config.num_envs, "seed": args.seed,
        "episodes": metrics.get("training/episodes"),
        "success_rate_last_100": metrics.get("training/success_rate"),
        "eval_success_rate": metrics.get("eval/success_rate"),
        "wall_seconds": time.perf_counter() - t0, "compile_seconds": metrics["compile_seconds"],
        "steps_per_second": metrics["steps_per_second"],
    }


def plot(out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjxassembly import report

    fig, ax = plt.subplots(figsize=(7, 4))
    for reward in ("r1", "r2", "r3"):
        path = out / f"{reward}.csv"
        if path.exists():
            data = report.read_csv(path)
            ax.plot(data["training/episodes"], data["training/success_rate"], label=reward.upper())
    ax.set_xlabel("episodes")
    ax.set_ylabel("success rate (last 100 episodes)")
    ax.set_title("Rewards on the fixed setting of Sec. 4.1 (tool at [0.06, 0.03, 0] m)")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "reward_versions.png", dpi=120)
    plt.close(fig)
    return out / "reward_versions.png"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rewards", nargs="+", choices=("r1", "r2", "r3"), default=["r1", "r2", "r3"])
    p.add_argument("--steps", type=int, default=1_000_000,
                   help="env steps per reward version (rounded up to whole chunks)")
    sac_run.add_training_arguments(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/reward_versions", help="output dir")
    p.add_argument("--plot-only", action="store_true", help="only redraw the figure from the CSVs")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    if not args.plot_only:
        for reward in args.rewards:
            results[reward] = run(reward, args)
            results_path.write_text(json.dumps(results, indent=2))
            r = results[reward]
            print(f"{reward}: success {r['success_rate_last_100']:.3f} (eval {r['eval_success_rate']}) "
                  f"after {r['episodes']:.0f} episodes, {r['wall_seconds']:.0f} s "
                  f"(compile {r['compile_seconds']:.0f} s), {r['steps_per_second']:.0f} steps/s")
    print(plot(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
