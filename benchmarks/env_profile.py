"""Where the installation env's control step spends its time and its compile time (issue 3).

Each part of ``InstallationEnv.step`` is jitted on its own under ``jax.vmap`` at one batch size
and reported with its lower and compile time (``jax.jit(f).lower(...).compile()``), the size
of its StableHLO module (lines, a proxy for the XLA graph) and its run time (best of
``--repeats`` calls after a warm-up):

* ``step``: the whole control step; ``reset``: ``env.reset`` (``reset_candidates`` draws with
  the full IK loop each);
* ``physics_step``: ``model.step`` with ``substeps`` (the raw physics of a step);
* ``physics_with_draws``: the step's physics loop, ``substeps`` substeps of the running env
  plus one per draw in progress (its collision check);
* ``physics_forward``: ``model.reset`` (one forward pass, as a reset checks a draw);
* ``draw_ik``: the IK iterations of the draws in progress of one step, ``fresh_draw``: the
  sampling of fresh draws from the curriculum (no IK);
* ``candidate_full_ik``: one draw with the whole ``ik_iterations`` loop and its forward pass
  (what a reset does per candidate);
* ``observe``: one observation (Table 3-3); ``velocity_ik``: the velocity IK of both arms.

The parts use the env's private methods, so this script follows the env's structure.

``--trace DIR`` also records a device profile (``jax.profiler``, with a Perfetto JSON) of
``--repeats`` calls of the whole step (or of each of ``--trace-parts``, into ``DIR/<part>``)
and splits its kernel time by the step's named scopes
(``mjxassembly.envs.installation.STEP_SCOPES``, the step's ``jax.named_scope`` blocks; the
split is ``benchmarks/trace_split.py``). Reported per call: wall ms, kernel ms and kernel
launches per scope, and the wall time no kernel covers (launch gaps, host syncs of loop
conditions) -- the part of the step that no isolated part shows. The step's program is
compiled once for both.

    python benchmarks/env_profile.py --engine mjx --batch 4
    python benchmarks/env_profile.py --engine mjx --batch 1024 --only step physics_step draw_ik
    python benchmarks/env_profile.py --engine mjx --batch 16384 --only step --trace /tmp/trace
    python benchmarks/env_profile.py --engine mjx --batch 16384 --only step physics_step \
        --trace /tmp/trace --trace-parts step physics_step
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time

# CPU-backend flags as in tests/conftest.py (see benchmarks/env_throughput.py).
from mjxassembly.xla_flags import set_cpu_flags  # noqa: E402  (never imports JAX)

set_cpu_flags()

import jax  # noqa: E402  (after XLA_FLAGS)
import jax.numpy as jnp  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import trace_split  # noqa: E402  (benchmarks/trace_split.py)

from mjxassembly.envs.installation import STEP_SCOPES  # noqa: E402

PARTS = ("step", "reset", "physics_step", "physics_with_draws", "physics_forward", "draw_ik",
         "fresh_draw", "candidate_full_ik", "observe", "velocity_ik")


def measure(fn, args, repeats):
    """``(lower s, compile s, StableHLO lines, best run s, compiled)`` of ``jit(fn)(*args)``."""
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    t1 = time.perf_counter()
    lines = lowered.as_text().count("\n")
    compiled = lowered.compile()
    t2 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - t)
    return t1 - t0, t2 - t1, lines, best, compiled


def trace_step(compiled, fn_args, repeats: int, out_dir: str) -> dict:
    """Profile ``repeats`` calls of the warmed-up ``compiled(*fn_args)`` into ``out_dir`` and
    split them by `STEP_SCOPES` (`trace_split.split`)."""
    with trace_split.trace(out_dir):
        t0 = time.perf_counter()
        for _ in range(repeats):
            jax.block_until_ready(compiled(*fn_args))
        wall = time.perf_counter() - t0
    return trace_split.split(out_dir, compiled.as_text(), STEP_SCOPES, repeats, wall)


def parts(env, state, keys):
    """``{name: (function, args)}`` of every part, batched over ``state``'s leading axis."""
    from mjxassembly import kinematics

    cfg, model = env.config, env.physics
    curricula = state.info["curriculum"]
    actions = jax.random.uniform(jax.random.PRNGKey(1), (keys.shape[0], 6), minval=-1.0, maxval=1.0)

    def velocity_ik(s):
        twists = jnp.full((2, 6), 0.05)
        return jax.vmap(functools.partial(kinematics.velocity_ik, config=env._ik_step))(
            env._chains_step, s.task.episode.q_cmd.reshape(2, 6), twists)[0]

    return {
        "step": (jax.vmap(env.step), (state, actions)),
        "reset": (jax.vmap(env.reset), (keys, curricula)),
        "physics_step": (jax.vmap(lambda d: model.step(d, d.ctrl, cfg.substeps)), (state.data,)),
        "physics_forward": (jax.vmap(lambda d: model.reset(
            d.qpos, ctrl=d.ctrl, mocap_pos=d.mocap_pos, mocap_quat=d.mocap_quat)), (state.data,)),
        "physics_with_draws": (jax.vmap(lambda d, draws: env._physics_with_draws(
            d, d.ctrl, env._unforwarded(draws, d))), (state.data, state.task.draws)),
        "draw_ik": (jax.vmap(jax.vmap(env._advance)), (state.task.draws,)),
        "fresh_draw": (jax.vmap(env._fresh_draws), (keys, curricula)),
        "candidate_full_ik": (jax.vmap(env._candidate), (keys, curricula)),
        "observe": (jax.vmap(env.observe), (state.data, state.task.episode, keys)),
        "velocity_ik": (jax.vmap(velocity_ik), (state,)),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--engine", default="mjx", choices=["c", "mjx"])
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--only", nargs="+", choices=PARTS, help="parts to measure (default: all)")
    parser.add_argument("--out", help="write the rows as JSON here")
    parser.add_argument("--trace", metavar="DIR",
                        help="also profile the --trace-parts into DIR/<part> and split them by named scope")
    parser.add_argument("--trace-parts", nargs="+", choices=PARTS, default=["step"],
                        help="parts to profile with --trace (default: the whole step)")
    args = parser.parse_args(argv)

    from mjxassembly.envs.installation import InstallationConfig, InstallationEnv

    env = InstallationEnv(InstallationConfig(engine=args.engine))
    keys = jax.random.split(jax.random.PRNGKey(0), args.batch)
    state = jax.jit(jax.vmap(env.reset))(keys)
    rows, compiled = [], {}
    print(f"{'part':18} {'lower s':>8} {'compile s':>10} {'HLO lines':>10} {'run ms':>9}")
    programs = parts(env, state, keys)
    for name, (fn, fn_args) in programs.items():
        if args.only and name not in args.only:
            continue
        lower_s, compile_s, lines, run_s, compiled[name] = measure(fn, fn_args, args.repeats)
        rows.append({"part": name, "lower_s": lower_s, "compile_s": compile_s,
                     "stablehlo_lines": lines, "run_ms": 1e3 * run_s})
        print(f"{name:18} {lower_s:8.2f} {compile_s:10.2f} {lines:10d} {1e3 * run_s:9.2f}", flush=True)
    traced = {}
    for part in (args.trace_parts if args.trace else []):
        fn, fn_args = programs[part]
        if part not in compiled:
            compiled[part] = jax.jit(fn).lower(*fn_args).compile()
            jax.block_until_ready(compiled[part](*fn_args))
        t = traced[part] = trace_step(compiled[part], fn_args, args.repeats, os.path.join(args.trace, part))
        print(f"\n{part} trace ({t['calls']} calls): wall {t['wall_ms']:.2f} ms, kernels "
              f"{t['kernel_ms']:.2f} ms, not covered by a kernel {t['uncovered_ms']:.2f} ms per call")
        dev = t["device"]
        if dev is not None:  # a GPU trace: everything its streams ran, named or not
            print(trace_split.describe_device(dev))
        print(f"{'scope':14} {'kernel ms':>10} {'launches':>9}")
        for name, row in t["scopes"].items():
            ops = ", ".join(f"{op} {ms:.2f}" for op, ms in row["top_ops"][:4])
            print(f"{name:14} {row['kernel_ms']:10.2f} {row['launches']:9.0f}  {ops}")
        print("kernel ms by launches per call (substeps: once per substep; 1: the step's own logic)")
        print("  " + ", ".join(f"{r['launches_per_call']:g}x: {r['kernel_ms']:.2f} ({r['ops']} ops)"
                               for r in t["repeats"][:10]))
    if args.out:
        meta = {"command": " ".join(sys.argv), "date": time.strftime("%Y-%m-%d"),
                "device": str(jax.devices()[0]), "jax": jax.__version__, "engine": args.engine,
                "batch": args.batch}
        with open(args.out, "w") as f:
            json.dump({"meta": meta, "rows": rows, "trace": traced or None}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
