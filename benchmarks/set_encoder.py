"""Plain MLPs against the order-invariant set encoder on a reach task with shuffled goal rows.

The installation task's observation holds its 29 connectors in a new random order every step
(thesis Sec. 3.4.5), so a plain MLP must learn that the order means nothing. This benchmark
poses that problem in small: `mjxassembly.envs.reach.ReachEnv` with ``--goals`` goals (any one
succeeds), their rows shuffled every step, trained by the same SAC with plain MLPs
(``set_slice=()``) and with `mjxassembly.sac.networks.SetEncoder` in front
(``set_slice=env.goal_set``), over seeds. Writes ``<out>/set_encoder.json`` (final
deterministic evaluation and last-window training success per network and seed),
``<out>/<network>_s<seed>.csv`` and ``<out>/set_encoder.png`` (training success vs env steps,
mean and range over the seeds).

    python benchmarks/set_encoder.py --seeds 0 1 2 --out runs/set_encoder

On the installation task itself: ``train.py --network set`` (RESULTS.md, "Seed dependence").
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

NETWORKS = ("mlp", "set")


def reach_config(env, network: str, steps: int, seed: int):
    """The SAC settings of the test in tests/test_sac.py (4 envs, 64 x 64, 4 gradient steps per
    epoch, batch 64), with or without the set encoder (per-row layers 32 x 32)."""
    from mjxassembly.sac import SACConfig

    return SACConfig(
        num_envs=4, num_timesteps=steps, batch_size=64, hidden_sizes=(64, 64),
        learning_rate=1e-3, alpha_learning_rate=1e-3, grad_updates_per_step=4,
        buffer_size=max(1000, steps), learning_starts=200, episode_length=50,
        epochs_per_chunk=50, num_eval_envs=64, success_window=20, seed=seed,
        set_slice=env.goal_set if network == "set" else (), set_hidden_sizes=(32, 32),
    )


def run(network: str, seed: int, args) -> dict:
    from mjxassembly import report
    from mjxassembly.envs.reach import ReachConfig, ReachEnv
    from mjxassembly.sac import train

    env = ReachEnv(ReachConfig(num_goals=args.goals))
    config = reach_config(env, network, args.steps, seed)
    csv = Path(args.out) / f"{network}_s{seed}.csv"
    if csv.exists():
        csv.unlink()
    bar = report.ProgressBar(total=config.num_timesteps, desc=f"{network} seed {seed}")
    t0 = time.perf_counter()
    _, m = train(env, config, progress_fn=report.fan_out(report.CSVSink(csv), bar))
    bar.close()
    return {"network": network, "seed": seed, "eval_success_rate": m["eval/success_rate"],
            "eval_episode_length": m.get("eval/episode_length"),
            "training_success_rate": m["training/success_rate"],
            "wall_seconds": time.perf_counter() - t0}


def plot(out: Path, results: list[dict]) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from mjxassembly import report

    fig, ax = plt.subplots(figsize=(6, 3.5))
    for network in NETWORKS:
        curves = [report.read_csv(out / f"{network}_s{r['seed']}.csv")
                  for r in results if r["network"] == network]
        if not curves:
            continue
        n = min(len(c["step"]) for c in curves)
        steps = np.asarray(curves[0]["step"][:n])
        ys = np.asarray([c["training/success_rate"][:n] for c in curves])
        label = {"mlp": "plain MLP", "set": "set encoder"}[network]
        ax.plot(steps, np.nanmean(ys, axis=0), label=f"{label} ({len(curves)} seeds)")
        ax.fill_between(steps, np.nanmin(ys, axis=0), np.nanmax(ys, axis=0), alpha=0.2)
    report.success_axis(ax, "env steps", "success (last 20 episodes)",
                        f"reach, {results[0]['goals']} goals, rows shuffled every step", grid=False)
    ax.legend(loc="lower right")
    fig.tight_layout()
    path = out / "set_encoder.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--goals", type=int, default=4, help="goals per episode (rows shuffled)")
    p.add_argument("--steps", type=int, default=8000, help="env steps per run")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--networks", nargs="+", choices=NETWORKS, default=list(NETWORKS))
    p.add_argument("--out", default="runs/set_encoder", help="output dir")
    args = p.parse_args(argv)
    if args.goals < 1 or args.steps < 400:
        p.error(f"need --goals >= 1 and --steps >= 400, got {args.goals}, {args.steps}")
    import jax

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for network in args.networks:
        for seed in args.seeds:
            r = {**run(network, seed, args), "goals": args.goals}
            results.append(r)
            print(f"{network:3} seed {seed}: eval success {r['eval_success_rate']:.2f}, "
                  f"training {r['training_success_rate']:.2f}, {r['wall_seconds']:.0f} s",
                  flush=True)
    summary = {"benchmark": "set_encoder", "goals": args.goals, "steps": args.steps,
               "device": f"{jax.default_backend()}: {jax.devices()[0].device_kind}",
               "date": time.strftime("%Y-%m-%d"), "runs": results}
    (out / "set_encoder.json").write_text(json.dumps(summary, indent=2))
    print(f"wrote {out / 'set_encoder.json'} and {plot(out, results)}")
    return summary


if __name__ == "__main__":
    main()
