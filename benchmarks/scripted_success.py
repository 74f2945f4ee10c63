"""How often `InstallationEnv.scripted_action` alone reaches a connector, per curriculum stage.

No learning: every env of every active top task (hardware) of a stage starts from that stage's
curriculum draws and follows the scripted exploration action (``SACConfig.scripted_fraction``)
for ``--steps`` control steps, auto-resetting after each episode. Reported per stage and
hardware: episodes finished, the share that succeeded, and the failure causes. One row per
setting of ``InstallationConfig.scripted_turn`` (``--turns``), so the turn's effect is measured
on the same starts (same keys; the starts do not depend on the action).

    python benchmarks/scripted_success.py --task task1 --turns 0 0.35 --out runs/scripted_success
    python benchmarks/scripted_success.py --task task2 --turns 0 0.35 --out runs/scripted_success

Writes ``<out>/<task>.json`` and prints a Markdown table (success share per stage, one column
per turn setting). Each setting compiles its own rollout (about 20-40 s on a 2-core CPU with the
`c` engine); the rollouts then take a few seconds per stage.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mjxassembly.xla_flags import set_cpu_flags  # noqa: E402  (never imports JAX)

set_cpu_flags()

import sac_run  # noqa: E402  (imports no JAX at module level)


def measure(task_name: str, turn: float, envs: int, steps: int, engine: str | None, seed: int) -> list[dict]:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mjxassembly import curriculum as cgrls
    from mjxassembly.envs import installation_task as task
    from mjxassembly.envs.installation import InstallationConfig, InstallationEnv, ik_failure_codes

    cur = cgrls.load(task_name)
    tables = cgrls.compile_tables(cur, cgrls.CurriculumConfig(spare_stages=0))
    kw = {} if engine is None else {"engine": engine}
    env = InstallationEnv(InstallationConfig(scripted_turn=turn, **kw))
    reset = jax.jit(jax.vmap(env.reset))

    @jax.jit
    def rollout(state, keys):
        def body(s, k):
            s = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s, jax.random.split(k, envs)))
            return s, (s.done, s.metrics["success"], s.metrics["failure_cause"], s.metrics["ik_failure"])
        return jax.lax.scan(body, state, keys)[1]

    rows = []
    for st, stage in enumerate(cur.stages):
        for t, top in enumerate(cur.top_tasks):
            if not bool(tables.active[st, t]):
                continue
            t0 = time.perf_counter()
            vec = jnp.tile(tables.vectors[st, t], (envs, 1))
            state = reset(jax.random.split(jax.random.PRNGKey(seed), envs), vec)
            done, success, cause, ik = map(np.asarray, rollout(state, jax.random.split(jax.random.PRNGKey(seed + 1), steps)))
            ended = done > 0
            ik1, ik2 = ik_failure_codes(ik)
            n = int(ended.sum())
            counts = np.bincount(cause[ended].astype(int), minlength=max(task.FAILURE_NAMES) + 1)
            rows.append({
                "stage": stage.name, "hardware": top.hardware, "turn": turn, "episodes": n,
                "successes": int(success[ended].sum()),
                "success_share": float(success[ended].sum() / max(n, 1)),
                "ended": {name: int(counts[c]) for c, name in task.FAILURE_NAMES.items() if counts[c]},
                # of the no_ik ends, those where UR5e-1 (the scripted action's arm) / UR5e-2 had none
                "no_ik_arm": {"ur1": int(np.sum(ik1[ended] > 0)), "ur2": int(np.sum(ik2[ended] > 0))},
                "seconds": round(time.perf_counter() - t0, 1),
            })
            r = rows[-1]
            print(f"turn {turn:g} stage {r['stage']} {r['hardware']}: {r['successes']}/{n} "
                  f"({r['success_share']:.0%}) failures {r['ended']}"
                  + (f", no IK by arm {r['no_ik_arm']}" if r["ended"].get("no_ik") else ""), flush=True)
    return rows


def table(rows: list[dict], turns) -> str:
    keys = list(dict.fromkeys((r["stage"], r["hardware"]) for r in rows))
    by = {(r["stage"], r["hardware"], r["turn"]): r for r in rows}
    lines = ["| stage | hardware | " + " | ".join(f"turn {t:g} rad" for t in turns) + " |",
             "| --- | --- |" + " ---: |" * len(turns)]
    for stage, hw in keys:
        cells = []
        for t in turns:
            r = by.get((stage, hw, t))
            cells.append("-" if r is None else f"{r['success_share']:.0%} of {r['episodes']}")
        lines.append(f"| {stage} | {hw} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", choices=("task1", "task2"), default="task1")
    p.add_argument("--turns", type=float, nargs="+", default=[0.0, 0.35],
                   help="InstallationConfig.scripted_turn values (rad; 0 = no turn)")
    p.add_argument("--envs", type=int, default=16, help="envs per stage and hardware")
    p.add_argument("--steps", type=int, default=300, help="control steps per stage and hardware")
    p.add_argument("--engine", choices=("mjx", "c"), default=None, help="physics engine (default: by device)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/scripted_success", help="output dir")
    args = p.parse_args(argv)
    if args.envs < 1 or args.steps < 1:
        p.error("--envs and --steps must be positive")
    if any(not 0.0 <= t <= math.pi for t in args.turns):
        p.error(f"--turns must lie in [0, pi], got {args.turns}")
    rows = [r for turn in args.turns for r in measure(args.task, turn, args.envs, args.steps, args.engine, args.seed)]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{args.task}.json"
    path.write_text(json.dumps({
        "benchmark": "scripted_success", "date": time.strftime("%Y-%m-%d"), "task": args.task,
        "device": sac_run.device_name(), "envs": args.envs, "steps": args.steps, "seed": args.seed, "rows": rows}, indent=2))
    print(table(rows, args.turns))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
