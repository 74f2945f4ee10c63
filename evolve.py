"""Score-based genetic path learning for cable routing (Pasquali, Galassi, Palli, AIM 2023).

    python evolve.py                                  # default trajectory, paper's stage count
    python evolve.py --trajectory TPC_T2 --stages 26  # one of Table I's six trajectories
    python evolve.py --trajectory my_path.json --executor SPC_T1
    python evolve.py --resume runs/evolve_SPC_T1_...  # continue exactly where it stopped
    python evolve.py --list runs/evolve_SPC_T1_...    # print the memory

Every stage is saved in the memory directory (Sec. II-D); at the end (or on Ctrl-C) it also
gets the improvement curve (Eq. 2), the force plot of the first vs the best path, the explored
paths in 3-D, a Table I-style summary and the best path exported for a robot.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import pathlib
import sys

import jax

from mjxassembly.ga import DLO
from mjxassembly.ga.evolve import GA, GAConfig
from mjxassembly.ga.memory import Memory, list_memory
from mjxassembly.ga.path import load_path
from mjxassembly.ga.report import write_outputs
from mjxassembly.ga.trajectories import PAPER_TABLE_I, TABLE_I_NAMES, make_executor, trajectory_path

DEFAULT_TRAJECTORY = "SPC_T1"
"""The trajectory run with no arguments: Table I's SPC T1 on the cable scene."""
TOY_STAGES = 40


