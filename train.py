"""Train Soft Actor-Critic: the window-hardware installation task (thesis) or a classic check.

    python train.py                         # Task 1 (ramp), CGRLS curriculum from stage 1
    python train.py --task task2 --steps 5000000
    python train.py --env pendulum          # Pendulum-v1 swing-up, 20k steps
    python train.py --resume runs/task1-20261213-2210
    python train.py --fork runs/task1-20261213-2210 --fork-step 280000 --run-dir runs/t1-pen \
        --singularity-penalty 1.0          # branch a run at a checkpoint with another reward

The run dir gets config.json, metrics.csv, TensorBoard logs (tb/), Orbax checkpoints
(checkpoints/) and, at the end, the thesis's training plots (success rate per 100 episodes, mean
reward, actor and critic loss) as PNGs. The physics engine follows the device (MJX on a GPU,
MuJoCo C on a CPU) unless --engine says otherwise. Ctrl-C or SIGTERM ends a run after the chunk
in progress with a checkpoint; --resume continues it exactly as if it had never stopped.
On a GPU the compiled programs are kept in ~/.cache/mjxassembly/jax (--compile-cache), so a
resume or a second run of the same settings reuses them instead of compiling again.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import signal
import sys
import threading
import time
from pathlib import Path

import jax

from mjxassembly import report, runs, sharding
from mjxassembly.sac import SACConfig, presets, train
from mjxassembly.sac.train import SPLIT_FIELDS

FORK_FLAGS = ("reward", "shaping_target", "singularity_penalty", "approach_penalty")
"""Flags a ``--fork`` may change: the installation reward's, which leave the training state's
structure (networks, buffer, env states) as it is."""

_FORK_OWN = {"fork", "fork_step", "run_dir", "steps", "devices", "no_plots",
             "compile_cache"}
"""Flags of the fork itself, not of the run it continues."""


def _given_flags(argv) -> set[str]:
    """Destinations of the flags given explicitly in ``argv`` (not left at their defaults)."""
    p = _parser()
    unset = object()
    p.set_defaults(**{a.dest: unset for a in p._actions if a.dest != "help"})
    return {k for k, v in vars(p.parse_args(argv)).items() if v is not unset}


def fork_run(source: Path, run_dir: Path, step: int | None, overrides: dict) -> int:
    """Make ``run_dir`` a copy of the run in ``source`` at its checkpoint ``step`` (None: the
    newest), with the `FORK_FLAGS` in ``overrides`` changed; ``train.py --resume run_dir``
    then continues from there. Copies the checkpoint, ``metrics.csv``, the TensorBoard logs and
    the curriculum events (the resume drops or hides what came after ``step``; a kept
    ``best_policy/`` is not copied: it may be from after ``step``) and writes ``config.json`` with
    ``"forked_from"``. Returns the step. Raises SystemExit with the reason on a bad request."""
    import shutil

    from mjxassembly.memory import SACCheckpointer

    bad = sorted(set(overrides) - set(FORK_FLAGS))
    if bad:
        raise SystemExit(
            f"--fork: {', '.join('--' + b.replace('_', '-') for b in bad)} cannot change in a fork "
            f"(it changes the training state or its meaning); a fork may change "
            f"{', '.join('--' + f.replace('_', '-') for f in FORK_FLAGS)}. Start a new run instead.")
    config_path = source / "config.json"
    if not config_path.is_file():
        raise SystemExit(f"--fork {source}: no config.json there (not a run dir)")
    saved = json.loads(config_path.read_text())
    if overrides and saved["args"].get("env") != "installation":
        raise SystemExit(f"--fork {source}: the reward flags need an installation run, not "
                         f"--env {saved['args'].get('env')}")
    ckpt = SACCheckpointer(source / "checkpoints")
    steps = ckpt.all_steps()
    ckpt.close()
    if not steps:
        raise SystemExit(f"--fork {source}: no checkpoint in {source / 'checkpoints'}")
    step = max(steps) if step is None else step
    if step not in steps:
        raise SystemExit(f"--fork-step {step}: {source} holds checkpoints at env steps "
                         f"{', '.join(map(str, sorted(steps)))}")
    if (run_dir / "config.json").exists() or (run_dir / "checkpoints").exists():
        raise SystemExit(f"--fork: the run dir {run_dir} already holds a run; pick a new one")
    (run_dir / "checkpoints").mkdir(parents=True)
    shutil.copytree(source / "checkpoints" / str(step), run_dir / "checkpoints" / str(step))
    for name in ("metrics.csv", "curriculum_events.json"):
        if (source / name).is_file():
            shutil.copy2(source / name, run_dir / name)
    if (source / "tb").is_dir():  # the resume's purge step hides the events after `step`
        shutil.copytree(source / "tb", run_dir / "tb")
    record = dict(saved)
    record["args"] = {**saved["args"], **overrides}
    record["forked_from"] = {"run_dir": str(source), "env_steps": step, "changed": overrides,
                             **({"earlier": saved["forked_from"]} if "forked_from" in saved else {})}
    (run_dir / "config.json").write_text(json.dumps(record, indent=2))
    return step


def _parser() -> argparse.ArgumentParser:
    from mjxassembly.runs import (add_approach_arguments, add_compile_cache_argument,
                                  add_keep_top_argument,
                                  add_ur1_setback_argument, non_negative)

    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--task", choices=("task1", "task2"), default="task1",
                   help="installation curriculum (thesis Tables 3-4/3-5, 3-6/3-7); default task1")
    p.add_argument("--env", choices=("installation", "pendulum"), default="installation",
                   help="installation task (default) or the Pendulum-v1 check")
    p.add_argument("--steps", type=int, help="total env steps (installation 1e6, pendulum 2e4)")
    p.add_argument("--run-dir", help="output dir (default runs/<task>-<date>-<time>)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its checkpoint")
    p.add_argument("--fork", metavar="DIR",
                   help="start a new run (--run-dir) from a checkpoint of the run in DIR, with "
                        "the reward flags given here changed (the rest as DIR's run): "
                        + ", ".join("--" + f.replace("_", "-") for f in FORK_FLAGS))
    p.add_argument("--fork-step", type=int, metavar="S",
                   help="env step of DIR's checkpoint to fork from (default: its newest)")
    p.add_argument("--engine", choices=("mjx", "c"), help="physics engine (default: by device)")
    p.add_argument("--num-envs", type=int, help="parallel envs (installation: 64 GPU / 8 CPU)")
    p.add_argument("--grad-updates", type=int,
                   help="gradient steps per epoch (one env step of all envs; default: --num-envs, "
                        "one gradient step per env step)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hidden", type=int, nargs="+", help="hidden layer sizes (thesis: 400 300)")
    p.add_argument("--lr", type=float, help="initial learning rate")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--tau", type=float, help="Polyak rate of the target critics (thesis 0.02)")
    p.add_argument("--init-alpha", type=float,
                   help="initial SAC temperature (installation 0.1, pendulum 1)")
    p.add_argument("--target-entropy", type=float,
                   help="entropy target of the temperature loss, nats (default -|A|: -6 for "
                        "the installation task, -1 for pendulum)")
    p.add_argument("--bootstrap-truncation", choices=("on", "off"),
                   help="bootstrap through time-limit ends (installation: off, the 100-step "
                        "limit is terminal as in the thesis; pendulum: on)")
    runs.add_connector_order_argument(p)
    p.add_argument("--observation", choices=("task", "thesis"), default="task",
                   help="observation encoding: 'thesis' = Eq. 3-5 as printed; 'task' (default) "
                        "= tanh-scaled relative positions, orientations against the suction "
                        "frames (see InstallationConfig.observation)")
    p.add_argument("--frame", choices=("world", "tool"), default="world",
                   help="axes of UR5e-1's action twist and of the observed relative positions: "
                        "'world' (default, the thesis) or 'tool' (the suction tool's own; see "
                        "InstallationConfig.frame)")
    p.add_argument("--shaping-target", choices=("best", "nearest"), default="best",
                   help="connector the reward's shaping terms refer to: 'nearest' = Eq. 3-9 as "
                        "printed, 'best' (default) = the one with the best shaping term, "
                        "continuous in the state (see InstallationConfig.shaping_target)")
    p.add_argument("--singularity-penalty", type=non_negative, default=0.0, metavar="W",
                   help="per-step penalty weight for UR5e-1 near a singularity (not the thesis; "
                        "0: off; InstallationConfig.singularity_penalty)")
    add_approach_arguments(p)
    add_ur1_setback_argument(p)
    p.add_argument("--network", choices=presets.NETWORKS, default="mlp",
                   help="'mlp' (default) = the thesis's 400 x 300 networks on the flat "
                        "observation; 'set' = the 29 connector rows through an order-invariant "
                        "encoder first (installation only; see SACConfig.set_slice)")
    p.add_argument("--scripted-explore", type=float, metavar="F",
                   help="share of the envs (0-1) whose random-phase actions are a noisy straight "
                        "approach to the connector instead of uniform random ones (installation "
                        "only; default 0, the thesis; see SACConfig.scripted_fraction)")
    p.add_argument("--buffer-size", type=int)
    p.add_argument("--learning-starts", type=int,
                   help="transitions before gradient steps (default 10k / 100, at most steps/2)")
    p.add_argument("--obs-dtype", choices=("float32", "bfloat16", "float16"), default="float32",
                   help="replay-buffer storage of observations")
    p.add_argument("--eval-interval", type=int,
                   help="env steps between deterministic evaluations (default: steps / 20, so "
                        "every run logs and plots 20 evaluations)")
    p.add_argument("--checkpoint-interval", type=int, default=100_000,
                   help="env steps between checkpoints")
    p.add_argument("--reward", choices=("r1", "r2", "r3"), default="r3",
                   help="installation reward version (Eq. 3-10, 3-12, 3-13)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots at the end")
    p.add_argument("--keep-best", action="store_true",
                   help="installation: also keep the final-stage actor whose worst hardware's "
                        "success window was best so far in <run-dir>/best_policy/ (evaluate it "
                        "with python evaluate.py <run-dir>/best_policy)")
    add_keep_top_argument(p, "<run-dir>/top_policies")
    p.add_argument("--devices", type=int,
                   help="devices to split envs, replay buffer and minibatches over (default: "
                        "the most of those JAX sees that split --num-envs, --batch-size and "
                        "--buffer-size evenly)")
    add_compile_cache_argument(p)
    return p


def _sac_config(args, env_name: str, device: str) -> SACConfig:
    """The run's `SACConfig`: the flags given, the preset's defaults for the rest (shared with
    benchmarks/, `mjxassembly.sac.presets.sac_config`), 20 reports and 20 evaluations."""
    given = {field: getattr(args, flag) for flag, field in (
        ("batch_size", "batch_size"), ("hidden", "hidden_sizes"), ("lr", "learning_rate"),
        ("tau", "tau"), ("init_alpha", "init_alpha"), ("buffer_size", "buffer_size"),
        ("learning_starts", "learning_starts"), ("eval_interval", "eval_interval"),
        ("grad_updates", "grad_updates_per_step"), ("scripted_explore", "scripted_fraction"),
    ) if getattr(args, flag) is not None}
    if args.bootstrap_truncation is not None:
        given["bootstrap_truncation"] = args.bootstrap_truncation == "on"
    if args.network != "mlp" and env_name != "installation":
        raise SystemExit(f"--network {args.network} needs the installation env (its connector "
                         f"rows), not --env {env_name}")
    if args.scripted_explore and env_name != "installation":
        raise SystemExit(f"--scripted-explore needs the installation env (its scripted approach), "
                         f"not --env {env_name}")
    if args.ur1_setback and env_name != "installation":
        raise SystemExit(f"--ur1-setback needs the installation env, not --env {env_name}")
    given.update(presets.network_fields(args.network))
    return presets.sac_config(
        presets.PRESETS[env_name], device, args.steps, num_envs=args.num_envs,
        target_entropy=args.target_entropy,
        obs_dtype=args.obs_dtype, checkpoint_interval=args.checkpoint_interval, seed=args.seed,
        **given,
    )


def _build_env(args, sac: SACConfig):
    """``(env, hook, env_description)`` for the chosen task."""
    if args.env == "pendulum":
        from mjxassembly.envs.pendulum import PendulumEnv

        env = PendulumEnv()
        return env, None, {"env": "pendulum", "pendulum": dataclasses.asdict(env.config)}
    from mjxassembly import curriculum as cgrls
    from mjxassembly.envs.installation_task import FAILURE_NAMES
    from mjxassembly.runs import installation_env

    try:
        env = installation_env(vars(args))
    except ValueError as e:  # a flag value the env refuses (e.g. --ur1-setback): no traceback
        raise SystemExit(f"train.py: {e}") from None
    if env.observation_size != 234 or env.action_size != 6:
        raise RuntimeError(
            f"InstallationEnv has observation {env.observation_size} / action {env.action_size}, "
            "expected 234 / 6 (DESIGN.md)"
        )
    hook = cgrls.CurriculumHook(
        cgrls.load(args.task), cgrls.CurriculumConfig(), sac.num_envs,
        set_curriculum=env.set_curriculum, causes=FAILURE_NAMES,
    )
    desc = {
        "env": "installation",
        "task": args.task,
        "installation": json.loads(json.dumps(dataclasses.asdict(env.config), default=str)),
        "curriculum": dataclasses.asdict(hook.config),
        "engine": env.physics.engine,
    }
    return env, hook, desc


def best_policy_keeper(directory: Path, hook, sac: SACConfig, args, top_dir: Path | None = None):
    """``policy_params_fn`` that writes the best final-stage actor so far to ``directory``
    (`mjxassembly.runs.best_policy_keeper` with `CurriculumHook.final_stage_score`, the worst
    hardware's success window). A resumed run starts from the score saved there, so the dir
    keeps the best of the whole run; with ``--keep-top K`` the K best in ``top_dir`` too."""
    from mjxassembly.runs import best_policy_keeper as keeper

    return keeper(directory, hook.final_stage_score, sac=sac, args=vars(args), task=args.task,
                  where=lambda: (len(hook.curriculum.stages) - 1, hook.insertions),
                  what="worst hardware window", top=args.keep_top,
                  top_dir=top_dir)


def _default_devices(sac: SACConfig) -> int:
    """All devices JAX sees, or the most that split the batches evenly (Pendulum's single env
    runs on one device of a multi-GPU host instead of stopping with a divisibility error)."""
    sizes = {name: getattr(sac, name) for name in SPLIT_FIELDS}
    n = sharding.max_devices(tuple(sizes.values()))
    if n < len(jax.devices()):
        logging.getLogger(__name__).info(
            "using %d of %d devices: %s must split evenly (pass --devices to choose)",
            n, len(jax.devices()), ", ".join(f"{k} {v}" for k, v in sizes.items()))
    return n


def _write_events(path: Path, history: list[dict], resumed_at: int | None) -> None:
    """The curriculum's event log of the whole run: on a resumed run, the earlier process's
    events up to the checkpoint, then this one's (its first event, the hook's "start", becomes
    "resume")."""
    events = list(history)
    if resumed_at is not None and path.is_file():
        earlier = [e for e in json.loads(path.read_text()) if e["env_steps"] <= resumed_at]
        if events and events[0]["event"] == "start":
            events[0] = {**events[0], "event": "resume"}
        events = earlier + events
    path.write_text(json.dumps(events, indent=2))


class StopRequest:
    """Set by SIGINT (Ctrl-C) or SIGTERM (``timeout``, a cluster's preemption): the run ends
    after the chunk in progress, with a checkpoint to ``--resume`` from. A second Ctrl-C
    stops at once (Python's KeyboardInterrupt; the last periodic checkpoint stays loadable).
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signal: int | None = None

    def __call__(self) -> bool:
        return self.signal is not None

    def _handle(self, signum, frame):
        if self.signal is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signal = signum
        logging.getLogger(__name__).warning(
            "%s: stopping after the chunk in progress, with a checkpoint (Ctrl-C again stops at "
            "once)", signal.Signals(signum).name)

    @contextlib.contextmanager
    def installed(self):
        """Handle the signals inside the block; the previous handlers come back after it. Off
        the main thread (where Python cannot set handlers) the block runs without them."""
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        try:
            yield self
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    logging.getLogger("absl").setLevel(logging.WARNING)  # Orbax's per-save chatter
    device = "gpu" if jax.default_backend() == "gpu" else "cpu"
    # this machine's choice, not the run's: a resumed or forked run does not take it from there
    compile_cache = args.compile_cache
    runs.use_compile_cache(compile_cache)
    if args.fork is not None:
        if args.resume is not None or args.run_dir is None:
            raise SystemExit("--fork needs --run-dir NEW (a new dir) and no --resume")
        given = _given_flags(argv if argv is not None else sys.argv[1:]) - _FORK_OWN
        step = fork_run(Path(args.fork), Path(args.run_dir), args.fork_step,
                        {k: getattr(args, k) for k in given})
        logging.getLogger(__name__).info("forked %s at env step %d into %s", args.fork, step,
                                         args.run_dir)
        args.resume = args.run_dir
    resume = args.resume is not None
    devices = args.devices  # a resumed run may use another device count
    if resume:
        from mjxassembly.runs import upgrade_args, upgrade_sac

        run_dir = Path(args.resume)
        config_path = run_dir / "config.json"
        if not config_path.is_file():
            raise SystemExit(f"--resume {run_dir}: no config.json there (not a run dir)")
        saved = json.loads(config_path.read_text())
        # The run continues with its own settings; only --steps may extend it.
        steps = args.steps if args.steps is not None else saved["sac"]["num_timesteps"]
        defaults = vars(_parser().parse_args([]))
        # Flags an older run did not have take the values it trained with, not today's defaults.
        args = argparse.Namespace(**{**defaults, **upgrade_args(saved["args"]), "steps": steps,
                                     "resume": str(run_dir), "devices": devices,
                                     "compile_cache": compile_cache})
        try:
            sac = SACConfig(**{**upgrade_sac(saved["sac"], f"--resume {run_dir}"),
                               "num_timesteps": steps})
        except ValueError as e:
            raise SystemExit(str(e)) from None
    else:
        name = "pendulum" if args.env == "pendulum" else args.task
        run_dir = Path(args.run_dir or f"runs/{name}-{time.strftime('%Y%m%d-%H%M%S')}")
        try:
            sac = _sac_config(args, args.env, device)
        except ValueError as e:  # a flag value SACConfig refuses: its message, no traceback
            raise SystemExit(f"train.py: {e}") from None
    if devices is None:
        devices = _default_devices(sac)
    env, hook, env_desc = _build_env(args, sac)
    if (args.keep_best or args.keep_top) and hook is None:
        raise SystemExit("--keep-best and --keep-top need the installation env (its curriculum's "
                         "final stage)")
    run_dir.mkdir(parents=True, exist_ok=True)
    record = {
        "args": vars(args),
        "sac": json.loads(json.dumps(dataclasses.asdict(sac))),
        **env_desc,
        "device": f"{jax.default_backend()}: {jax.devices()[0].device_kind}",
        "devices": devices,
        "command": " ".join(sys.argv),
    }
    if resume and "forked_from" in saved:
        record["forked_from"] = saved["forked_from"]
    (run_dir / "config.json").write_text(json.dumps(record, indent=2))

    csv_path = run_dir / "metrics.csv"
    checkpoint_dir = (run_dir / "checkpoints").absolute()
    start = 0
    if resume:
        from mjxassembly.memory import SACCheckpointer

        ckpt = SACCheckpointer(checkpoint_dir)
        start = ckpt.latest_step() or 0
        ckpt.close()
    bar = report.ProgressBar(total=sac.num_timesteps, initial=start)
    keep_until = start if resume else None  # a resume trains the steps after `start` again
    tb = report.TensorBoardSink(run_dir / "tb", keep_until=keep_until)
    sinks = report.fan_out(report.CSVSink(csv_path, keep_until=keep_until), tb, bar)
    stop = StopRequest()
    keep_best = (best_policy_keeper(run_dir / "best_policy", hook, sac, args, run_dir / "top_policies")
                 if args.keep_best or args.keep_top else None)
    try:
        with stop.installed():
            _, metrics = train(
                env, sac, progress_fn=sinks, checkpoint_dir=str(checkpoint_dir),
                resume=resume, hook=hook, run_info={"run": env_desc}, devices=devices, stop=stop,
                policy_params_fn=keep_best,
            )
    finally:
        bar.close()
        tb.close()
        if hook is not None and getattr(hook, "history", None):
            _write_events(run_dir / "curriculum_events.json", hook.history, keep_until)
    if not args.no_plots:
        title = "Pendulum-v1" if args.env == "pendulum" else f"Installation {args.task}"
        report.plot_sac_training(csv_path, run_dir, title=title)
    summary = {k: metrics[k] for k in sorted(metrics) if k.startswith("eval/")}
    summary["steps_per_second"] = metrics["steps_per_second"]
    if metrics.get("stopped"):
        summary["stopped_at"] = int(metrics["env_steps"])
        summary["continue_with"] = f"python train.py --resume {run_dir}"
    print(json.dumps({"run_dir": str(run_dir), **summary}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
