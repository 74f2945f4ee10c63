"""Throughput over 1, 2, 4, 8 devices of one host (issue 7): env steps/s, SAC steps/s, GA paths/s.

Weak scaling: every device gets the same share (``--envs-per-device`` envs, SAC's
``--sac-envs-per-device`` envs, ``--batch-per-device`` minibatch rows and
``--buffer-rows-per-device`` replay rows, ``--ga-runs-per-device`` GA runs), so the global batch
is D times larger on D devices. For each device count D (the first D of ``jax.devices()``,
through `mjxassembly.sharding`, the same code as training) it times, after a compile-and-warm-up
call, the best of ``--repeats``:

* ``env``: ``lax.scan`` of ``--steps`` calls of ``jax.vmap(env.step)`` with uniform random
  actions, the env batch split over the devices; env steps/s = envs x steps / time;
* ``sac``: one chunk of ``--sac-epochs`` SAC epochs (`mjxassembly.sac.Trainer.run_chunk`: act
  in every env, insert into the sharded replay buffer, ``--grad-updates`` gradient steps with
  the minibatch split over the devices and the gradients all-reduced); env steps/s;
* ``ga``: one GA stage (`mjxassembly.ga.GA.stage`) of runs x ``--n-paths`` x ``--repeats``
  executions split over the devices; paths/s = runs x n_p / time (repeats not counted, as in
  ``GA.run``'s ``paths_per_second``).

and the per-device efficiency ``rate(D) / (D x rate(1))`` (the issue's target on GPUs: >= 85 %
on 2 GPUs for env and GA throughput). On a CPU, ``--cpu-devices N`` emulates N devices
(``--xla_force_host_platform_device_count``); they share the same cores, so the efficiency
there only shows that the program runs, not how it scales.

    python benchmarks/scaling.py --cpu-devices 4 --devices 1 2 4 --env pendulum --out s.json
    python benchmarks/scaling.py --devices 1 2 4 8 --env installation --engine mjx \\
        --envs-per-device 4096 --sac-envs-per-device 256 --ga-executor cable --out gpu.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--devices", type=int, nargs="+", default=[1, 2, 4, 8],
                   help="device counts to time (those above jax.device_count() are skipped)")
    p.add_argument("--cpu-devices", type=int, default=None,
                   help="emulate this many CPU devices (sets XLA_FLAGS before JAX starts)")
    p.add_argument("--benchmarks", nargs="+", choices=("env", "sac", "ga"),
                   default=["env", "sac", "ga"])
    p.add_argument("--env", choices=("pendulum", "installation"), default="pendulum",
                   help="env of the env and SAC benchmarks")
    p.add_argument("--engine", choices=("mjx", "c"), default=None,
                   help="physics engine of the installation env / cable executor")
    p.add_argument("--envs-per-device", type=int, default=256)
    p.add_argument("--steps", type=int, default=100, help="env steps per timed call")
    p.add_argument("--sac-envs-per-device", type=int, default=16)
    p.add_argument("--sac-epochs", type=int, default=20, help="SAC epochs per timed chunk")
    p.add_argument("--grad-updates", type=int, default=4, help="gradient steps per SAC epoch")
    p.add_argument("--batch-per-device", type=int, default=256, help="minibatch rows a device")
    p.add_argument("--buffer-rows-per-device", type=int, default=65_536)
    p.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    p.add_argument("--ga-executor", choices=("toy", "cable"), default="toy")
    p.add_argument("--trajectory", default="SPC_T1", help="Table I name for --ga-executor cable")
    p.add_argument("--ga-runs-per-device", type=int, default=16)
    p.add_argument("--n-paths", type=int, default=8, help="n_p")
    p.add_argument("--repeats", type=int, default=1, help="GA executions of each path a stage")
    p.add_argument("--timing-repeats", type=int, default=3, help="timed calls; best is kept")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    return p


def _best(fn, repeats: int) -> float:
    """Best wall time of ``repeats`` calls of ``fn`` (blocking on its result), after a warm-up."""
    import jax

    jax.block_until_ready(fn())
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def _env(args):
    if args.env == "pendulum":
        from mjxassembly.envs.pendulum import PendulumEnv

        return PendulumEnv()
    from mjxassembly.envs.installation import InstallationConfig, InstallationEnv

    return InstallationEnv(InstallationConfig(engine=args.engine))


def env_rate(env, devices: int, args) -> dict:
    import jax

    from mjxassembly import sharding

    mesh = sharding.data_mesh(devices)
    split = sharding.batch_sharding(mesh)
    n = args.envs_per_device * devices
    keys = jax.random.split(jax.random.PRNGKey(args.seed), n)
    state = jax.jit(jax.vmap(env.reset), out_shardings=split)(keys)

    @jax.jit
    def run(state, key):
        def body(s, k):
            a = jax.random.uniform(k, (n, env.action_size), minval=-1.0, maxval=1.0)
            s = jax.vmap(env.step)(s, sharding.constrain_batch(a, mesh))
            return sharding.constrain_batch(s, mesh), None

        s, _ = jax.lax.scan(body, state, jax.random.split(key, args.steps))
        return s.obs

    key = jax.random.PRNGKey(args.seed + 1)
    seconds = _best(lambda: run(state, key), args.timing_repeats)
    return {"envs": n, "seconds": seconds, "rate": n * args.steps / seconds}


def sac_rate(env, devices: int, args) -> dict:
    import jax

    from mjxassembly.sac import SACConfig, Trainer

    n = args.sac_envs_per_device * devices
    config = SACConfig(
        num_envs=n, num_timesteps=10**9, batch_size=args.batch_per_device * devices,
        hidden_sizes=tuple(args.hidden), buffer_size=args.buffer_rows_per_device * devices,
        learning_starts=n, grad_updates_per_step=args.grad_updates,
        epochs_per_chunk=args.sac_epochs, num_eval_envs=devices, seed=args.seed,
    )
    hook = None
    if args.env == "installation":
        from mjxassembly import curriculum

        hook = curriculum.CurriculumHook(
            curriculum.load("task1"), curriculum.CurriculumConfig(), n,
            set_curriculum=env.set_curriculum,
        )
    trainer = Trainer(env, config, hook, devices=devices)
    box = [trainer.init(jax.random.PRNGKey(args.seed))]

    def chunk():
        box[0], metrics = trainer.run_chunk(box[0], args.sac_epochs)  # donates the old state
        return metrics

    seconds = _best(chunk, args.timing_repeats)
    return {
        "envs": n, "batch_size": config.batch_size, "seconds": seconds,
        "rate": n * args.sac_epochs / seconds,
        "grad_steps_per_second": args.grad_updates * args.sac_epochs / seconds,
    }


def ga_rate(devices: int, args) -> dict:
    import jax

    from mjxassembly.ga import DLO
    from mjxassembly.ga.evolve import GA, GAConfig

    if args.ga_executor == "toy":
        from mjxassembly.ga.toy import ToyExecutor, toy_path

        executor, path = ToyExecutor(), toy_path()
    else:
        from mjxassembly.ga.trajectories import make_executor, trajectory_path

        executor, _ = make_executor(args.trajectory, args.engine)
        path = trajectory_path(args.trajectory)
    runs = args.ga_runs_per_device * devices
    ga = GA(executor, GAConfig(n_paths=args.n_paths, repeats=args.repeats), DLO,
            devices=devices)
    state = ga.init(jax.random.PRNGKey(args.seed), [path] * runs)
    seconds = _best(lambda: ga.stage(state), args.timing_repeats)
    return {
        "runs": runs, "executions": runs * args.n_paths * args.repeats, "seconds": seconds,
        "rate": runs * args.n_paths / seconds,
    }


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.cpu_devices is not None:
        if "jax" in sys.modules:
            raise SystemExit("--cpu-devices must be applied before JAX is imported")
        flag = f"--xla_force_host_platform_device_count={args.cpu_devices}"
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + flag).strip()
    import jax

    available = jax.device_count()
    counts = [d for d in args.devices if d <= available]
    skipped = [d for d in args.devices if d > available]
    if not counts:
        raise SystemExit(f"none of --devices {args.devices} fits the {available} devices present")
    env = _env(args) if {"env", "sac"} & set(args.benchmarks) else None
    rows = []
    for d in counts:
        row: dict = {"devices": d}
        if "env" in args.benchmarks:
            row["env"] = env_rate(env, d, args)
        if "sac" in args.benchmarks:
            row["sac"] = sac_rate(env, d, args)
        if "ga" in args.benchmarks:
            row["ga"] = ga_rate(d, args)
        rows.append(row)
    base = rows[0] if rows[0]["devices"] == 1 else None
    for row in rows:
        for name in args.benchmarks:
            if base is not None:
                row[name]["efficiency"] = row[name]["rate"] / (row["devices"] * base[name]["rate"])

    units = {"env": "env steps/s", "sac": "SAC env steps/s", "ga": "GA paths/s"}
    header = ["devices"] + [f"{units[b]} (eff.)" for b in args.benchmarks]
    print(f"{jax.default_backend()}: {jax.devices()[0].device_kind}, {available} devices; "
          f"env {args.env}; skipped device counts: {skipped or 'none'}")
    print(" | ".join(header))
    for row in rows:
        cells = [str(row["devices"])]
        for b in args.benchmarks:
            eff = row[b].get("efficiency")
            cells.append(f"{row[b]['rate']:.4g}" + ("" if eff is None else f" ({eff:.1%})"))
        print(" | ".join(cells))
    if args.out is not None:
        result = {
            "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
            "backend": jax.default_backend(),
            "device_kind": jax.devices()[0].device_kind,
            "device_count": available,
            "emulated_cpu_devices": args.cpu_devices,
            "host": platform.node(),
            "jax": jax.__version__,
            "skipped_device_counts": skipped,
            "rows": rows,
        }
        args.out.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