def parse_args(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trajectory", default=DEFAULT_TRAJECTORY,
                        help=f"one of {', '.join(TABLE_I_NAMES)}, 'toy', or a path file "
                             f"(.json/.csv) (default: {DEFAULT_TRAJECTORY})")
    parser.add_argument("--executor", default=None,
                        help="scene that executes a path file: a Table I name or 'toy' (default: "
                             "the file's metadata cable_group/task, else toy)")
    parser.add_argument("--stages", type=int, default=None,
                        help="stage budget, total (default: Table I's paths performed / n_p for "
                             f"the paper's trajectories, {TOY_STAGES} for toy; 0 with "
                             "--saturation-stages: until saturation)")
    parser.add_argument("--memory", type=pathlib.Path, default=None,
                        help="memory directory (default: runs/evolve_<trajectory>_<time>)")
    parser.add_argument("--resume", type=pathlib.Path, default=None,
                        help="continue the run saved in this memory directory (its saved GA "
                             "settings, executor and seed are used; --stages may raise the "
                             "budget)")
    parser.add_argument("--list", type=pathlib.Path, default=None, metavar="DIR",
                        help="print the stages saved in a memory directory and exit")
    parser.add_argument("--engine", choices=("mjx", "c"), default=None,
                        help="physics engine (default: mjx on a GPU, c on CPU). On a GPU host, "
                             "'c' (MuJoCo on the host's cores) is the faster one for a few runs: "
                             "a stage of 16 executions took 0.72 s there against 10.0 s on MJX "
                             "(H100 host, 16 cores; benchmarks/RESULTS.md)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="executions of each path per stage with randomised physics")
    parser.add_argument("--seed", type=int, default=0, help="PRNG seed")
    parser.add_argument("--runs", type=int, default=1,
                        help="independent GA runs (seeds) evolved together in one program")
    parser.add_argument("--n-paths", type=int, default=8, help="n_p, paths per stage (even)")
    parser.add_argument("--d-min", type=float, default=GAConfig.d_min, help="d_L, m")
    parser.add_argument("--d-max", type=float, default=GAConfig.d_max, help="d_M, m")
    parser.add_argument("--saturation-eps", type=float, default=GAConfig.saturation_eps,
                        help="relative improvement below which a stage counts as saturated")
    parser.add_argument("--saturation-stages", type=int, default=0,
                        help="stop after this many saturated stages in a row (0: never)")
    parser.add_argument("--devices", type=int, default=None,
                        help="devices to split each stage's executions over (default: all JAX "
                             "sees; runs x n_paths x repeats must be divisible by it)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser.parse_args(argv)


def _executor_name(args, taught) -> str:
    if args.trajectory in TABLE_I_NAMES or args.trajectory == "toy":
        return args.trajectory
    if args.executor is not None:
        return args.executor
    meta = taught.metadata
    if "cable_group" in meta and "task" in meta:
        return f"{meta['cable_group']}_{meta['task']}"
    return "toy"


def _default_stages(name: str, n_paths: int) -> int:
    if name in PAPER_TABLE_I:
        return max(1, PAPER_TABLE_I[name][0] // n_paths)
    return TOY_STAGES


def _new_run(args):
    if args.trajectory in TABLE_I_NAMES or args.trajectory == "toy":
        taught = trajectory_path(args.trajectory)
    else:
        taught = load_path(args.trajectory)
    name = _executor_name(args, taught)
    config = GAConfig(n_paths=args.n_paths, repeats=args.repeats, d_min=args.d_min,
                      d_max=args.d_max, saturation_eps=args.saturation_eps,
                      saturation_stages=args.saturation_stages)
    executor, description = make_executor(name, args.engine)
    stages = args.stages if args.stages is not None else _default_stages(name, args.n_paths)
    runs = [dataclasses.replace(taught, name=taught.name if args.runs == 1
                                else f"{taught.name}_seed{args.seed + r}")
            for r in range(args.runs)]
    directory = args.memory or pathlib.Path("runs") / (
        f"evolve_{taught.name}_{datetime.datetime.now():%Y%m%d_%H%M%S}")
    ga = GA(executor, config, DLO, devices=args.devices)
    state = ga.init(_keys(args.seed, args.runs), runs)
    memory = Memory.create(directory, config=config, paths=runs, n_k=executor.n_k,
                           score=DLO.name, executor=description,
                           extra={"seed": args.seed, "stages": stages, "executor_name": name,
                                  "command": " ".join(sys.argv)})
    return ga, state, memory, stages


def _keys(seed: int, runs: int):
    return jax.vmap(jax.random.PRNGKey)(jax.numpy.arange(seed, seed + runs))


def _resumed_run(args):
    memory = Memory.open(args.resume)
    meta = memory.meta
    config = GAConfig(**meta["config"])
    executor, _ = make_executor(meta["executor_name"], meta["executor"].get("engine"))
    taught = memory.taught_paths()
    ga = GA(executor, config, DLO, devices=args.devices)
    like = ga.init(_keys(meta["seed"], len(taught)), taught)
    state = memory.restore(like)
    stages = args.stages if args.stages is not None else meta["stages"]
    return ga, state, memory, stages


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.list is not None:
        print(list_memory(args.list))
        return 0
    ga, state, memory, stages = _resumed_run(args) if args.resume else _new_run(args)
    done = int(jax.numpy.max(state.stage))
    print(f"memory: {memory.directory} | stage {done} of {stages or 'unbounded'} | "
          f"n_p={ga.config.n_paths} repeats={ga.config.repeats} runs={state.stage.shape[0]} | "
          f"executor {memory.meta['executor']} | n_k={ga.n_k}")
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=stages or None, initial=done, unit="stage")

    def progress(stage, m):
        if bar is not None:
            bar.update(stage - bar.n)
            bar.set_postfix(best=f"{m['best_score'].max():.4g}", I=f"{m['improvement'].max():.1f}%",
                            paths_s=f"{m['paths_per_second']:.1f}")

    try:
        state = ga.run(state, max_stages=stages or None, memory=memory, progress_fn=progress)
    except KeyboardInterrupt:
        print("\ninterrupted: writing the outputs of the last saved stage")
        if memory.latest() is None:
            return 130
        state = memory.restore(state)
    finally:
        if bar is not None:
            bar.close()
    if memory.latest() is None:
        print("no stage was run")
        return 0
    dt = getattr(getattr(ga.executor, "config", None), "control_dt", None)
    files = write_outputs(memory, state, ga.config.repeats, dt)
    memory.close()
    print((memory.directory / "summary.md").read_text())
    print("wrote " + ", ".join(str(f.name) for f in files))
    return 0


if __name__ == "__main__":
    sys.exit(main())
