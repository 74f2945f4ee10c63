"""The steps that end a trained policy's episodes in a cup crash (issue 5, exp. 5's operator).

A cup crash is the suction cup touching the hardware faster than ``crash_speed`` (0.05 m/s,
the tool speed over the control step, `InstallationConfig.crash_speed`). `evaluate.py` counts
them and gives the distance they happen at (``cup_crash_distance_mm``); this script looks at
each one: the env step it came at, the tool's distance to the nearest connector, its speed and
the speed's component along that connector's outward axis (negative: into the face), the
speed the policy asked for (linear, m/s, and angular, rad/s, before any cap), and the tool's
speeds over the five steps before. ``--approach-speed-limit`` / ``--approach-angular-limit``
replay the same starts under the caps (`runs.load_run`'s ``env_changes``), as `evaluate.py`
does.

    python benchmarks/crash_steps.py runs/t2/curriculum_best_policy            # operator, 256 episodes
    python benchmarks/crash_steps.py DIR --approach-speed-limit 0.025 --approach-angular-limit 0.2

One episode per env from the final stage's starts for ``--hardware``, deterministic, in one
jitted scan of ``episode_length`` steps; the starts of ``--seed`` are those of one
`runs.evaluate` round of that many envs with ``jax.random.PRNGKey(seed)``. Every step runs the env's physics twice (once inside
`InstallationEnv.step`, once to read the state before its auto-reset replaces it), so it is a
diagnostic, not a throughput measurement.
"""

from __future__ import annotations

import argparse
import sys

import jax
import jax.numpy as jnp
import numpy as np

from mjxassembly import runs

HISTORY = 5
"""Steps before the crash whose tool speeds are reported."""


def _rollout_fn(run: runs.Run, episodes: int, action_fn):
    env, geo, cfg = run.env, run.env._geo, run.env.config
    if action_fn is None:  # the run's actor, deterministic
        policy = runs._inference(run.sac, env)
        action_fn = lambda params, state, key: policy(params, state.obs)  # noqa: E731

    def one(params, state, key):
        action = jnp.clip(action_fn(params, state, key), -1.0, 1.0)
        ep = state.task.episode
        ctl = env._controls(state, action)
        data, _ = env._step_physics(state.data, env._ctrl(ctl.q_cmd), ctl.draws)
        conn, dist = env.connector_distances(data, ep)
        m = jnp.argmin(dist)
        outward = data.site_xmat[conn[m]][:, 2]
        displacement = data.site_xpos[geo.tool_site] - ep.tool_pos
        nxt = env.step(state, action)
        return nxt, {
            "speed": jnp.linalg.norm(displacement) / env.dt,
            "normal_speed": displacement @ outward / env.dt,
            "asked_speed": jnp.linalg.norm(action[:3]) * cfg.max_linear_speed,
            "asked_turn": jnp.linalg.norm(action[3:]) * cfg.max_angular_speed,
            "distance": dist[m],
            "cause": nxt.metrics["failure_cause"],
            "done": nxt.done,
        }

    @jax.jit
    def fn(params, key, vector):
        state, key_run = runs.round_starts(env, key, episodes, vector)  # evaluate's starts

        def body(s, k):
            return jax.vmap(one, in_axes=(None, 0, 0))(params, s, jax.random.split(k, episodes))

        return jax.lax.scan(body, state, jax.random.split(key_run, run.sac.episode_length))[1]

    return fn


