"""How often `InstallationEnv.scripted_action` alone reaches a connector, per curriculum stage.

No learning: every env of every active top task (hardware) of a stage starts from that stage's
curriculum draws and follows the scripted exploration action (``SACConfig.scripted_fraction``)
for ``--steps`` control steps, auto-resetting after each episode. Reported per stage and
hardware: episodes finished, the share that succeeded, and the failure causes. One column per
setting of ``InstallationConfig.scripted_turn`` (``--turns``) and of UR5e-1's base setback
(``--ur1-setbacks``, `InstallationConfig.ur1_setback`), so their effect is measured on the same
keys (the starts do not depend on the action; a setback changes which draws are valid).
``--seeds`` repeats each stage with other keys and sums the episodes.

    python benchmarks/scripted_success.py --task task1 --turns 0 0.35 --out runs/scripted_success
    python benchmarks/scripted_success.py --task task2 --turns 0 0.35 --out runs/scripted_success
    python benchmarks/scripted_success.py --task task1 --turns 0.35 --stages 8 --envs 32 \
        --seeds 0 2 --ur1-setbacks 0 0.05 0.1 0.15 0.2 --out runs/setback   # the elbow fold

Writes ``<out>/<task>.json`` and prints two Markdown tables (success share, and the share of
episodes that ended without IK, per stage). Each setting compiles its own rollout (about 20-40 s
on a 2-core CPU with the `c` engine); the rollouts then take a few seconds per stage.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mjxassembly.xla_flags import set_cpu_flags  # noqa: E402  (never imports JAX)

set_cpu_flags()

import sac_run  # noqa: E402  (imports no JAX at module level)


def measure(task_name: str, turn: float, envs: int, steps: int, engine: str | None, seeds,
            ur1_setback: float = 0.0, stages=None) -> list[dict]:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mjxassembly import curriculum as cgrls
    from mjxassembly.envs import installation_task as task
    from mjxassembly.envs.installation import InstallationConfig, InstallationEnv, ik_failure_codes

    cur = cgrls.load(task_name)
    if stages is not None and max(stages) > len(cur.stages):
        raise SystemExit(f"--stages: {task_name} has stages 1-{len(cur.stages)}, got {stages}")
    tables = cgrls.compile_tables(cur, cgrls.CurriculumConfig(spare_stages=0))
    kw = {} if engine is None else {"engine": engine}
    env = InstallationEnv(InstallationConfig(scripted_turn=turn, ur1_setback=ur1_setback, **kw))
    reset = jax.jit(jax.vmap(env.reset))

    @jax.jit
    def rollout(state, keys):
        def body(s, k):
            s = jax.vmap(env.step)(s, jax.vmap(env.scripted_action)(s, jax.random.split(k, envs)))
            return s, (s.done, s.metrics["success"], s.metrics["failure_cause"], s.metrics["ik_failure"])
        return jax.lax.scan(body, state, keys)[1]

    def run_one(stage_name, hardware, vector, seed):
        t0 = time.perf_counter()
        state = reset(jax.random.split(jax.random.PRNGKey(seed), envs), jnp.tile(vector, (envs, 1)))
        keys = jax.random.split(jax.random.PRNGKey(seed + 1), steps)
        done, success, cause, ik = map(np.asarray, rollout(state, keys))
        ended = done > 0
        ik1, ik2 = ik_failure_codes(ik)
        n = int(ended.sum())
        counts = np.bincount(cause[ended].astype(int), minlength=max(task.FAILURE_NAMES) + 1)
        return {
            "stage": stage_name, "hardware": hardware, "turn": turn, "ur1_setback": ur1_setback,
            "seed": seed, "episodes": n, "successes": int(success[ended].sum()),
            "success_share": float(success[ended].sum() / max(n, 1)),
            "ended": {name: int(counts[c]) for c, name in task.FAILURE_NAMES.items() if counts[c]},
            # of the no_ik ends, those where UR5e-1 (the scripted action's arm) / UR5e-2 had none
            "no_ik_arm": {"ur1": int(np.sum(ik1[ended] > 0)), "ur2": int(np.sum(ik2[ended] > 0))},
            "seconds": round(time.perf_counter() - t0, 1),
        }

    rows = []
    for st, stage in enumerate(cur.stages):
        if stages is not None and st + 1 not in stages:
            continue
        active = [(t, top) for t, top in enumerate(cur.top_tasks) if bool(tables.active[st, t])]
        for (t, top), seed in itertools.product(active, seeds):
            r = run_one(stage.name, top.hardware, tables.vectors[st, t], seed)
            rows.append(r)
            print(f"setback {ur1_setback:g} turn {turn:g} seed {seed} stage {r['stage']} "
                  f"{r['hardware']}: {r['successes']}/{r['episodes']} ({r['success_share']:.0%}) "
                  f"failures {r['ended']}"
                  + (f", no IK by arm {r['no_ik_arm']}" if r["ended"].get("no_ik") else ""), flush=True)
    return rows


def table(rows: list[dict], columns, value) -> str:
    """Markdown table: one row per (stage, hardware), one column per (turn, setback), seeds
    summed; ``value(successes, no_ik, episodes)`` formats a cell."""
    keys = list(dict.fromkeys((r["stage"], r["hardware"]) for r in rows))
    sums: dict = {}
    for r in rows:
        k = (r["stage"], r["hardware"], r["turn"], r["ur1_setback"])
        s, f, n = sums.get(k, (0, 0, 0))
        sums[k] = (s + r["successes"], f + r["ended"].get("no_ik", 0), n + r["episodes"])
    head = [f"turn {t:g} rad" + (f", setback {b:g} m" if b else "") for t, b in columns]
    lines = ["| stage | hardware | " + " | ".join(head) + " |",
             "| --- | --- |" + " ---: |" * len(columns)]
    for stage, hw in keys:
        cells = ["-" if (stage, hw, t, b) not in sums else value(*sums[(stage, hw, t, b)])
                 for t, b in columns]
        lines.append(f"| {stage} | {hw} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", choices=("task1", "task2"), default="task1")
    p.add_argument("--turns", type=float, nargs="+", default=[0.0, 0.35],
                   help="InstallationConfig.scripted_turn values (rad; 0 = no turn)")
    p.add_argument("--ur1-setbacks", type=float, nargs="+", default=[0.0],
                   help="InstallationConfig.ur1_setback values (m; 0 = the thesis's station)")
    p.add_argument("--stages", type=int, nargs="+", help="stage numbers (1-based; default: all)")
    p.add_argument("--envs", type=int, default=16, help="envs per stage and hardware")
    p.add_argument("--steps", type=int, default=300, help="control steps per stage and hardware")
    p.add_argument("--engine", choices=("mjx", "c"), default=None, help="physics engine (default: by device)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0],
                   help="reset keys (each seed s: starts from key s, actions from key s + 1)")
    p.add_argument("--out", default="runs/scripted_success", help="output dir")
    args = p.parse_args(argv)
    if args.envs < 1 or args.steps < 1:
        p.error("--envs and --steps must be positive")
    if any(not 0.0 <= t <= math.pi for t in args.turns):
        p.error(f"--turns must lie in [0, pi], got {args.turns}")
    from mjxassembly.scene import UR1_SETBACK_MAX

    if any(not 0.0 <= b <= UR1_SETBACK_MAX for b in args.ur1_setbacks):
        p.error(f"--ur1-setbacks must lie in [0, {UR1_SETBACK_MAX:g}] m, got {args.ur1_setbacks}")
    if args.stages is not None and min(args.stages) < 1:
        p.error(f"--stages are 1-based stage numbers, got {args.stages}")
    columns = [(t, b) for b in args.ur1_setbacks for t in args.turns]
    rows = [r for t, b in columns
            for r in measure(args.task, t, args.envs, args.steps, args.engine, args.seeds, b, args.stages)]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{args.task}.json"
    path.write_text(json.dumps({
        "benchmark": "scripted_success", "date": time.strftime("%Y-%m-%d"), "task": args.task,
        "device": sac_run.device_name(), "envs": args.envs, "steps": args.steps, "seeds": args.seeds,
        "rows": rows}, indent=2))
    print("success share (seeds summed):")
    print(table(rows, columns, lambda s, f, n: f"{s / max(n, 1):.0%} of {n}"))
    print("ended without IK:")
    print(table(rows, columns, lambda s, f, n: f"{f} of {n} ({f / max(n, 1):.1%})"))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
