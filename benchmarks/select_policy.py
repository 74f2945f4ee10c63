"""Pick one of a run's kept actors on fresh episodes (issue 5, exp. 5).

``--keep-top K`` (``train.py``, ``benchmarks/curriculum_task1.py``) keeps the actors of the K
chunks whose final-stage training windows scored best. Those windows are noisy (about 1,000
episodes over all hardware, so a few hundred each), and the best of many noisy windows is
biased upwards; Task 2's chunks also differ by more than their sampling noise (RESULTS.md:
stage-11 success varies by 0.015-0.024 between chunks, 1.6-2.6 times the binomial spread).
This script evaluates every candidate on the same fresh final-stage starts (``--episodes``
per hardware, deterministic, seed ``--seed``) and picks the one whose worst hardware is best
(ties: the higher mean over the hardware). Its success on those episodes is a selection, not
a measurement: measure the pick on other episodes (another ``--seed`` of ``evaluate.py``),
as the printed command says.

    python benchmarks/select_policy.py runs/task2/curriculum_top_policies --episodes 256 --seed 3
    python benchmarks/select_policy.py A/curriculum_best_policy A/curriculum_policy --out sel.json

Arguments are policy dirs or dirs of them (``step_<N>/`` each, as ``--keep-top`` writes), all
of one run: the env is built and the evaluation compiled once (``runs.with_policy``).

``--soup DIR`` adds one more candidate: the parameter average of the candidates' actors (a
"model soup"), written to DIR as a policy dir. The kept actors of a final stage are a few
64k-step chunks apart at the lowest learning rate, so they lie close together (RESULTS.md:
weights 2-6 % apart between two chunks); whether their average does better than each is what
the selection on fresh starts then says, as for any candidate.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

from mjxassembly import runs


def candidates(paths) -> list[Path]:
    """The policy dirs named by ``paths``: each a policy dir or a dir of them (sorted by env
    step). Raises ValueError for a path that is neither."""
    out: list[Path] = []
    for path in map(Path, paths):
        if (path / runs.POLICY_FILE).is_file():
            out.append(path)
            continue
        found = [d.parent for d in path.glob(f"*/{runs.POLICY_FILE}")]
        if not found:
            raise ValueError(f"{path}: neither a policy dir nor a dir of them")
        out += sorted(found, key=lambda d: json.loads((d / runs.POLICY_FILE).read_text())["step"])
    return out


def write_soup(policies: list[runs.Run], directory: str | Path) -> Path:
    """Write the parameter average of the actors of ``policies`` (`runs.Run` s of one run, e.g.
    from `runs.with_policy`) to ``directory`` as a policy dir, recorded as the latest one's
    env step and stage with ``soup_of`` (the env steps averaged). Returns the dir."""
    if len(policies) < 2:
        raise ValueError(f"a soup needs at least 2 policy dirs, got {len(policies)}")
    latest = max(policies, key=lambda r: r.step)
    params = jax.tree.map(lambda *leaves: jnp.mean(jnp.stack(leaves), axis=0),
                          *(r.actor_params for r in policies))
    rec = latest.record
    return runs.save_policy(directory, sac=latest.sac, args=rec["args"], task=rec["task"],
                            step=latest.step, stage=rec["stage"], insertions=rec["insertions"],
                            actor_params=params, extra={"soup_of": sorted(r.step for r in policies)})


def select(dirs, episodes: int = 256, seed: int = 3, num_envs: int = 64, engine: str | None = None,
           env_changes=None, base: runs.Run | None = None, progress=None,
           soup: str | Path | None = None) -> dict:
    """Evaluate each policy dir of ``dirs`` (one run's) at the final stage on the same starts.

    ``base``: an already loaded `runs.Run` of that run whose env (and compiled evaluation) is
    reused; default: ``load_run(dirs[0])``. ``soup``: also write the average of their actors
    there (`write_soup`) and evaluate it as the last candidate.

    Returns:
        ``{"episodes", "seed", "candidates": [{"policy_dir", "step", "score", "soup_of",
        "success": {hardware: rate}, "worst", "mean"}], "pick": index into candidates}``.
    """
    dirs = [Path(d) for d in dirs]
    if not dirs:
        raise ValueError("no policy dirs to select from")
    if base is None:
        base = runs.load_run(dirs[0], engine=engine, env_changes=env_changes)
    policies = [runs.with_policy(base, d) for d in dirs]  # all of one run, or a ValueError now
    if soup is not None:
        policies.append(runs.with_policy(base, write_soup(policies, soup)))
    rows = []
    for i, run in enumerate(policies):
        d = run.run_dir
        if progress is not None:
            progress(f"candidate {i + 1}/{len(policies)}: {d} (env step {run.step})")
        result = runs.evaluate(run, "final", episodes=episodes, num_envs=num_envs, seed=seed)
        success = {hw: r["success_rate"] for hw, r in result["hardware"].items()}
        rows.append({"policy_dir": str(d), "step": run.step, "score": run.record.get("score"),
                     "soup_of": run.record.get("soup_of"), "success": success,
                     "worst": min(success.values()),
                     "mean": sum(success.values()) / len(success)})
    pick = max(range(len(rows)), key=lambda i: (rows[i]["worst"], rows[i]["mean"]))
    return {"episodes": episodes, "seed": seed, "candidates": rows, "pick": pick}


def format_selection(result: dict) -> str:
    rows = result["candidates"]
    hardware = list(rows[0]["success"])
    lines = [f"{len(rows)} candidates, {result['episodes']} episodes per hardware, seed "
             f"{result['seed']} (the same starts for each)",
             f"{'env step':>9} {'score':>6} " + " ".join(f"{h:>12}" for h in hardware)
             + f" {'worst':>6}"]
    for i, r in enumerate(rows):
        score = "-" if r["score"] is None else f"{r['score']:.3f}"
        step = "soup" if r.get("soup_of") else r["step"]
        lines.append(f"{step:>9} {score:>6} " + " ".join(
            f"{100 * r['success'][h]:>11.1f}%" for h in hardware)
            + f" {100 * r['worst']:>5.1f}%" + ("  <- pick" if i == result["pick"] else ""))
    pick = rows[result["pick"]]
    lines.append(f"picked {pick['policy_dir']}: its rates here are a selection; measure it on "
                 f"other starts: python evaluate.py {pick['policy_dir']} --episodes 2048 "
                 f"--seed {result['seed'] + 1000}")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dirs", nargs="+", help="policy dirs, or dirs of them (one run's)")
    p.add_argument("--episodes", type=int, default=256, help="episodes per hardware (default 256)")
    p.add_argument("--num-envs", type=int, default=64, help="envs run at once (default 64)")
    p.add_argument("--seed", type=int, default=3, help="evaluation seed of the selection "
                   "(default 3; measure the pick with another)")
    p.add_argument("--engine", choices=("mjx", "c"), help="physics engine (default: by device)")
    runs.add_approach_arguments(p, evaluation=True)
    p.add_argument("--soup", metavar="DIR", help="also write the average of the candidates' "
                   "actors to DIR as a policy dir and evaluate it as one more candidate")
    p.add_argument("--out", help="also write the result as JSON here")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)

    def compute(changes):
        return select(candidates(args.dirs), args.episodes, args.seed, args.num_envs,
                      args.engine, changes, progress=lambda s: print(s, file=sys.stderr),
                      soup=args.soup)

    return runs.script_result("select_policy.py", args, compute, format_selection)


if __name__ == "__main__":
    sys.exit(main())
