"""Task 1 (ramp) through the CGRLS curriculum, and the no-curriculum baseline (issue 5 exp. 1, 2);
``--task task2`` runs Task 2 (hinge track, operator, ramp; exp. 5) the same way.

Curriculum (exp. 1): ``train.py``'s Task 1 run -- `mjxassembly.sac.train` with a
`mjxassembly.curriculum.CurriculumHook` on the 8 stages of thesis Tables 3-4 / 3-5, reward R3,
the installation SAC defaults (400 x 300, 100-step terminal limit, temperature 0.1). Recorded:
wall time, each stage's entry (env steps at the end of the chunk it was entered in, its exact
episode count, wall seconds) and the success at the final stage. Thesis Sec. 4.3: about 98 %
at the final stage; issue 5 asks for >= 98 % within 15 minutes on one H100.

No curriculum (exp. 2, ``--no-curriculum``): the same training with every episode drawn from
Task 1's final stage from the start (thesis Fig. 29: about 0 % after 80,000 episodes).

    python benchmarks/curriculum_task1.py --steps 3000000 --time-budget 480 --out runs/task1
    python benchmarks/curriculum_task1.py --no-curriculum --steps 3000000 --time-budget 480 --out runs/task1
    python benchmarks/curriculum_task1.py --plot-only --out runs/task1
    python benchmarks/curriculum_task1.py --quick --out /tmp/task1   # CPU smoke test
    python benchmarks/curriculum_task1.py --compare runs/a runs/b --out runs/cmp   # runs side by side
    python benchmarks/curriculum_task1.py --task task2 --steps 4000000 --time-budget 420 \
        --final-eval 256 --out runs/task2   # GPU: Task 2 in one sitting, then 256 episodes each

Each run also writes its final actor to ``<out>/<mode>_policy/`` (about 1 MB,
`mjxassembly.runs.save_policy`): ``python evaluate.py <out>/curriculum_policy`` evaluates it
later, e.g. on a CPU after a GPU run (``--still-baseline``, ``--stochastic``, another stage).

``--final-eval N`` evaluates the policy at the run's end on the final stage, ``N`` fresh
episodes per hardware (`mjxassembly.runs.evaluate`, as ``evaluate.py`` does for a run dir:
deterministic, Wilson 95 % interval, end causes), since this script keeps no checkpoint; the
time budget does not include it (about one compile of the episode program plus the rollouts).

``--keep-best`` also keeps the actor of the chunk that scored best on the training episodes
(`mjxassembly.sac.BestPolicy` with `CurriculumHook.final_stage_score`: at the final stage, the
lowest of the per-hardware success windows), writes it to ``<out>/<mode>_best_policy/`` each
time a chunk beats it (`mjxassembly.runs.best_policy_keeper`: a run killed later leaves it) and,
with ``--final-eval``, evaluates it on the same fresh starts as the final actor. Task 2's
stage-11 windows trade the hardware against each other by 0.05-0.10, so the last actor may be
caught in one hardware's dip. ``--keep-top K`` also keeps the K best chunks' actors in
``<out>/<mode>_top_policies/step_<N>/`` (implies ``--keep-best``), for
``benchmarks/select_policy.py`` to pick among on fresh episodes.

``--time-budget`` (s, counted from the start of the script, compile included) ends the run
cleanly after the last chunk that fits and writes what exists. This script keeps no checkpoint
(it is sized for one GPU call). A run longer than one sitting goes through ``train.py``, which
trains the same program step for step (checked against this script's run to 488k env steps)
and resumes exactly: ``python train.py --task task1 --scripted-explore 0.5 --steps 1200000
--checkpoint-interval 40000 --run-dir DIR``, later ``python train.py --resume DIR``. Writes, per mode
(``curriculum`` / ``no_curriculum``), ``<out>/<mode>.csv`` (one row per chunk, with
``wall_seconds``) and ``<out>/<mode>.json`` (summary, stage entries, curriculum events), and
``<out>/<task>_curriculum.png``: success rate over the last 100 episodes vs episodes with the
stage changes marked (both modes if both ran) and the curriculum stage vs wall minutes
(per-hardware curves of a Task 2 run: ``benchmarks/task2_hardware.py <out>/curriculum.csv``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import sac_run

MODES = ("curriculum", "no_curriculum")


def final_stage_vector(curriculum):
    """Curriculum vector ``[144]`` of the last stage's first top task (Task 1 has one, the
    ramp), from `mjxassembly.curriculum.compile_tables` without spare stage slots."""
    from mjxassembly import curriculum as cgrls

    if len(curriculum.top_tasks) != 1:
        raise ValueError(f"{curriculum.name} has {len(curriculum.top_tasks)} top tasks; "
                         "the no-curriculum baseline pins one (Task 1)")
    tables = cgrls.compile_tables(curriculum, cgrls.CurriculumConfig(spare_stages=0))
    return tables.vectors[len(curriculum.stages) - 1, 0]


def last_100_score(window: int = 100):
    """`mjxassembly.sac.BestPolicy` score of a no-curriculum chunk: the success over the last
    ``window`` training episodes once that many have ended; None before."""
    def score(m):
        if m.get("training/window_episodes", 0.0) < window:
            return None
        rate = m.get("training/success_rate", float("nan"))
        return None if rate != rate else rate

    return score


def stage_entries(history, rows):
    """Stage entries from `CurriculumHook.history` events ("start", "advance", "insert") with
    the wall seconds of the chunk row with the same env step (``rows`` from `sac_run.Recorder`).
    Returns a list of dicts: stage, stage_name, event, env_steps, episodes, wall_seconds."""
    wall = {int(r["step"]): r["wall_seconds"] for r in rows}
    return [
        {"stage": e["stage"], "stage_name": e["stage_name"], "event": e["event"],
         "env_steps": e["env_steps"], "episodes": e["episodes"], "wall_seconds": wall.get(e["env_steps"])}
        for e in history if e["event"] in ("start", "advance", "insert")
    ]


def sac_config(args, gpu: bool):
    """The run's `SACConfig`: `sac_run.installation_sac_config` of the flags, with
    ``--lr-window`` as ``success_window`` (the episodes the thesis's LR rule reads: with a
    curriculum, the last ones of the current stage, at most the curriculum's window)."""
    import dataclasses

    config = sac_run.installation_sac_config(
        args.steps, args.num_envs, gpu, seed=args.seed, grad_updates=args.grad_updates,
        buffer_size=args.buffer_size, network=args.network, scripted_fraction=args.scripted_explore)
    return dataclasses.replace(config, success_window=args.lr_window)


def run(mode: str, args, t_script: float) -> dict:
    import jax

    from mjxassembly import curriculum as cgrls
    from mjxassembly import runs
    from mjxassembly.envs.installation_task import FAILURE_NAMES

    config = sac_config(args, jax.default_backend() == "gpu")
    num_envs = config.num_envs
    # the same flags -> InstallationConfig mapping as train.py's runs (R3, task observation)
    env = runs.installation_env(vars(args))
    task = cgrls.load(args.task)
    if mode == "curriculum":
        curriculum_config = cgrls.CurriculumConfig(
            new_task_explore_episodes=args.new_task_explore_episodes)
        hook = cgrls.CurriculumHook(task, curriculum_config, num_envs,
                                    set_curriculum=env.set_curriculum, causes=FAILURE_NAMES)
    else:
        hook = sac_run.fixed_hook(final_stage_vector(task))
    out = Path(args.out)
    keep = best = None
    if args.keep_best or args.keep_top:  # written on each improvement: a run killed later leaves it
        if mode == "curriculum":
            score, where = hook.final_stage_score, lambda: (len(hook.curriculum.stages) - 1,
                                                            hook.insertions)
        else:
            score, where = last_100_score(config.success_window), lambda: (len(task.stages) - 1, [])
        keep = runs.best_policy_keeper(out / f"{mode}_best_policy", score, sac=config,
                                       args=vars(args), task=args.task, where=where, resume=False,
                                       top=args.keep_top, top_dir=out / f"{mode}_top_policies")
        best = keep.best
    key = jax.random.PRNGKey(args.seed)
    compile_s = sac_run.precompile(env, config, hook, key)
    deadline = t_script + args.time_budget if args.time_budget else None
    rows, stopped, actor_params = sac_run.train_recorded(env, config, hook, key, out / f"{mode}.csv",
                                                         deadline, policy_params_fn=keep)
    last = rows[-1] if rows else {}
    result = {
        "mode": mode, "task": args.task, **sac_run.run_summary(rows, stopped, env, config, compile_s),
        "seed": args.seed, "hidden_sizes": list(config.hidden_sizes), "ur1_setback": args.ur1_setback,
        "lr_window": config.success_window,
        "approach_penalty": args.approach_penalty, "approach_speed_limit": args.approach_speed_limit,
        "approach_angular_limit": args.approach_angular_limit,
        "grad_updates_per_step": config.grad_updates_per_step,
        "env_steps_planned": config.num_timesteps,
        "eval_success_rate_latest": sac_run.last_value(rows, "eval/success_rate"),
    }
    if mode == "curriculum":
        n_stages = len(hook.curriculum.stages)
        at_final = int(last.get("curriculum/stage", -1)) == n_stages - 1
        final_rows = [r for r in rows if int(r.get("curriculum/stage", -1)) == n_stages - 1]
        reached_98 = sac_run.first_reaching(final_rows, "curriculum/success_rate", 0.98,
                                            "curriculum/window_episodes", hook.config.window)
        result.update({
            "stages": n_stages, "final_stage_reached": at_final,
            "final_stage_name": hook.curriculum.stages[-1].name,
            "stage_reached": hook.curriculum.stages[int(last.get("curriculum/stage", 0))].name,
            "final_stage_success_rate": last.get("curriculum/success_rate") if at_final else None,
            "final_stage_success_rate_per_hardware": {
                hw: last.get(f"curriculum/success_rate/{hw}") for hw in hook.curriculum.hardware
            } if at_final else None,
            "final_stage_window_episodes": last.get("curriculum/window_episodes") if at_final else None,
            "wall_seconds_to_98_at_final": reached_98["wall_seconds"] if reached_98 else None,
            "stage_entries": stage_entries(hook.history, rows),
            "curriculum_events": hook.history,
            "curriculum_config": {"success_threshold": hook.config.success_threshold,
                                  "window": hook.config.window,
                                  "stall_episodes": hook.config.stall_episodes,
                                  "new_task_explore": hook.config.new_task_explore,
                                  "new_task_explore_episodes": hook.config.new_task_explore_episodes},
        })
    # the actor alone (about 1 MB): `python evaluate.py <out>/<mode>_policy` later, on any
    # machine, since this script keeps no checkpoint (no curriculum: the final stage throughout)
    if mode == "curriculum":
        curriculum, stage = hook.curriculum, int(last.get("curriculum/stage", 0))
        insertions = list(hook.insertions)
    else:
        curriculum, stage, insertions = task, len(task.stages) - 1, []
    env_steps = int(last.get("step", 0))
    result["policy_dir"] = str(runs.save_policy(
        out / f"{mode}_policy", sac=config, args=vars(args), task=args.task, step=env_steps,
        stage=stage, insertions=insertions, actor_params=actor_params))
    if args.final_eval:
        result["final_eval"] = final_evaluation(env, config, actor_params, curriculum, env_steps,
                                                out, args.final_eval)
    if best is not None:
        result["best_policy"] = {"step": best.step,
                                 "score": None if best.step is None else best.value}
        if best.params is not None:
            what = ("its worst hardware's stage window" if mode == "curriculum"
                    else "its last-100 success")
            print(f"best chunk: env step {best.step}, score {best.value:.3f} ({what})")
            result["best_policy"]["policy_dir"] = str(out / f"{mode}_best_policy")  # kept's
            if args.final_eval:  # the same fresh starts as the final actor's: a paired comparison
                result["best_policy"]["final_eval"] = final_evaluation(
                    env, config, best.params, curriculum, best.step, out, args.final_eval)
    if args.keep_top:
        result["top_policies"] = [{"step": step, "score": value, "policy_dir": str(
            out / f"{mode}_top_policies" / f"step_{step}")} for value, step in keep.top]
    (out / f"{mode}.json").write_text(json.dumps(result, indent=2, default=float))
    return result


def final_evaluation(env, config, actor_params, curriculum, env_steps: int, out: Path,
                     episodes: int) -> dict:
    """`mjxassembly.runs.evaluate` of the run's final policy on ``curriculum``'s final stage,
    ``episodes`` per hardware, deterministic; printed as ``evaluate.py`` prints it."""
    from mjxassembly import runs

    t0 = time.perf_counter()
    run = runs.Run(out, env_steps, {}, config, env, actor_params, curriculum,
                   len(curriculum.stages) - 1)
    result = runs.evaluate(run, "final", episodes=episodes, num_envs=min(64, episodes))
    result["wall_seconds"] = time.perf_counter() - t0
    print(runs.format_evaluation(result))
    return result


TITLES = {"task1": "Task 1 (ramp), thesis Tables 3-4 / 3-5",
          "task2": "Task 2 (hinge track, operator, ramp), thesis Tables 3-6 / 3-7"}


def plot(out: Path, task: str = "task1") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjxassembly import curriculum as cgrls
    from mjxassembly import report

    data = {m: report.read_csv(out / f"{m}.csv") for m in MODES if (out / f"{m}.csv").exists()}
    fig, (ax, ax_stage) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [3, 2]})
    labels = {"curriculum": "CGRLS curriculum", "no_curriculum": "final stage only (no curriculum)"}
    for mode, d in data.items():
        ax.plot(d["training/episodes"], d["training/success_rate"], label=labels[mode])
    cur = data.get("curriculum")
    if cur is not None and "curriculum/stage_number" in cur:
        rows = [dict(zip(cur, vals)) for vals in zip(*cur.values())]
        steps, names = cgrls.stage_change_markers(rows, step_key="training/episodes")
        cgrls.plot_stage_markers(ax, steps[1:], names[1:])
        minutes = [w / 60 for w in cur["wall_seconds"]]
        ax_stage.step(minutes, cur["curriculum/stage_number"], where="post")
        ax_stage.set_xlabel("training wall time (min, compile excluded)")
        ax_stage.set_ylabel("curriculum stage")
        ax_stage.set_ylim(0.5, max(8.0, max(cur["curriculum/stage_number"])) + 0.5)
        ax_stage.grid(alpha=0.3)
    else:
        ax_stage.set_axis_off()
    report.success_axis(ax, "episodes", "success rate (last 100 episodes)", TITLES[task])
    if data:
        ax.legend(loc="lower right")
    fig.tight_layout()
    path = out / f"{task}_curriculum.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def run_label(summary: dict) -> str:
    """Legend label of a run from its ``<mode>.json``: the station (thesis or UR5e-1 setback),
    the seed and the envs."""
    sb = float(summary.get("ur1_setback") or 0.0)
    station = "thesis station" if sb == 0 else f"UR5e-1 setback {sb:g} m"
    return f"{station}, seed {summary.get('seed', '?')}, {summary.get('num_envs', '?')} envs"


