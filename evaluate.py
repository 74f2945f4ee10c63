"""Evaluate a trained policy of a ``train.py`` run dir: success per hardware, with end causes
and, for collisions, what touched what (UR5e-1 ``ur1`` / its ``cup`` against ``ur2``, the
``hardware`` or the ``world``: frame, sill, table) and, for IK failures, which arm had none
(``ur1``: the policy's UR5e-1, ``ur2``: UR5e-2's scripted move).

    python evaluate.py runs/task2-20261214-1200                   # final stage, 256 episodes each
    python evaluate.py runs/task1-20261213-2210 --stage current   # the stage the run was in
    python evaluate.py RUN --stage 6 --step 300000 --stochastic --out eval.json
    python evaluate.py RUN --still-baseline    # which collisions would happen anyway?
    python evaluate.py RUN --approach-speed-limit 0.025 --approach-angular-limit 0.2  # slowed near the hardware

Every hardware the stage trains gets ``--episodes`` fresh episodes from that stage's
sub-curricula (no replay of earlier stages), one per env, deterministic (tanh of the mean, as
the training's evaluations) unless ``--stochastic``. Only the actor and the curriculum state
are read from the checkpoint, so a GPU run evaluates on a CPU (the engine follows the device
unless ``--engine`` says otherwise). Pendulum runs report the mean return.

Collisions also report how far the tool was from the nearest connector in the step before
(quartiles, mm; success is within 15 mm by default). Where the starts differ, the success is
also split by the target screw point and by whether UR5e-2 moves. ``--still-baseline``
replays the same starts with UR5e-1 held still: where UR5e-2's scripted move hits a still
arm, the policy had to dodge; where it does not, the policy's collisions are its own.
"""

from __future__ import annotations

import argparse
import logging
import sys

from mjxassembly import runs
from mjxassembly.runs import format_evaluation as format_result


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", help="a train.py run dir (config.json + checkpoints/)")
    p.add_argument("--step", type=int, help="checkpoint env step (default: the newest)")
    p.add_argument("--stage", default="final",
                   help="curriculum stage: a name (e.g. 8, 5.5), 'current' (the run's at the "
                        "checkpoint) or 'final' (default)")
    p.add_argument("--episodes", type=int, default=256, help="episodes per hardware (default 256)")
    p.add_argument("--num-envs", type=int, default=64, help="envs run at once (default 64)")
    p.add_argument("--stochastic", action="store_true",
                   help="sample actions from the policy instead of its mean")
    p.add_argument("--engine", choices=("mjx", "c"), help="physics engine (default: the run's, "
                   "or by device)")
    p.add_argument("--still-baseline", action="store_true",
                   help="also run the same starts with UR5e-1 held still (zero actions)")
    runs.add_approach_arguments(p, evaluation=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="also write the result as JSON here")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("absl").setLevel(logging.ERROR)  # Orbax's notes on partial reads

    def compute(changes):
        run = runs.load_run(args.run_dir, args.step, engine=args.engine, env_changes=changes)
        return runs.evaluate(run, stage=args.stage, episodes=args.episodes,
                             num_envs=args.num_envs, deterministic=not args.stochastic,
                             seed=args.seed, still_baseline=args.still_baseline,
                             progress=lambda s: print(s, file=sys.stderr))

    return runs.script_result("evaluate.py", args, compute, format_result)


if __name__ == "__main__":
    sys.exit(main())
