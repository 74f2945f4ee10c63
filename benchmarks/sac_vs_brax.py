"""Our SAC (`mjxassembly.sac.train`) against Brax's (`brax.training.agents.sac.train`) on the
same env with the same settings, on this device: env steps/s and evaluation return vs env steps.

Equal settings: env count, batch size, hidden layers, learning rate, discount, tau, reward
scale, replay size, steps before learning, gradient steps per env step, evaluation episodes and
episode length; the temperature uses Brax's fixed choices on both sides (Adam at 3e-4, target
entropy -|A|/2). Remaining differences, by design of each library: Brax fills the buffer with
its policy, we with uniform random actions (``--prefill policy`` does as Brax); Brax
parameterises the std by softplus, we clamp a log-std (``--std-param softplus`` does as Brax;
``--log-std-bounds`` moves ours' initial std); Brax computes a gradient step's three updates
from its starting parameters, we one after another (``--update-order simultaneous`` does as
Brax); Brax's temperature loss is Eq. 18 in alpha, ours in log alpha (``--alpha-loss alpha``);
Brax leaves time-limit transitions out of the critic loss, we bootstrap them
(``--mask-truncated``); Brax's ``AutoResetWrapper`` restarts an env from its first state, ours
draws a fresh start.

Throughput excludes compilation and counts only training with gradient steps on both
sides: Brax's is the mean ``training/sps`` of its epochs after the first (which includes the
compile; its prefill of ``--learning-starts`` transitions runs outside the timed epochs);
ours is the rate of the compiled chunks whose epochs all run gradient steps
(`training_rate`). Until 2026-12-24 ours was the rate of all chunks, prefill epochs included,
which flattered ours (the installation A/B spent 39 of its 128 epochs before
``--learning-starts``); that rate is still in the JSON as ``steps_per_second_all_chunks``.
Both sides also get the process CPU time per 1,000 env steps between their progress reports
after the first (evaluations included, a few ms here), which is steadier than wall time
on a shared CPU. ``--repeats`` alternates the two sides and reports the best and median.

**Shim (peer run only):** brax 0.14.2's SAC calls ``jax.device_put_replicated``, which current
JAX removed. Before calling Brax, this script installs an equivalent (stack the pytree along a
new leading device axis and put it on the local devices with an identity ``pmap``) as
``jax.device_put_replicated`` if JAX lacks it. Our trainer never calls it.

Examples::

    python benchmarks/sac_vs_brax.py --steps 4000 --num-envs 4            # CPU, quick
    python benchmarks/sac_vs_brax.py --steps 2000000 --num-envs 256 --grad-updates 32 \\
        --out results.json                                                # GPU
    python benchmarks/sac_vs_brax.py --env installation --steps 1000000 --num-envs 256 \\
        --hidden 400 300 --tau 0.02 --grad-updates 32 --learning-starts 10000 --out inst.json

``--seed 0 1 2 3`` runs both sides once per seed (in turn, so a job cut short leaves pairs)
and summarises each side's learning over the runs: the final evaluation return's mean and std
and, on the installation env, the final evaluation success, how many runs had a successful
evaluation episode at all, how many learned the stage (an evaluation with at least half its
episodes successful; evaluations after env step 0 only, as Brax also scores its untrained
policy), the env step of each run's first such evaluation and Fisher's exact test of the two
sides' learned counts. ``--zero-action-baseline``
adds what a policy that never acts scores on fresh episodes, the level of nothing learned.
``--outcomes`` plays each run's final deterministic policy (and, with the baseline, the
zero-action one) on the same fresh episodes and reports how they end (success, collision, cup
crash, no IK, timeout), how close the tool comes to a connector and how much the policy moves
(per action entry: |a_i|, a_i, the share at the bound and the step-to-step change): what a
return below standing still is made of. ``--outcomes-fixed-order`` plays the same policies on
the same episodes with the connector rows in one fixed order (the env redraws them every
step): how much of a policy's motion follows the redraw rather than the state.
``--success-scale`` and ``--connector-order`` change the installation env for both sides (its
reward's success term; its observation's connector-row order).

Where both sides do not fit one process's time (the installation env on an H200: about
130 s of wall for ours, 32 s of it the trainer's compile, and 210 s for Brax per run), run
them as two calls on one machine and pool their files::

    python benchmarks/sac_vs_brax.py --env installation ... --only ours --repeats 2 --out a.json
    python benchmarks/sac_vs_brax.py --env installation ... --only brax --repeats 2 --out b.json
    python benchmarks/sac_vs_brax.py --merge a.json b.json --out both.json

The pooled files may hold other seeds (each run keeps its own); their other settings must
match, an option that a file predates counting at its default, and so must the device and
``XLA_FLAGS`` (saved in the JSON: both sides of one process compile under the same flags).

``--env installation`` trains Task 1's first curriculum stage (the env pinned to that stage's
vector) with the env's own 100-step limit.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import gzip
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env

from mjxassembly.runs import add_compile_cache_argument, add_connector_order_argument
from mjxassembly.sac import SACConfig, train
from mjxassembly.sac.train import CHOICE_FIELDS, EPOCH_SCOPES, get_trainer, scan_while_alive

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import sac_run  # noqa: E402  (benchmarks/sac_run.py)
import trace_split  # noqa: E402  (benchmarks/trace_split.py)


def _install_device_put_replicated_shim() -> bool:
    """Give JAX back ``device_put_replicated`` for Brax; True if the shim was installed."""
    if hasattr(jax, "device_put_replicated"):
        return False

    def device_put_replicated(x, devices):
        # Through an identity pmap with Brax's axis name, so the result carries the same
        # device mesh as the arrays Brax's own pmapped functions return.
        stacked = jax.tree.map(lambda a: jnp.stack([jnp.asarray(a)] * len(devices)), x)
        return jax.pmap(lambda t: t, axis_name="i", devices=devices)(stacked)

    jax.device_put_replicated = device_put_replicated
    return True


class FirstStage(Env):
    """The installation env pinned to one curriculum vector (Task 1, stage 1), for both
    trainers. It resets itself, like the env it wraps; ``info["steps"]`` (steps into the
    episode) is added because Brax's evaluator reads it."""

    auto_reset = True

    def __init__(self, env, vector):
        self.env = env
        self.vector = jnp.asarray(vector)

    observation_size = property(lambda self: self.env.observation_size)
    action_size = property(lambda self: self.env.action_size)
    backend = property(lambda self: self.env.backend)

    def reset(self, rng):
        state = self.env.reset(rng, self.vector)
        return state.replace(info={**state.info, "steps": jnp.zeros(())})

    def step(self, state, action):
        steps = jnp.where(state.done > 0, 0.0, state.info["steps"]) + 1.0
        nxt = self.env.step(state, action)
        return nxt.replace(info={**nxt.info, "steps": steps})

    def connector_distance(self, state):
        """[] m: UR5e-1's tool to the nearest connector (`InstallationEnv.connector_distance`)."""
        return self.env.connector_distance(state)

    def with_connector_order(self, order: str) -> "FirstStage":
        """The same stage with the connector rows of every observation in ``order``
        (`InstallationConfig.connector_order`), everything else as it is."""
        config = dataclasses.replace(self.env.config, connector_order=order)
        return FirstStage(type(self.env)(config), self.vector)


