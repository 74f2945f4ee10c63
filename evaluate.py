"""Evaluate a trained policy of a ``train.py`` run dir: success per hardware, with end causes
and, for collisions, what touched what (UR5e-1 ``ur1`` / its ``cup`` against ``ur2``, the
``hardware`` or the ``world``: frame, sill, table) and, for IK failures, which arm had none
(``ur1``: the policy's UR5e-1, ``ur2``: UR5e-2's scripted move).

    python evaluate.py runs/task2-20261214-1200                   # final stage, 256 episodes each
    python evaluate.py runs/task1-20261213-2210 --stage current   # the stage the run was in
    python evaluate.py RUN --stage 6 --step 300000 --stochastic --out eval.json
    python evaluate.py RUN --still-baseline    # which collisions would happen anyway?

Every hardware the stage trains gets ``--episodes`` fresh episodes from that stage's
sub-curricula (no replay of earlier stages), one per env, deterministic (tanh of the mean, as
the training's evaluations) unless ``--stochastic``. Only the actor and the curriculum state
are read from the checkpoint, so a GPU run evaluates on a CPU (the engine follows the device
unless ``--engine`` says otherwise). Pendulum runs report the mean return.

Collisions also report how far the tool was from the nearest connector in the step before
(quartiles, mm; success is within 15 mm by default). ``--still-baseline`` replays the same
starts with UR5e-1 held still: where UR5e-2's scripted move hits a still arm, the policy had
to dodge; where it does not, the policy's collisions are its own.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path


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
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", help="also write the result as JSON here")
    return p


def format_result(result: dict) -> str:
    """A plain-text table of `mjxassembly.runs.evaluate`'s result."""
    mode = "deterministic" if result["deterministic"] else "stochastic"
    head = f"{result['run_dir']} @ env step {result['step']}, {mode}"
    if "hardware" not in result:
        r = result["return"]
        return f"{head}: return {r['mean']:.1f} +- {r['std']:.1f} over {result['episodes']} episodes"
    lines = [f"{head}, stage {result['stage']}",
             f"{'hardware':<12} {'episodes':>8} {'success':>8} {'95 % CI':>13} {'length':>7}  ends"]
    for name, h in result["hardware"].items():
        lo, hi = h["success_ci95"]
        ends = ", ".join(f"{c} {v:.1%}" for c, v in h["causes"].items()) or "-"
        if h.get("collisions"):
            ends += " (" + ", ".join(f"{p} {v:.1%}" for p, v in h["collisions"].items()) + ")"
        if h.get("ik_failures"):
            ends += " [no IK: " + ", ".join(f"{a} {v:.1%}" for a, v in h["ik_failures"].items()) + "]"
        if h.get("invalid_starts"):
            ends += f"; {h['invalid_starts']} resets without a valid start left out"
        if h.get("collision_distance_mm"):
            q = h["collision_distance_mm"]
            ends += f"; collisions at {q[0]:.0f}/{q[1]:.0f}/{q[2]:.0f} mm from a connector"
        lines.append(f"{name:<12} {h['episodes']:>8} {h['success_rate']:>8.1%} "
                     f"{f'{lo:.2f}-{hi:.2f}':>13} {h['mean_length']:>7.1f}  {ends}")
        if "still_arm" in h:
            st = h["still_arm"]
            pct = lambda v: "-" if v is None else f"{v:.1%}"  # noqa: E731
            step = "" if st["median_collision_step"] is None else (
                f" (median step {st['median_collision_step']:.0f})")
            lines.append(f"{'':<12} still UR5e-1 collides in {st['collision_rate']:.1%}{step}; "
                         f"policy success there {pct(st['success_if_hit'])}, "
                         f"elsewhere {pct(st['success_otherwise'])}")
    if any(h.get("collision_distance_mm") for h in result["hardware"].values()):
        lines.append("(collision distances: quartiles 25/50/75 % of the tool's distance to the "
                     f"nearest connector in the step before; success is within "
                     f"{result['success_distance_mm']:.0f} mm)")
    return "\n".join(lines)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    logging.getLogger("absl").setLevel(logging.ERROR)  # Orbax's notes on partial reads
    from mjxassembly import runs
    from mjxassembly.memory import CheckpointError

    try:
        run = runs.load_run(args.run_dir, args.step, engine=args.engine)
        result = runs.evaluate(run, stage=args.stage, episodes=args.episodes,
                               num_envs=args.num_envs, deterministic=not args.stochastic,
                               seed=args.seed, still_baseline=args.still_baseline,
                               progress=lambda s: print(s, file=sys.stderr))
    except (CheckpointError, ValueError) as err:
        raise SystemExit(f"evaluate.py: {err}") from None
    print(format_result(result))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
