"""Installation env throughput against raw physics (issue 3 benchmark).

For each engine and batch size this times, after a warm-up run of the compiled programs:

* ``env``: ``lax.scan`` of ``jax.vmap(InstallationEnv.step)`` with uniform random actions -- the
  whole control step: velocity IK of both arms, ``substeps`` physics steps, observation,
  reward, done logic and the draw-ahead auto-reset (``ik_iterations_per_step`` IK iterations
  of the draw in progress and one physics forward pass per step);
* ``physics``: ``lax.scan`` of ``jax.vmap(physics.Model.step)`` with the same ``substeps`` and
  a constant control, from the env's own reset states;
* ``replay`` (``--replay``): the env's own physics alone -- ``InstallationEnv._step_physics``
  (the substeps and the draw check) on the inputs a recorded rollout gave it at each step
  (state, joint targets, draws; the same random actions as the timed env run). Reset states
  with a held control rest without contacts, so the ``physics`` baseline never runs MJX's
  constraint solver, which a batch of running envs does whenever one of them touches
  something (a vmapped solver loops as long as its worst env). ``env / replay`` is the cost of
  the task logic alone.

and reports control steps/s of each, physics steps/s (x substeps), ``env / physics`` (the
issue's target: >= 70 %), ``env / replay`` with ``--replay`` and the compile time (``jit(...).lower(...).compile()``) of the
three programs of a row: ``jit(vmap(reset))``, the env scan and the physics scan. All rows'
programs are lowered first and compiled by ``--compile-threads`` threads at once (XLA compiles
outside the GIL, so on a many-core host the rows' compiles overlap; per-program compile times
then include the contention); then the rows run one after another.

    python benchmarks/env_throughput.py --engines c --batches 16 64 --steps 50
    python benchmarks/env_throughput.py --engines mjx --batches 1024 16384 --compile-threads 6 --out env.json
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import platform
import sys
import time

# CPU-backend flags as in tests/conftest.py: XLA:CPU's fusion emitters make MJX compile and run
# time grow steeply with the kinematic-chain depth, and the multi-threaded Eigen Cholesky was
# seen to deadlock vmapped MJX on 2 cores. Set before JAX starts; the GPU backend ignores them.
from mjxassembly.xla_flags import set_cpu_flags  # noqa: E402  (never imports JAX)

set_cpu_flags()

import jax  # noqa: E402  (after XLA_FLAGS)
import jax.numpy as jnp  # noqa: E402


def _time(fn, *args, repeats):
    jax.block_until_ready(fn(*args))  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def lower_row(env, batch: int, steps: int, substeps: int, replay: bool = False) -> dict:
    """The programs of one row, lowered (not compiled) for ``batch`` envs: three, and with
    ``replay`` a recording rollout and the replay of its physics."""
    keys = jax.ShapeDtypeStruct((batch, 2), jnp.uint32)
    reset = jax.jit(jax.vmap(env.reset))
    state = jax.eval_shape(reset, keys)

    def env_run(state, key):
        def body(s, k):
            a = jax.random.uniform(k, (batch, 6), minval=-1.0, maxval=1.0)
            s = jax.vmap(env.step)(s, a)
            return s, s.done.sum()
        s, dones = jax.lax.scan(body, state, jax.random.split(key, steps))
        return s.obs, dones.sum()

    model = env.physics

    def physics_run(data):
        def body(d, _):
            return jax.vmap(lambda x: model.step(x, x.ctrl, substeps))(d), None
        d, _ = jax.lax.scan(body, data, None, length=steps)
        return d.qpos

    key = jax.ShapeDtypeStruct((2,), jnp.uint32)
    programs = {
        "reset": reset.lower(keys),
        "env": jax.jit(env_run).lower(state, key),
        "physics": jax.jit(physics_run).lower(state.data),
    }
    if replay:
        def record_run(state, key):
            # env_run's actions (same keys), and what each step handed its physics
            def body(s, k):
                a = jax.random.uniform(k, (batch, 6), minval=-1.0, maxval=1.0)  # in range: no clip
                ctl = jax.vmap(env._controls)(s, a)
                inputs = (s.data, jax.vmap(env._ctrl)(ctl.q_cmd), ctl.draws)
                return jax.vmap(env.step)(s, a), inputs
            return jax.lax.scan(body, state, jax.random.split(key, steps))[1]

        def replay_run(inputs):
            def body(total, x):
                data, draws_data = jax.vmap(env._step_physics)(*x)
                # every output in the sum, so XLA keeps all of the physics
                leaves = jax.tree.leaves((data, draws_data))
                return total + sum(jnp.sum(leaf.astype(jnp.float32)) for leaf in leaves), None
            return jax.lax.scan(body, jnp.zeros(()), inputs)[0]

        programs["record"] = jax.jit(record_run).lower(state, key)
        recorded = jax.eval_shape(record_run, state, key)
        programs["replay"] = jax.jit(replay_run).lower(recorded)
    return programs


def _compile(lowered):
    t0 = time.perf_counter()
    compiled = lowered.compile()
    return compiled, time.perf_counter() - t0


def run_row(compiled: dict, engine: str, batch: int, steps: int, substeps: int, repeats: int,
            seed: int = 0) -> dict:
    keys = jax.random.split(jax.random.PRNGKey(seed), batch)
    t0 = time.perf_counter()
    state = compiled["reset"](keys)
    jax.block_until_ready(state.obs)
    reset_s = time.perf_counter() - t0
    t_env = _time(compiled["env"], state, jax.random.PRNGKey(seed + 1), repeats=repeats)
    t_phys = _time(compiled["physics"], state.data, repeats=repeats)
    env_sps = batch * steps / t_env
    phys_sps = batch * steps / t_phys
    replay = {}
    if "replay" in compiled:
        recorded = compiled["record"](state, jax.random.PRNGKey(seed + 1))
        replay_sps = batch * steps / _time(compiled["replay"], recorded, repeats=repeats)
        del recorded
        replay = {"replay_control_steps_per_s": replay_sps, "env_over_replay": env_sps / replay_sps}
    return {
        "engine": engine,
        "batch": batch,
        "steps": steps,
        "substeps": substeps,
        "env_control_steps_per_s": env_sps,
        "physics_control_steps_per_s": phys_sps,
        "physics_steps_per_s": phys_sps * substeps,
        "env_over_physics": env_sps / phys_sps,
        **replay,
        "first_reset_s": reset_s,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--engines", nargs="+", default=["c"], choices=["c", "mjx"])
    parser.add_argument("--batches", nargs="+", type=int, default=[16, 64])
    parser.add_argument("--steps", type=int, default=50, help="control steps per timed scan")
    parser.add_argument("--substeps", type=int, default=16, help="physics steps per control step")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs (best is kept)")
    parser.add_argument("--compile-threads", type=int, default=1,
                        help="programs compiled at once (3 per row)")
    parser.add_argument("--replay", action="store_true",
                        help="also time the env's own physics replayed on a recorded rollout's inputs "
                             "(two more programs per row)")
    parser.add_argument("--out", help="write the rows as JSON here")
    args = parser.parse_args(argv)
    if args.compile_threads < 1:
        parser.error("--compile-threads must be >= 1")

    from mjxassembly.envs.installation import InstallationConfig, InstallationEnv

    t_start = time.perf_counter()
    rows_spec = [(e, b) for e in args.engines for b in args.batches]
    envs = {e: InstallationEnv(InstallationConfig(engine=e, substeps=args.substeps)) for e in args.engines}
    lowered = {}
    lower_s = {}
    for e, b in rows_spec:
        t0 = time.perf_counter()
        lowered[e, b] = lower_row(envs[e], b, args.steps, args.substeps, args.replay)
        lower_s[e, b] = time.perf_counter() - t0
    jobs = [(row, name) for row in rows_spec for name in lowered[row]]
    with concurrent.futures.ThreadPoolExecutor(args.compile_threads) as pool:
        results = list(pool.map(lambda job: _compile(lowered[job[0]][job[1]]), jobs))
    compiled = {row: {} for row in rows_spec}
    compile_s = {row: {} for row in rows_spec}
    for (row, name), (fn, seconds) in zip(jobs, results):
        compiled[row][name] = fn
        compile_s[row][name] = seconds
    print(f"lowered and compiled {len(jobs)} programs in {time.perf_counter() - t_start:.1f} s "
          f"({args.compile_threads} compile threads)", flush=True)

    rows = []
    print(f"{'engine':6} {'batch':>7} {'env ctrl/s':>12} {'phys ctrl/s':>12} {'phys steps/s':>13} "
          f"{'env/phys':>9} {'lower s':>8} {'compile s: env':>15} {'phys':>6} {'reset':>6}")
    for e, b in rows_spec:
        row = run_row(compiled[e, b], e, b, args.steps, args.substeps, args.repeats)
        row["lower_s"] = lower_s[e, b]
        row["compile_s"] = compile_s[e, b]
        rows.append(row)
        c = row["compile_s"]
        print(f"{e:6} {b:7d} {row['env_control_steps_per_s']:12.0f} "
              f"{row['physics_control_steps_per_s']:12.0f} {row['physics_steps_per_s']:13.0f} "
              f"{100 * row['env_over_physics']:8.1f}% {row['lower_s']:8.1f} {c['env']:15.1f} "
              f"{c['physics']:6.1f} {c['reset']:6.1f}", flush=True)
        if "env_over_replay" in row:
            print(f"{'':6} {'':7} replay of the env's own physics: {row['replay_control_steps_per_s']:.0f} "
                  f"ctrl/s, env/replay {100 * row['env_over_replay']:.1f}% "
                  f"(compile record {c['record']:.1f} s, replay {c['replay']:.1f} s)", flush=True)
    print(f"total {time.perf_counter() - t_start:.1f} s")
    if args.out:
        meta = {
            "command": " ".join(sys.argv),
            "date": time.strftime("%Y-%m-%d"),
            "device": str(jax.devices()[0]),
            "backend": jax.default_backend(),
            "jax": jax.__version__,
            "host": platform.node(),
            "compile_threads": args.compile_threads,
        }
        with open(args.out, "w") as f:
            json.dump({"meta": meta, "rows": rows}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