def plot_compare(dirs, out: Path, mode: str = "curriculum", target: float = 0.98) -> Path:
    """Several runs' curricula side by side (``<dir>/<mode>.csv`` and ``.json`` of each): the
    stage's success window (`CurriculumHook`, the advancement window) and the stage, both
    against env steps, with the final-stage target dashed. Writes ``<out>/<task>_compare.png``
    (the runs' task, from their JSON; ``task1`` without one); runs of different tasks are an
    error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mjxassembly import report

    runs, tasks = [], set()
    for d in map(Path, dirs):
        csv_path, json_path = d / f"{mode}.csv", d / f"{mode}.json"
        if not csv_path.exists():
            raise FileNotFoundError(f"--compare: {csv_path} does not exist (a {mode} run's --out dir?)")
        summary = json.loads(json_path.read_text()) if json_path.exists() else {}
        tasks.add(summary.get("task", "task1"))
        runs.append((run_label(summary) if summary else d.name, report.read_csv(csv_path)))
    if len(tasks) > 1:
        raise ValueError(f"--compare: the runs trained different tasks ({', '.join(sorted(tasks))})")
    fig, (ax, ax_stage) = plt.subplots(1, 2, figsize=(12, 4.2), gridspec_kw={"width_ratios": [3, 2]})
    for label, d in runs:
        steps = [s / 1e3 for s in d["step"]]
        ax.plot(steps, d["curriculum/success_rate"], label=label)
        ax_stage.step(steps, d["curriculum/stage_number"], where="post", label=label)
    ax.axhline(target, color="grey", ls="--", lw=0.8)
    report.success_axis(ax, "env steps (thousands)", "success over the stage window",
                        "the curriculum's success window (1,000 episodes, restarted at each stage)")
    ax.legend(loc="lower right")
    ax_stage.set_xlabel("env steps (thousands)")
    ax_stage.set_ylabel("curriculum stage")
    ax_stage.grid(alpha=0.3)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{tasks.pop() if tasks else 'task1'}_compare.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    t_script = time.perf_counter()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--task", choices=("task1", "task2"), default="task1",
                   help="curriculum (thesis Tables 3-4/3-5 or 3-6/3-7); default task1")
    p.add_argument("--no-curriculum", action="store_true",
                   help="baseline: every episode from Task 1's final stage (exp. 2)")
    p.add_argument("--final-eval", type=int, default=0, metavar="N",
                   help="after training, evaluate the policy on N fresh final-stage episodes per "
                        "hardware (deterministic; outside the time budget); 0: none")
    p.add_argument("--keep-best", action="store_true",
                   help="also keep the actor of the chunk whose worst per-hardware success window "
                        "at the final stage was best (no curriculum: the best last-100 window), "
                        "as <out>/<mode>_best_policy/, and evaluate it too with --final-eval")
    p.add_argument("--steps", type=int, default=3_000_000, help="env steps (rounded up to whole chunks)")
    p.add_argument("--time-budget", type=float,
                   help="wall seconds from the script's start (compile included) after which the "
                        "run stops cleanly at a chunk end")
    sac_run.add_training_arguments(p)
    from mjxassembly.runs import (add_approach_arguments, add_keep_top_argument,
                                  add_ur1_setback_argument, count)

    add_approach_arguments(p)
    add_ur1_setback_argument(p)
    add_keep_top_argument(p, "<out>/<mode>_top_policies")
    p.add_argument("--lr-window", type=int, default=100, metavar="N",
                   help="episodes whose success rate the LR rule compares with 0.75 and 0.95 "
                        "(SACConfig.success_window; default 100, the thesis's; with the "
                        "curriculum the last N of the current stage, N <= its 1,000-episode window)")
    from mjxassembly.curriculum import CurriculumConfig

    p.add_argument("--new-task-explore-episodes", type=count, metavar="N",
                   default=CurriculumConfig.new_task_explore_episodes,
                   help="a top task entering after the first stage (Task 2's ramp) stops exploring "
                        "after N of its episodes even without its 10 successes "
                        "(CurriculumConfig.new_task_explore_episodes; default %(default)s; 0: no bound)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default="runs/task1_curriculum", help="output dir")
    p.add_argument("--plot-only", action="store_true", help="only redraw the figure from the CSVs")
    p.add_argument("--compare", nargs="+", metavar="DIR",
                   help="only draw these runs' curricula side by side (their --out dirs) into "
                        "<out>/<task>_compare.png")
    p.add_argument("--quick", action="store_true",
                   help="CPU smoke test: 400 steps, 4 envs, c engine, 2 gradient steps, 4k buffer")
    args = sac_run.parse_training_args(p, argv)
    if args.quick:
        args.steps, args.num_envs, args.engine = 400, 4, "c"
        args.grad_updates, args.buffer_size = 2, 4096
    if args.time_budget is not None and args.time_budget <= 0:
        p.error(f"--time-budget must be > 0, got {args.time_budget}")
    if args.final_eval < 0:
        p.error(f"--final-eval must be >= 0 episodes, got {args.final_eval}")

    window = CurriculumConfig().window  # the stage window the LR rule reads with the curriculum
    if args.no_curriculum and args.lr_window < 1:
        p.error(f"--lr-window must be >= 1 episode, got {args.lr_window}")
    if not args.no_curriculum and not 1 <= args.lr_window <= window:
        p.error(f"--lr-window must be 1-{window} episodes (the curriculum's stage window), "
                f"got {args.lr_window}")
    if args.no_curriculum and args.task != "task1":
        p.error("--no-curriculum is Task 1's baseline (one top task); use --task task1")
    out = Path(args.out)
    if args.compare:
        print(plot_compare(args.compare, out, "no_curriculum" if args.no_curriculum else "curriculum"))
        return 0
    out.mkdir(parents=True, exist_ok=True)
    if not args.plot_only:
        mode = "no_curriculum" if args.no_curriculum else "curriculum"
        r = run(mode, args, t_script)
        sr = r["success_rate_last_100"]
        line = (f"{mode}: {r['env_steps']} env steps, {r['episodes']:.0f} episodes, "
                f"success (last 100) {sr if sr is None else round(sr, 3)}, "
                f"train {r['train_wall_seconds']:.0f} s + compile {r['compile_seconds']:.0f} s, "
                f"{r['steps_per_second']:.0f} steps/s" + (" [time budget]" if r["stopped_by_time_budget"] else ""))
        print(line)
        if mode == "curriculum":
            print(f"{'stage':>6} {'event':>8} {'env steps':>10} {'episodes':>9} {'wall s':>7}")
            for e in r["stage_entries"]:
                w = "" if e["wall_seconds"] is None else f"{e['wall_seconds']:.0f}"
                print(f"{e['stage_name']:>6} {e['event']:>8} {e['env_steps']:>10} {e['episodes']:>9} {w:>7}")
            print(f"reached stage {r['stage_reached']} of {r['final_stage_name']}; final-stage success "
                  f"{r['final_stage_success_rate']} over {r['final_stage_window_episodes']} episodes")
            per_hw = r["final_stage_success_rate_per_hardware"] or {}
            if len(per_hw) > 1:
                print("final-stage window per hardware: " + ", ".join(
                    f"{hw} {v:.3f}" for hw, v in per_hw.items() if v is not None))
    print(plot(out, args.task))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
