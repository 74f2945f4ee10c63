"""Task 1 stage 1 with uniform against scripted exploration, over seeds (issue 5, seed spread).

Each run is ``train.py --task task1 --seed S --steps N --scripted-explore F --no-plots`` (the
installation defaults otherwise: 400 x 300 MLPs, R3 with the best-shaping target, shuffled
connector rows, 10k-step random phase), one after another in this process, into
``<out>/f<F>_s<S>/``. ``F = 0`` is the thesis's uniform random phase; ``F > 0`` lets that share
of the envs explore with `InstallationEnv.scripted_action` instead (a noisy straight approach
at the nearest connector). Existing run dirs are kept and only plotted (delete one to rerun
it). Writes ``<out>/scripted_explore.json`` (per run: training success over the last 100
episodes and the last deterministic evaluation) and ``<out>/scripted_explore.png`` (training
success vs env steps, one line per seed, a panel per share).

    python benchmarks/scripted_explore.py --seeds 0 1 2 3 --steps 40000 --out runs/scripted_explore
    python benchmarks/scripted_explore.py --fractions 0.5 --plot-only --out runs/scripted_explore
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import sac_run  # noqa: E402  (imports no JAX at module level)


def run_dir(out: Path, fraction: float, seed: int) -> Path:
    return out / f"f{fraction:g}_s{seed}"


def train_one(out: Path, fraction: float, seed: int, steps: int) -> None:
    import train as train_script  # the repo's train.py

    argv = ["--task", "task1", "--seed", str(seed), "--steps", str(steps), "--no-plots",
            "--scripted-explore", str(fraction), "--run-dir", str(run_dir(out, fraction, seed))]
    if train_script.main(argv) != 0:
        raise RuntimeError(f"train.py {' '.join(argv)} failed")


def summary(out: Path, fraction: float, seed: int) -> dict | None:
    from mjxassembly import report

    path = run_dir(out, fraction, seed) / "metrics.csv"
    if not path.is_file():
        return None
    cols = report.read_csv(path)
    evals = [v for v in cols.get("eval/success_rate", []) if math.isfinite(v)]
    return {"fraction": fraction, "seed": seed, "env_steps": int(cols["step"][-1]),
            "episodes": cols["training/episodes"][-1],
            "training_success_rate": cols["training/success_rate"][-1],
            "eval_success_rate": evals[-1] if evals else None}


def plot(out: Path, fractions, seeds) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjxassembly import report

    fig, axes = plt.subplots(1, len(fractions), figsize=(5 * len(fractions), 3.5), squeeze=False)
    for ax, fraction in zip(axes[0], fractions):
        for seed in seeds:
            path = run_dir(out, fraction, seed) / "metrics.csv"
            if path.is_file():
                cols = report.read_csv(path)
                ax.plot(cols["step"], cols["training/success_rate"], color=f"C{seed % 10}",
                        label=f"seed {seed}")
        report.success_axis(ax, "env steps", "success (last 100 episodes)",
                            "uniform random phase (thesis)" if fraction == 0 else
                            f"scripted exploration, {fraction:g} of the envs")
        ax.legend(loc="upper left")
    fig.suptitle("Task 1, CGRLS stage 1")
    fig.tight_layout()
    path = out / "scripted_explore.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--fractions", type=float, nargs="+", default=[0.0, 0.5],
                   help="shares of envs with scripted exploration (0 = uniform, the thesis)")
    p.add_argument("--steps", type=int, default=40_000, help="env steps per run")
    p.add_argument("--out", default="runs/scripted_explore", help="output dir")
    p.add_argument("--plot-only", action="store_true", help="only summarise and plot existing runs")
    args = p.parse_args(argv)
    if any(not 0.0 <= f <= 1.0 for f in args.fractions):
        p.error(f"--fractions must lie in [0, 1], got {args.fractions}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.plot_only:
        for fraction in args.fractions:
            for seed in args.seeds:
                if not (run_dir(out, fraction, seed) / "metrics.csv").is_file():
                    train_one(out, fraction, seed, args.steps)
    runs = [r for f in args.fractions for s in args.seeds if (r := summary(out, f, s)) is not None]
    if not runs:
        p.error(f"no runs under {out}")
    (out / "scripted_explore.json").write_text(json.dumps(
        {"benchmark": "scripted_explore", "date": time.strftime("%Y-%m-%d"),
         "device": sac_run.device_name(), "runs": runs},
        indent=2))
    for r in runs:
        ev = "-" if r["eval_success_rate"] is None else f"{r['eval_success_rate']:.2f}"
        print(f"share {r['fraction']:g} seed {r['seed']}: training success {r['training_success_rate']:.2f}"
              f" at {r['env_steps']} env steps ({r['episodes']:.0f} episodes), eval {ev}")
    print(f"wrote {out / 'scripted_explore.json'} and {plot(out, args.fractions, args.seeds)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