def crash_steps(run: runs.Run, hardware: str = "operator", episodes: int = 256,
                seed: int = 5, action_fn=None) -> dict:
    """Every cup crash of ``episodes`` final-stage episodes of ``hardware`` (one per env).

    ``action_fn(actor_params, state, key) -> [6]`` acts for one env (None: the run's actor,
    deterministic; e.g. the env's ``scripted_action`` to look at the exploration's crashes).

    Returns ``{"hardware", "episodes", "ends": {"success" | cause name: episodes}, "crashes":
    [{"env", "step", "distance_mm", "speed", "normal_speed", "asked_speed", "asked_turn",
    "speeds_before"}], "into_face_faster"}``:
    speeds in m/s (``asked_turn`` rad/s; ``speeds_before`` the last `HISTORY` steps' tool
    speeds, oldest first), ``into_face_faster`` the number of crashes whose speed into the
    nearest connector's face (``-normal_speed``) exceeds ``crash_speed``.
    """
    from mjxassembly.envs.installation_task import FAILURE_NAMES, FailureCause

    vectors = runs.stage_vectors(run, "final")
    if hardware not in vectors:
        raise ValueError(f"hardware {hardware!r} is not trained in the final stage; "
                         f"choose from {sorted(vectors)}")
    out = jax.device_get(_rollout_fn(run, episodes, action_fn)(
        run.actor_params, jax.random.PRNGKey(seed), vectors[hardware]))
    done = np.asarray(out["done"]) > 0
    ended = done.any(axis=0)
    first = np.argmax(done, axis=0)
    cause = np.asarray(out["cause"])[first, np.arange(episodes)]
    rows = []
    for e in np.flatnonzero(ended & (cause == FailureCause.CUP_CRASH)):
        t = int(first[e])
        rows.append({
            "env": int(e), "step": t + 1,
            "distance_mm": float(out["distance"][t, e]) * 1000,
            **{k: float(out[k][t, e]) for k in ("speed", "normal_speed", "asked_speed", "asked_turn")},
            "speeds_before": [float(v) for v in out["speed"][max(0, t - HISTORY):t, e]],
        })
    crash_speed = run.env.config.crash_speed
    ends = np.where(ended, cause, -1)  # -1: still running after episode_length steps
    names = {-1: "running", int(FailureCause.NONE): "success", **FAILURE_NAMES}
    return {"hardware": hardware, "episodes": episodes,
            "ends": {names[int(c)]: int(k) for c, k in zip(*np.unique(ends, return_counts=True))},
            "crashes": rows, "into_face_faster": sum(-r["normal_speed"] > crash_speed for r in rows)}


def format_crashes(result: dict) -> str:
    rows = result["crashes"]
    ends = ", ".join(f"{name} {k}" for name, k in result["ends"].items())
    lines = [f"{result['hardware']}: {len(rows)} cup crashes in {result['episodes']} episodes "
             f"({ends}), {result['into_face_faster']} of them moving into the nearest "
             "connector's face faster than crash_speed",
             f"{'env':>4} {'step':>4} {'mm':>6} {'speed':>6} {'normal':>7} {'asked':>6} {'turn':>5}"
             "  speeds before (mm/s)"]
    for r in rows:
        before = " ".join(f"{v * 1000:.0f}" for v in r["speeds_before"])
        lines.append(f"{r['env']:>4} {r['step']:>4} {r['distance_mm']:>6.1f} {r['speed']:>6.3f} "
                     f"{r['normal_speed']:>+7.3f} {r['asked_speed']:>6.3f} {r['asked_turn']:>5.2f}  {before}")
    if rows:
        speeds = np.array([r["speed"] for r in rows])
        lines.append(f"speed at the crash {speeds.min():.3f}-{speeds.max():.3f} m/s "
                     f"(median {np.median(speeds):.3f})")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dir", help="a train.py run dir or a policy dir (curriculum_task1.py's)")
    p.add_argument("--hardware", default="operator", help="hardware of the final stage (default operator)")
    p.add_argument("--episodes", type=int, default=256, help="episodes, one per env (default 256)")
    p.add_argument("--seed", type=int, default=5)
    runs.add_approach_arguments(p, evaluation=True)
    p.add_argument("--engine", choices=("mjx", "c"), help="physics engine (default: by device)")
    p.add_argument("--out", help="also write the result as JSON here")
    args = p.parse_args(argv)
    if args.episodes < 1:
        p.error(f"--episodes must be >= 1, got {args.episodes}")

    def compute(changes):
        run = runs.load_run(args.run_dir, engine=args.engine, env_changes=changes)
        return dict(crash_steps(run, args.hardware, args.episodes, args.seed),
                    run_dir=str(args.run_dir), step=run.step, seed=args.seed)

    return runs.script_result("crash_steps.py", args, compute, format_crashes)


if __name__ == "__main__":
    sys.exit(main())