def _env(name: str, success_scale: float = 1.0, connector_order: str = "shuffle"):
    """``(env, episode length)`` of ``--env``; ``success_scale`` and ``connector_order``: the
    installation env's `RewardConfig.success_scale` (1: the thesis's R3) and
    `InstallationConfig.connector_order` ("shuffle": the thesis's)."""
    if name == "pendulum":
        from mjxassembly.envs.pendulum import PendulumConfig, PendulumEnv

        # No built-in time limit: both trainers impose the same 200 steps as truncation.
        return PendulumEnv(PendulumConfig(max_episode_steps=None)), 200
    from mjxassembly import curriculum
    from mjxassembly.envs.installation import InstallationConfig, InstallationEnv
    from mjxassembly.envs.installation_task import RewardConfig

    env = InstallationEnv(InstallationConfig(reward_config=RewardConfig(success_scale=success_scale),
                                             connector_order=connector_order))
    tables = curriculum.compile_tables(curriculum.load("task1"), curriculum.CurriculumConfig())
    return FirstStage(env, tables.vectors[0, 0]), env.config.max_steps


def _our_config(env, episode_length, args) -> SACConfig:
    # one evaluation per chunk: the interval is the chunk's env steps, so it is reached at every
    # report also where --steps / --num-envs does not divide by --num-evals
    chunk = max(1, -(-args.steps // args.num_envs) // args.num_evals)
    return SACConfig(
        num_envs=args.num_envs,
        num_timesteps=args.steps,
        batch_size=args.batch_size,
        hidden_sizes=tuple(args.hidden),
        learning_rate=args.lr,
        alpha_learning_rate=3e-4,
        target_entropy=-0.5 * env.action_size,
        discount=args.discount,
        tau=args.tau,
        buffer_size=args.buffer_size,
        learning_starts=args.learning_starts,
        grad_updates_per_step=args.grad_updates,
        episode_length=episode_length,
        epochs_per_chunk=chunk,
        eval_interval=chunk * args.num_envs,
        num_eval_envs=args.eval_envs,
        obs_dtype=args.obs_dtype,
        seed=args.seed,
        **{name: getattr(args, name) for name in OUR_OPTIONS},
    )


OUR_OPTIONS = ("fused_optimizer", "log_std_bounds", "std_param", "prefill",
               "update_order", "alpha_loss", "mask_truncated")
"""`SACConfig` fields set from the options of the same name that only our side has."""


def training_rate(chunks, learning_starts: int, num_envs: int) -> float:
    """Env steps/s of the chunks whose epochs all ran gradient steps, from ``chunks`` =
    ``[(env steps at the chunk's end, run seconds so far)]`` of a fresh run (compile excluded,
    as `mjxassembly.sac.train` times them). An epoch updates once the buffer holds
    ``learning_starts`` transitions after its insert, so a chunk that starts at env step ``s``
    counts when ``s + num_envs >= learning_starts``. This is what Brax's ``training/sps``
    measures (its prefill runs outside the timed epochs). NaN when no chunk qualifies."""
    steps = seconds = 0.0
    prev_steps = prev_s = 0.0
    for end, run_s in chunks:
        if prev_steps + num_envs >= max(learning_starts, 1):
            steps += end - prev_steps
            seconds += run_s - prev_s
        prev_steps, prev_s = end, run_s
    return steps / seconds if seconds > 0 else float("nan")


def run_ours(env, episode_length, args, window=None) -> dict:
    """One run of ours; ``window`` (a `trace_split.TraceWindow`) hears every progress report."""
    config = _our_config(env, episode_length, args)
    curve, success, clock, chunks = [], [], [], []

    def progress(step, metrics):
        _report("ours", step, t0, metrics)
        clock.append((int(step), time.process_time()))
        # the trainer's steps_per_second is cumulative over the run's chunks (compile excluded)
        chunks.append((int(step), int(step) / metrics["steps_per_second"]))
        if "eval/episode_reward" in metrics:
            curve.append((int(step), metrics["eval/episode_reward"]))
        if "eval/success_rate" in metrics:  # envs with a success flag (the installation env)
            success.append((int(step), float(metrics["eval/success_rate"])))
        if window is not None:
            window.at(step)

    t0 = time.perf_counter()
    params, m = train(env, config, progress_fn=progress)
    wall = time.perf_counter() - t0
    rate = training_rate(chunks, args.learning_starts, args.num_envs)
    if not np.isfinite(rate):
        raise SystemExit(f"no chunk of ours ran gradient steps in every epoch: --steps {args.steps} "
                         f"with --num-evals {args.num_evals} chunks and --learning-starts "
                         f"{args.learning_starts}; raise --steps")
    run = {
        "steps_per_second": rate,
        "steps_per_second_all_chunks": m["steps_per_second"],
        "cpu_seconds_per_1k_steps": _cpu_per_1k(clock),
        "final_eval_return": m["eval/episode_reward"],
        "curve": curve,
        "success_curve": success,
        "compile_seconds": m["compile_seconds"],
        "wall_seconds": wall,
    }
    if args.outcomes:
        actor_apply = get_trainer(env, config).networks.actor_apply
        act = lambda p, s: jnp.tanh(actor_apply(p, s.obs)[0])  # noqa: E731  (deterministic)
        run.update(final_policy_outcomes(env, episode_length, act, params, args))
    return run


def _report(side: str, step, t0: float, metrics) -> None:
    """One line per progress report on stderr: where a run's wall time goes (compile,
    evaluations, epochs) and what each evaluation scored (return; success where the env has
    it) show even when a job is cut off before its summary (a 1M-step run on the H200 in the
    forty-first session: its returns came back, its success rates did not)."""
    ret = metrics.get("eval/episode_reward")
    # the evaluation's success rate (ours' key; Brax's mean of the env's success flag)
    success = metrics.get("eval/success_rate", metrics.get("eval/episode_success"))
    print(f"  [{side}] env step {int(step):,} at {time.perf_counter() - t0:.0f} s"
          + (f", eval return {float(ret):.1f}" if ret is not None else "")
          + (f", success {float(success):.2f}" if success is not None else ""),
          file=sys.stderr, flush=True)


def _cpu_per_1k(clock):
    """CPU seconds per 1,000 env steps between the first and the last progress report."""
    if len(clock) < 2:
        return float("nan")
    (s0, c0), (s1, c1) = clock[0], clock[-1]
    return 1000.0 * (c1 - c0) / max(s1 - s0, 1)


def run_brax(env, episode_length, args, window=None) -> dict:
    """One run of Brax's SAC; ``window`` as in `run_ours`."""
    from brax.envs.wrappers.training import VmapWrapper
    from brax.training.agents.sac import networks as brax_networks
    from brax.training.agents.sac import train as brax_sac

    shimmed = _install_device_put_replicated_shim()
    kwargs = {}
    if getattr(env, "auto_reset", False):
        # The env resets itself and keeps its own time limit: no Brax episode/auto-reset
        # wrappers, only batching. (A wrap_env_fn, because brax 0.14.2's wrap_env=False path
        # leaves its PRNG key undefined.)
        kwargs = {"wrap_env_fn": lambda env, **_: VmapWrapper(env)}
    curve, success, sps, clock = [], [], [], []
    t0 = time.perf_counter()

    def progress(step, metrics):
        _report("brax", step, t0, metrics)
        if int(step) > 0:  # Brax also reports the evaluation before training
            clock.append((int(step), time.process_time()))
        if "eval/episode_reward" in metrics:
            curve.append((int(step), float(metrics["eval/episode_reward"])))
        if "eval/episode_success" in metrics:
            # Brax's evaluator sums each env metric over an episode's steps until it is done;
            # the env's success flag is 1 only at a successful last step, so this mean over
            # the evaluation episodes is their success rate, as ours' eval/success_rate
            success.append((int(step), float(metrics["eval/episode_success"])))
        if "training/sps" in metrics:
            sps.append(float(metrics["training/sps"]))
        if window is not None:
            window.at(step)

    make_policy, params, _ = brax_sac.train(
        environment=env,
        num_timesteps=args.steps,
        episode_length=episode_length,
        num_envs=args.num_envs,
        num_eval_envs=args.eval_envs,
        learning_rate=args.lr,
        discounting=args.discount,
        seed=args.seed,
        batch_size=args.batch_size,
        num_evals=args.num_evals + 1,
        tau=args.tau,
        min_replay_size=args.learning_starts,
        max_replay_size=args.buffer_size,
        grad_updates_per_step=args.grad_updates,
        deterministic_eval=True,
        network_factory=functools.partial(
            brax_networks.make_sac_networks, hidden_layer_sizes=tuple(args.hidden)
        ),
        progress_fn=progress,
        **kwargs,
    )
    steady = sps[1:] if len(sps) > 1 else sps
    run = {
        "steps_per_second": float(np.mean(steady)),
        "cpu_seconds_per_1k_steps": _cpu_per_1k(clock),
        "final_eval_return": curve[-1][1],
        "curve": curve,
        "success_curve": success,
        "wall_seconds": time.perf_counter() - t0,
        "device_put_replicated_shim": shimmed,
    }
    if args.outcomes:
        act = lambda p, s: make_policy(p, deterministic=True)(s.obs, jax.random.PRNGKey(0))[0]  # noqa: E731
        run.update(final_policy_outcomes(env, episode_length, act, params, args))
    return run


SIDE_FREE = ("only", "repeats", "seed", "out", "trace", "merge", "compile_cache",
             "zero_action_baseline", "outcomes", "outcomes_fixed_order")
"""Settings that may differ between result files `merge` pools (where, how often and with
which seeds they ran; each run keeps its own seed)."""

RETIRED_OPTIONS = {"merged_passes": False, "grad_scan_unroll": 1}
"""Options that files saved and that are gone, with the value at which a file pools with
today's (``--merged-passes``: removed in the thirty-seventh session; ``--grad-scan-unroll``:
in the thirty-eighth; RESULTS.md)."""


def summarize(results: dict, runs: dict) -> dict:
    """Print the comparison table of ``runs`` (``{side: [run dicts]}``) and fill ``results``
    with each side's best / median and, with both sides, the speed-ups (and, where both ran
    several times on an env with a success flag, Fisher's test of their learned runs)."""
    s, sides = results["settings"], list(runs)
    n = {side: len(r) for side, r in runs.items()}
    print(f"{s['env']}, {s['steps']} env steps, {s['num_envs']} envs, "
          f"{s['grad_updates']} grad steps/epoch, runs {n}, {results['device']}"
          + (f", XLA_FLAGS={results['xla_flags']}" if results.get("xla_flags") else ""))
    print(f"{'':6} {'steps/s best':>12} {'median':>8} {'CPU s/1k':>9} {'final eval':>11}  "
          "return vs env steps (last run)")
    for side in sides:
        sps = [r["steps_per_second"] for r in runs[side]]
        cpu = [r["cpu_seconds_per_1k_steps"] for r in runs[side]]
        results[side] = {
            "steps_per_second_best": max(sps),
            "steps_per_second_median": float(np.median(sps)),
            "cpu_seconds_per_1k_steps_best": min(cpu),
            "final_eval_return": [r["final_eval_return"] for r in runs[side]],
            "runs": runs[side],
        }
        every = [r["steps_per_second_all_chunks"] for r in runs[side] if "steps_per_second_all_chunks" in r]
        if every:  # ours: the rate with the prefill epochs, as reported before 2026-12-24
            results[side]["steps_per_second_all_chunks_best"] = max(every)
        curve = " ".join(f"{st}:{v:.0f}" for st, v in runs[side][-1]["curve"])
        print(f"{side:6} {max(sps):12.0f} {np.median(sps):8.0f} {min(cpu):9.3f} "
              f"{runs[side][-1]['final_eval_return']:11.1f}  {curve}")
        if every:
            print(f"{'':6} (all chunks, prefill epochs included: best {max(every):.0f})")
        success = runs[side][-1].get("success_curve")
        if success:  # the learning comparison where the env has a success flag
            results[side]["final_eval_success"] = [r["success_curve"][-1][1] for r in runs[side]
                                                   if r.get("success_curve")]
            print(f"{'':6} eval success vs env steps (last run): "
                  + " ".join(f"{st}:{v:.2f}" for st, v in success))
        for play, name in OUTCOME_PLAYS.items():
            outcomes = [r[play] for r in runs[side] if play in r]
            if outcomes:
                results[side][play] = pooled = pool_outcomes(outcomes)
                print(f"{'':6} {name} ({len(outcomes)} runs), " + describe_outcomes(pooled))
        if len(runs[side]) > 1:
            results[side]["learning"] = learning = learning_summary(runs[side])
            print(f"{'':6} over {learning['runs']} runs: final eval return "
                  f"{learning['final_return_mean']:.1f} +- {learning['final_return_std']:.1f}"
                  + ("" if "final_success_mean" not in learning else
                     f", final eval success {learning['final_success_mean']:.2f}, "
                     f"runs with a successful eval episode {learning['runs_with_success']}, "
                     f"runs that learned {learning['runs_learned']} (first at env step "
                     + ", ".join("-" if at is None else f"{at:,}" for at in learning["learned_at"])
                     + ")"))
    if len(sides) == 2:
        ours, brax = results["ours"], results["brax"]
        results["speedup_best_steps_per_second"] = ours["steps_per_second_best"] / brax["steps_per_second_best"]
        results["speedup_median_steps_per_second"] = (ours["steps_per_second_median"]
                                                      / brax["steps_per_second_median"])
        results["speedup_cpu_time"] = brax["cpu_seconds_per_1k_steps_best"] / ours["cpu_seconds_per_1k_steps_best"]
        print(f"speed-up (ours / brax): {results['speedup_best_steps_per_second']:.2f}x by best steps/s, "
              f"{results['speedup_median_steps_per_second']:.2f}x by medians, "
              f"{results['speedup_cpu_time']:.2f}x by CPU time")
        learning = [ours.get("learning", {}), brax.get("learning", {})]
        if all("runs_learned" in x for x in learning):  # several runs each, a success flag
            (a, runs_a), (b, runs_b) = [(x["runs_learned"], x["runs"]) for x in learning]
            results["learned_fisher_p"] = fisher_p(a, runs_a, b, runs_b)
            print(f"runs that learned (an evaluation with at least {LEARNED_SUCCESS:.0%} of its "
                  f"episodes successful): ours {a} of {runs_a}, brax {b} of {runs_b}, "
                  f"Fisher's exact test two-sided p = {results['learned_fisher_p']:.2f}")
    return results


LEARNED_SUCCESS = 0.5
"""A run learned the task where one of its evaluations has at least this success rate."""


def learning_summary(side_runs) -> dict:
    """Learning over one side's runs (seeds, repeats): the final evaluation return's mean and
    std (population) and, where the env has a success flag, the final evaluation success's mean,
    how many runs had any evaluation with a successful episode, how many learned (an
    evaluation with at least `LEARNED_SUCCESS`) and at which env step each first did
    (``learned_at``, None where it did not). All count only evaluations after env step 0:
    Brax also evaluates its untrained policy, which on the installation stage can succeed
    (8 of 16 episodes on a CPU seed) without anything learned."""
    final = np.array([r["final_eval_return"] for r in side_runs], float)
    out = {"runs": len(side_runs), "final_return_mean": float(final.mean()),
           "final_return_std": float(final.std())}
    curves = [r["success_curve"] for r in side_runs if r.get("success_curve")]
    if len(curves) == len(side_runs):
        out["final_success_mean"] = float(np.mean([c[-1][1] for c in curves]))
        trained = [[v for step, v in c if step > 0] for c in curves]
        out["runs_with_success"] = sum(any(v > 0 for v in c) for c in trained)
        out["runs_learned"] = sum(any(v >= LEARNED_SUCCESS for v in c) for c in trained)
        # how soon: each run's first such evaluation (env steps), None where it did not learn
        out["learned_at"] = [next((step for step, v in c if step > 0 and v >= LEARNED_SUCCESS), None)
                             for c in curves]
    return out


def fisher_p(a: int, n: int, b: int, m: int) -> float:
    """Fisher's exact test, two-sided, of ``a`` successes in ``n`` runs against ``b`` in ``m``:
    whether the two sides' rates differ by more than chance."""
    from scipy.stats import fisher_exact

    return float(fisher_exact([[a, n - a], [b, m - b]]).pvalue)


def merge(paths) -> dict:
    """Pool the runs of result files (``--out`` JSONs, e.g. an ``--only ours`` and an ``--only
    brax`` call on one warm machine) into one comparison. A file whose job was killed before
    its last run (it holds only ``partial_runs``) gives the runs it finished. The files must
    share the env, the settings (all but `SIDE_FREE`; an option a file predates counts at its
    default, a `RETIRED_OPTIONS` one at its old value is dropped) and the device;
    ``ValueError`` names the first that does not."""
    loaded = []
    for path in paths:
        with open(path) as f:
            loaded.append((path, json.load(f)))
    first_path, first = loaded[0]
    defaults = vars(_parser().parse_args([]))

    def key(r):
        settings = {**defaults, **r["settings"]}
        for name, old in RETIRED_OPTIONS.items():
            if settings.get(name) == old:
                del settings[name]
        # XLA_FLAGS change the compiled programs (files from before it was saved ran without)
        return ({k: v for k, v in settings.items() if k not in SIDE_FREE}, r["device"],
                r.get("xla_flags", ""))

    runs: dict = {}
    for path, r in loaded:
        if key(r) != key(first):
            mine, theirs = key(r), key(first)
            diff = sorted(k for k in set(mine[0]) | set(theirs[0]) if mine[0].get(k) != theirs[0].get(k))
            raise ValueError(f"{path} was not run like {first_path}: " + (
                f"settings {diff} differ" if diff else
                f"device {mine[1]!r} vs {theirs[1]!r}" if mine[1] != theirs[1] else
                f"XLA_FLAGS {mine[2]!r} vs {theirs[2]!r}"))
        for side in ("ours", "brax"):  # a file of a job killed mid-way has only partial_runs
            side_runs = r.get(side, {}).get("runs") or r.get("partial_runs", {}).get(side, [])
            if side == "ours" and any("steps_per_second_all_chunks" not in x for x in side_runs):
                raise ValueError(f"{path}: ours was timed over all chunks, prefill epochs included "
                                 "(the script before 2026-12-24), so it does not compare with "
                                 "Brax's training/sps; run it again")
            runs.setdefault(side, []).extend(side_runs)
    runs = {side: r for side, r in runs.items() if r}
    results = {"benchmark": "sac_vs_brax", "env": first["env"], "device": first["device"],
               "xla_flags": first.get("xla_flags", ""), "settings": first["settings"],
               "merged": [str(p) for p in paths]}
    return summarize(results, runs)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--env", choices=("pendulum", "installation"), default="pendulum")
    p.add_argument("--steps", type=int, default=4000, help="env steps per run")
    p.add_argument("--num-envs", type=int, default=4)
    p.add_argument("--grad-updates", type=int, default=4, help="gradient steps per epoch")
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--hidden", type=int, nargs="+", default=[256, 256])
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--discount", type=float, default=0.99)
    p.add_argument("--tau", type=float, default=0.005)
    p.add_argument("--buffer-size", type=int, default=1_000_000)
    p.add_argument("--learning-starts", type=int, default=256)
    p.add_argument("--obs-dtype", default="float32")
    p.add_argument("--num-evals", type=int, default=4, help="evaluations after the start")
    p.add_argument("--eval-envs", type=int, default=16)
    p.add_argument("--seed", type=int, nargs="+", default=[0],
                   help="seeds; each runs both sides --repeats times (the learning comparison "
                        "over seeds)")
    p.add_argument("--only", choices=("ours", "brax"), help="run one side only")
    p.add_argument("--fused-optimizer", action="store_true",
                   help="ours with SACConfig.fused_optimizer (Adam on one flat vector per network)")
    p.add_argument("--log-std-bounds", type=float, nargs=2, default=list(SACConfig.log_std_bounds),
                   metavar=("MIN", "MAX"),
                   help="ours' SACConfig.log_std_bounds; the initial std is exp of their midpoint "
                        "(default -5 2: 0.22; Brax's softplus gives 0.69, e.g. -5 4.27)")
    p.add_argument("--std-param", choices=CHOICE_FIELDS["std_param"], default=SACConfig.std_param,
                   help="ours' SACConfig.std_param: the actor's std head (Brax: softplus)")
    p.add_argument("--prefill", choices=CHOICE_FIELDS["prefill"], default=SACConfig.prefill,
                   help="ours' SACConfig.prefill: actions before --learning-starts (Brax: its policy)")
    p.add_argument("--update-order", choices=CHOICE_FIELDS["update_order"],
                   default=SACConfig.update_order,
                   help="ours' SACConfig.update_order (Brax: simultaneous, every update from the "
                        "step's starting parameters)")
    p.add_argument("--alpha-loss", choices=CHOICE_FIELDS["alpha_loss"], default=SACConfig.alpha_loss,
                   help="ours' SACConfig.alpha_loss (Brax: alpha)")
    p.add_argument("--mask-truncated", action="store_true",
                   help="ours' SACConfig.mask_truncated: time-limit transitions out of the "
                        "critic loss, as Brax, instead of bootstrapped")
    p.add_argument("--repeats", type=int, default=1, help="alternate the sides this many times")
    p.add_argument("--out", help="write the results as JSON here")
    p.add_argument("--merge", nargs="+", metavar="JSON",
                   help="run nothing: pool the runs of these --out files (same settings and "
                        "device, e.g. an --only ours and an --only brax call) into one comparison")
    add_compile_cache_argument(p)
    p.add_argument("--zero-action-baseline", action="store_true",
                   help="also evaluate a policy that never acts (zero actions) on --eval-envs "
                        "fresh episodes: the return and success of nothing learned")
    p.add_argument("--success-scale", type=float, default=1.0,
                   help="installation env: factor on its reward's success term, the same for both "
                        "sides (RewardConfig.success_scale; 1: the thesis's R3, where succeeding is "
                        "worth about 14%% more than standing still on stage 1)")
    add_connector_order_argument(p, "installation env, the same for both sides")
    p.add_argument("--outcomes", action="store_true",
                   help="after each run, play its final deterministic policy on --eval-envs fresh "
                        "episodes (the same for both sides and the zero-action policy) and report "
                        "how they end (success, collision, cup crash, no IK, timeout), how close "
                        "the tool comes to a connector and how much the policy moves")
    p.add_argument("--outcomes-fixed-order", action="store_true",
                   help="with --outcomes on the installation env: also play each final policy on "
                        "the same episodes with the connector rows in a fixed order (the env "
                        "shuffles them every step): how much of its motion the redraw causes")
    p.add_argument("--trace", metavar="DIR",
                   help="profile one chunk of each side's (first) run into DIR/<side>: the "
                        "first between two progress reports whose epochs all run gradient steps "
                        "(and the evaluation after it), and report kernel launches and kernel "
                        "time per 1k env steps by HLO module, ours also by named scope of the "
                        "training chunk (benchmarks/trace_split.py)")
    return p


def main(argv=None):
    p = _parser()
    args = sac_run.parse_training_args(p, argv)
    if args.merge:
        try:
            results = merge(args.merge)
        except (OSError, ValueError, KeyError) as e:
            p.error(f"--merge: {e}")
        if args.out:
            with open(args.out, "w") as f:
                json.dump(results, f, indent=2)
        return results
    if args.success_scale != 1.0 and args.env != "installation":
        p.error("--success-scale is the installation env's (its reward's success term)")
    if args.outcomes_fixed_order and not (args.outcomes and args.env == "installation"):
        p.error("--outcomes-fixed-order goes with --outcomes on the installation env")
    if args.outcomes_fixed_order and args.connector_order == "fixed":
        p.error("--outcomes-fixed-order: the runs already train with --connector-order fixed")
    if not args.success_scale > 0:
        p.error(f"--success-scale must be positive, got {args.success_scale}")
    if args.connector_order != "shuffle" and args.env != "installation":
        p.error("--connector-order is the installation env's (its observation's connector rows)")
    env, episode_length = _env(args.env, args.success_scale, args.connector_order)
    results = {
        "benchmark": "sac_vs_brax",
        "env": args.env,
        "device": f"{jax.default_backend()}: {jax.devices()[0].device_kind}",
        "xla_flags": os.environ.get("XLA_FLAGS", ""),  # both sides share them (one process)
        "settings": vars(args),
    }
    sides = [s for s in ("ours", "brax") if args.only in (None, s)]
    runs = {side: [] for side in sides}
    for i, seed in enumerate(args.seed):
        seed_args = _with_seed(args, seed)
        for repeat in range(args.repeats):
            for side in sides:
                run = run_ours if side == "ours" else run_brax
                traced = args.trace and repeat == 0 and i == 0
                # the first chunk whose epochs all run gradient steps (as `training_rate` counts)
                window = trace_split.TraceWindow(os.path.join(args.trace, side), max(
                    args.learning_starts - args.num_envs, 1)) if traced else None
                with window or contextlib.nullcontext():
                    runs[side].append({**run(env, episode_length, seed_args, window=window), "seed": seed})
                if traced:  # read and saved at once: a job cut short in the other side keeps it
                    if window.window is None:
                        raise SystemExit(
                            f"--trace: {side}'s run had no progress report after --learning-starts "
                            f"{args.learning_starts} with another after it, so no chunk of training "
                            f"epochs was traced; raise --num-evals or --steps")
                    results.setdefault("trace", {})[side] = _trace_side(
                        env, episode_length, seed_args, side, window.window)
                r = runs[side][-1]  # progress, so a run cut short still tells what it measured
                print(f"[{side} seed {seed} run {repeat + 1}/{args.repeats}] "
                      f"{r['steps_per_second']:.0f} env steps/s, final eval {r['final_eval_return']:.1f}",
                      file=sys.stderr, flush=True)
                if args.out:  # the runs so far, for a job killed before the last one ends
                    with open(args.out, "w") as f:
                        json.dump({**results, "partial_runs": runs}, f, indent=2)
    summarize(results, runs)
    if args.zero_action_baseline:
        base = results["zero_action_baseline"] = zero_action_baseline(
            env, episode_length, _with_seed(args, args.seed[0]))
        print(f"zero-action policy (never acts), {base['episodes']} episodes: return "
              f"{base['return_mean']:.1f} +- {base['return_std']:.1f}"
              + (f", success {base['success']:.2f}" if "success" in base else ""))
        if args.outcomes:
            print("  outcomes: " + describe_outcomes(base))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)
    return results


OUTCOME_PLAYS = {"outcomes": "final policies",
                 "outcomes_fixed_order": "the same, connector rows in a fixed order"}
"""The `final_policy_outcomes` keys of a run, and how the summary names them."""


def final_policy_outcomes(env, episode_length: int, act, params, args) -> dict:
    """``{"outcomes": episode_outcomes(...)}`` of a run's final deterministic policy on the
    outcome episodes (`_outcome_key`); with ``--outcomes-fixed-order`` also
    ``"outcomes_fixed_order"``: the same policy on the same episodes with the connector rows of
    every observation in the scene's fixed order instead of a fresh shuffle each step (the
    env's default, which the policy trained with), which says how much of the policy's
    step-to-step change comes from the redrawn order."""
    key = _outcome_key(args)
    out = {"outcomes": episode_outcomes(env, episode_length, act, params, key, args.eval_envs)}
    if args.outcomes_fixed_order:
        out["outcomes_fixed_order"] = episode_outcomes(
            env.with_connector_order("fixed"), episode_length, act, params, key, args.eval_envs)
    return out


def zero_action_baseline(env, episode_length: int, args) -> dict:
    """Return (and success, where the env has the flag) of a policy that never acts, on
    ``--eval-envs`` fresh episodes: what an evaluation scores with nothing learned, next to
    both sides' curves. It is `episode_outcomes` of the zero policy on the episodes the runs'
    final policies play (`_outcome_key`), whose episode ends and success rule are those of
    ours' evaluation (the first ``done`` ends an episode; success is the env's flag at it), so
    it holds the outcome fields too."""
    zero = lambda _, s: jnp.zeros(s.obs.shape[:-1] + (env.action_size,))  # noqa: E731
    return episode_outcomes(env, episode_length, zero, (), _outcome_key(args), args.eval_envs)


ACTION_STATS = ("abs_action_by_entry", "action_by_entry", "saturated_by_entry", "change_by_entry")
"""Per-entry action statistics of `episode_outcomes` (lists of ``action_size`` floats)."""

END_NAMES = ("success", "diverged", "collision", "cup_crash", "no_ik", "timeout", "running")
"""How an episode of `episode_outcomes` ended: success, a failure cause of the installation env
(`installation_task.FailureCause`, codes 1-5 in this order) or still running at the limit."""


def episode_outcomes(env, episode_length: int, act, params, key, episodes: int) -> dict:
    """How ``episodes`` fresh episodes of a deterministic policy end, and where they go.

    ``act(params, state)`` maps the batched `State` of the ``episodes`` envs to actions
    ``[episodes, A]`` in [-1, 1] (a policy reads its ``obs``; a scripted one, e.g. the
    installation env's ``scripted_action``, the state). ``params`` (any pytree) is an argument
    of the compiled rollout, not a constant baked into it, so the compile cache serves runs
    that differ only in their parameters. Each episode runs until its first ``done`` or
    ``episode_length`` steps. Returns ``return_mean`` and ``return_std`` (population),
    ``length_mean``, ``abs_action_mean`` (mean |a| over the episodes' steps and the action's
    entries: how much the policy moves), per entry ``abs_action_by_entry`` (mean |a_i|),
    ``action_by_entry`` (mean a_i: a sign held through the episodes) and
    ``saturated_by_entry`` (fraction of steps with |a_i| > 0.95: an entry pinned at the
    action bound) and ``change_by_entry`` (mean |a_i(t) - a_i(t-1)| over an episode's steps
    after its first: how much the action jumps from one step to the next, large for a
    policy that dithers where ``action_by_entry`` is small against ``abs_action_by_entry``),
    and, on an env with a ``success`` metric, ``success`` (the
    fraction of episodes whose end had the flag, as ours' evaluation counts it) and, with the
    installation env's ``failure_cause`` metric too, ``ends`` (the fraction of episodes ending
    each way, `END_NAMES`) and, where it has ``connector_distance``, ``closest_mm`` and ``last_mm`` (the mean over
    episodes of the tool's smallest and last distance to a connector over the states the
    episode visited before its final transition; success is below 15 mm). This says what a
    return is made of: whether a policy scores less than standing still by failing (which
    way) or by drifting away from the connector."""
    vstep = jax.vmap(env.step)
    distance = getattr(env, "connector_distance", None)

    @jax.jit
    def rollout(params, key):  # None for what the env does not report
        state = jax.vmap(env.reset)(jax.random.split(key, episodes))
        zeros = jnp.zeros((episodes,), jnp.float32)
        has_success = "success" in state.metrics
        has_ends = has_success and "failure_cause" in state.metrics

        def step(carry, _):
            state, alive, ret, length, action_sums, previous, success, end, closest, last = carry
            if distance is not None:
                d = jax.vmap(distance)(state)
                closest = jnp.where(alive > 0, jnp.minimum(closest, d), closest)
                last = jnp.where(alive > 0, d, last)
            action = act(params, state)
            nxt = vstep(state, action)
            ret = ret + alive * nxt.reward
            change = jnp.where((length > 0)[:, None], jnp.abs(action - previous), 0.0)
            length = length + alive
            per_step = jnp.stack([jnp.abs(action), action, (jnp.abs(action) > 0.95).astype(jnp.float32),
                                  change])
            action_sums = action_sums + alive[:, None] * per_step  # [4, episodes, A]
            ends_now = (alive > 0) & (nxt.done > 0)
            if has_success:
                success = jnp.where(ends_now, nxt.metrics["success"] > 0, success)
            if has_ends:  # 0 success, 1-5 the failure causes; the running code stays otherwise
                code = jnp.where(nxt.metrics["success"] > 0, 0, nxt.metrics["failure_cause"])
                end = jnp.where(ends_now, code.astype(jnp.int32), end)
            alive = alive * (1.0 - (nxt.done > 0))
            return nxt, alive, ret, length, action_sums, action, success, end, closest, last

        running = jnp.full((episodes,), len(END_NAMES) - 1, jnp.int32)
        action_sums = jnp.zeros((len(ACTION_STATS), episodes, env.action_size), jnp.float32)
        init = (state, zeros + 1.0, zeros, zeros, action_sums, action_sums[0], zeros > 0, running,
                zeros + jnp.inf, zeros)
        ret, length, action_sums, _, success, end, closest, last = scan_while_alive(
            step, init, episode_length, lambda c: c[1])[2:]
        return (ret, length, action_sums.sum(axis=1), success if has_success else None,
                end if has_ends else None,
                *((closest, last) if distance is not None else (None, None)))

    ret, length, action_sums, success, end, closest, last = jax.device_get(rollout(params, key))
    steps = max(length.sum(), 1.0)  # the change counts every episode's steps but its first
    by_entry = action_sums / np.array([steps, steps, steps, max(steps - episodes, 1.0)])[:, None]
    out = {"episodes": episodes, "return_mean": float(ret.mean()), "return_std": float(ret.std()),
           "length_mean": float(length.mean()),
           "abs_action_mean": float(by_entry[0].mean()),
           **{name: [float(v) for v in row] for name, row in zip(ACTION_STATS, by_entry)}}
    if success is not None:
        out["success"] = float(success.mean())
    if end is not None:
        out["ends"] = {name: float(np.mean(end == i)) for i, name in enumerate(END_NAMES)}
    if closest is not None:
        out["closest_mm"] = float(1e3 * closest.mean())
        out["last_mm"] = float(1e3 * last.mean())
    return out


def pool_outcomes(outcomes: list) -> dict:
    """`episode_outcomes` of several runs as one: the episodes summed, every mean (and each end's
    fraction) averaged over the runs, which all play the same number of episodes."""
    out = {"episodes": sum(o["episodes"] for o in outcomes)}
    for k in outcomes[0]:
        if k == "ends":
            out[k] = {name: float(np.mean([o[k][name] for o in outcomes])) for name in outcomes[0][k]}
        elif k in ACTION_STATS:
            out[k] = [float(v) for v in np.mean([o[k] for o in outcomes], axis=0)]
        elif k != "episodes":
            out[k] = float(np.mean([o[k] for o in outcomes]))
    return out


def describe_outcomes(o: dict) -> str:
    """One line of an `episode_outcomes` result."""
    ends = ", ".join(f"{name} {v:.2f}" for name, v in o.get("ends", {}).items() if v > 0)
    where = (f"; closest {o['closest_mm']:.1f} mm, last {o['last_mm']:.1f} mm"
             if "closest_mm" in o else "")
    entries = ""
    if "abs_action_by_entry" in o:
        entries = (" (by entry " + " ".join(f"{v:.2f}" for v in o["abs_action_by_entry"])
                   + "; signed " + " ".join(f"{v:+.2f}" for v in o["action_by_entry"])
                   + "; at the bound " + " ".join(f"{v:.2f}" for v in o["saturated_by_entry"])
                   + "; step to step " + " ".join(f"{v:.2f}" for v in o["change_by_entry"]) + ")")
    return (f"{o['episodes']} episodes: return {o['return_mean']:.1f}, length {o['length_mean']:.1f}, "
            f"mean |a| {o['abs_action_mean']:.2f}{entries}" + (f"; ends {ends}" if ends else "") + where)


def _outcome_key(args):
    """The episodes `episode_outcomes` scores for ``args.seed``: the same for both sides and
    the zero-action policy, and not the evaluations' (``fold_in`` 1)."""
    return jax.random.fold_in(jax.random.PRNGKey(args.seed), 1)


def _with_seed(args, seed: int) -> argparse.Namespace:
    """``args`` of one run: ``--seed`` gives a list, a run takes one of them."""
    return argparse.Namespace(**{**vars(args), "seed": seed})


def _trace_side(env, episode_length, args, side, window) -> dict:
    """Kernel launches / ms per 1k env steps of ``side``'s traced window (``(first, last)``
    env step of its run, just ended: one chunk of training epochs and the evaluation after
    it), by HLO module (the three costliest printed), and ours by named scope of its training
    chunk (each scope's costliest ops too). Next to the trace it writes ``ops.json.gz``
    (`trace_split.op_table`) and, for ours, each chunk module's ``<module>.hlo.txt.gz``: the
    split again without the trace, which on a GPU is hundreds of MB. On a GPU, XLA launches
    sequences of kernels as command buffers (CUDA graphs), whose kernels the trace names after
    the buffer (``command_buffer_609``), which the HLO text does not hold, so they count as
    ``other``; under ``XLA_FLAGS=--xla_gpu_enable_command_buffer=`` (none) every kernel keeps
    its op's name, at the cost of the launches the graphs save."""
    steps = window[1] - window[0]

    def per_1k(row):  # the window's launches / kernel ms -> per 1,000 env steps
        return {"launches_per_1k": row["launches"] * 1000.0 / steps,
                "kernel_ms_per_1k": row["kernel_ms"] * 1000.0 / steps}

    events, path = trace_split.load_events(os.path.join(args.trace, side))
    table = trace_split.op_table(events)  # everything below reads it, not the events again
    with gzip.open(os.path.join(args.trace, side, "ops.json.gz"), "wt") as f:
        json.dump(table, f)
    mods = {m: per_1k(r) for m, r in trace_split.modules(table).items()}
    total = {k: sum(r[k] for r in mods.values()) for k in ("launches_per_1k", "kernel_ms_per_1k")}
    # everything the device streams ran, named or not, per 1k env steps (no wall time: the
    # window's host work, its evaluation's included, is not a training step's)
    dev = trace_split.device_activity(events, steps / 1000.0, None)
    report = {"trace": path, "window": list(window), "total": total, "modules": mods, "device": dev}
    print(f"trace {side}, env steps {window[0]:,}-{window[1]:,}: "
          f"{total['launches_per_1k']:.0f} kernel launches and "
          f"{total['kernel_ms_per_1k']:.1f} kernel ms per 1k env steps; costliest modules: "
          + ", ".join(f"{m} {r['kernel_ms_per_1k']:.1f} ms / {r['launches_per_1k']:.0f}"
                      for m, r in list(mods.items())[:3]))
    if dev is not None:
        print("  " + trace_split.describe_device(dev, "1k env steps"))
    # per epoch of the window (every epoch runs --grad-updates gradient steps)
    buffers = trace_split.command_buffers(table, steps / args.num_envs)
    if buffers:
        report["command_buffers_per_epoch"] = buffers
        module = max(buffers, key=lambda m: sum(r[2] for r in buffers[m]))
        print(f"  {module}'s command buffers per epoch (kernels, ms; {args.grad_updates} gradient "
              "steps an epoch): " + ", ".join(f"{b} {n:.0f}, {t:.2f}" for b, n, t in buffers[module][:4]))
    if side == "ours":
        trainer = get_trainer(env, _our_config(env, episode_length, args))
        # Chunks of different lengths share the module name (and their ops' names), so
        # the trace cannot tell them apart: one split over all of them.
        texts = {}
        for compiled in trainer._compiled.values():
            text = compiled.as_text()
            texts.setdefault(trace_split.module_name(text), text)
        for module, text in texts.items():
            if module not in table:
                continue
            with gzip.open(os.path.join(args.trace, side, f"{module}.hlo.txt.gz"), "wt") as f:
                f.write(text)
            split = trace_split.scope_table_of(table[module], trace_split.op_scopes(text, EPOCH_SCOPES), 1, 0.0)
            rows = {k: {**per_1k(r), "top_ops": [[op, ms * 1000.0 / steps] for op, ms in r["top_ops"]]}
                    for k, r in split["scopes"].items()}
            report.setdefault("chunk_scopes", {})[module] = rows
            print(f"  {module} by scope, kernel ms / launches per 1k env steps: " + ", ".join(
                f"{k} {r['kernel_ms_per_1k']:.1f} / {r['launches_per_1k']:.0f}" for k, r in rows.items()))
            if "other" in rows:  # what the split could not place, by name
                print("    other's costliest ops (ms per 1k env steps): " + ", ".join(
                    f"{op} {ms:.2f}" for op, ms in rows["other"]["top_ops"][:4]))
    return report


if __name__ == "__main__":
    main()
