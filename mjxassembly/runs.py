"""Trained runs of ``train.py``: load the policy of a run dir and measure it.

A run dir (``train.py --run-dir``) holds ``config.json`` (the flags, the `SACConfig`, the env
settings) and Orbax checkpoints of the whole training state. :func:`load_run` rebuilds the
env from the first and restores only what a policy needs from the second (the actor's
parameters and, for a curriculum run, the curriculum's state; not the replay buffer), so a
run trained on a GPU loads on a laptop CPU:

    run = runs.load_run("runs/task2-20261214-1200")           # newest checkpoint, engine by device
    action = run.policy(obs)                                  # deterministic: tanh of the mean
    result = runs.evaluate(run, stage="final", episodes=256)  # success per hardware

``python evaluate.py RUN_DIR`` is the command-line form (a table per hardware, JSON with
``--out``); ``python -m mjxassembly.render rollout --run RUN_DIR`` renders the policy.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path
from typing import Any, Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

Policy = Callable[..., jax.Array]


def upgrade_args(args: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of a run's saved ``train.py`` flags in today's terms: runs from before
    ``--shaping-target`` trained on Eq. 3-9's nearest connector, and runs from before
    ``--connector-order`` had ``--shuffle-connectors on|off`` (``shuffle`` / ``fixed``)."""
    out = dict(args)
    out.setdefault("shaping_target", "nearest")
    if "connector_order" not in out:
        shuffled = out.pop("shuffle_connectors", "on") == "on"
        out["connector_order"] = "shuffle" if shuffled else "fixed"
    return out


RETIRED_SAC_FIELDS = {"cond_free_epochs": (False,), "batched_critics": (True, False),
                      "merged_passes": (False, True), "grad_scan_unroll": None}
"""`SACConfig` fields that runs saved and that are gone, with the values today's code can
continue (the first is how it trains; None: any value). ``cond_free_epochs``: a second chunk
program without the epoch's two ``lax.cond``, removed when the H200 measured no gain.
``batched_critics``: the twin critics' layers as one batched matmul, now the only form; the
per-critic form (False) has the same parameters, so its runs go on in the batched one (other
float rounding). ``merged_passes``: a gradient step from fewer, larger network passes, removed
when the H100 measured it 2 % slower; the same arithmetic and parameters, so its runs go on in
the plain step (other float rounding). ``grad_scan_unroll``: the ``unroll`` of the epoch's
gradient scan, removed when the H200 measured no gain at 4 or 32; the same updates at any
value, so every run goes on rolled. All in benchmarks/RESULTS.md, "SAC vs Brax SAC"."""


def upgrade_sac(fields: Mapping[str, Any], where: str = "run",
                continuing: bool = True) -> dict[str, Any]:
    """A copy of a run's saved ``SACConfig`` fields without the `RETIRED_SAC_FIELDS`.

    ``continuing``: the run trains on (``train.py --resume``), so a retired field must hold a
    value today's code can continue; False (evaluation, which does not train) drops them
    whatever their value (none of them shapes the actor).

    Raises:
      ValueError: naming ``where``, when continuing a run whose retired field holds a value
        today's code cannot continue, or for a field this version's `SACConfig` does not
        know (a run saved by a newer version: read with defaults, its networks could differ).
    """
    from mjxassembly.sac import SACConfig

    out = dict(fields)
    for name, values in RETIRED_SAC_FIELDS.items():
        if name not in out:
            continue
        value = out.pop(name)
        if values is not None and value not in values and continuing:
            raise ValueError(f"{where}: trained with SACConfig.{name}={fields[name]!r}, a setting "
                             f"this version no longer has (it trains as {name}={values[0]!r})")
    unknown = sorted(set(out) - {f.name for f in dataclasses.fields(SACConfig)})
    if unknown:
        raise ValueError(f"{where}: saved with SACConfig fields this version does not have: "
                         f"{', '.join(unknown)} (saved by a newer mjxassembly?)")
    return out


def add_ur1_setback_argument(parser, note: str = "") -> None:
    """Add ``--ur1-setback M`` (`InstallationConfig.ur1_setback`, default 0 = the thesis's
    station) to an ``argparse`` parser; ``note`` ends its help (e.g. when it applies). The
    range is checked where the env is built (`mjxassembly.scene.check_ur1_setback`)."""
    from mjxassembly.scene import UR1_SETBACK_MAX

    parser.add_argument(
        "--ur1-setback", type=float, default=0.0, metavar="M",
        help=f"move UR5e-1's base M metres (0-{UR1_SETBACK_MAX:g}) away from the frame, beyond the "
             "thesis's 1 m spacing (InstallationConfig.ur1_setback; 0: the thesis's station)"
             + (f"; {note}" if note else ""))


def add_connector_order_argument(parser, note: str = "") -> None:
    """Add ``--connector-order shuffle|sorted|fixed`` (`InstallationConfig.connector_order`,
    default ``shuffle`` = the thesis's) to an ``argparse`` parser; ``note`` ends its help."""
    from mjxassembly.envs.installation import CONNECTOR_ORDERS

    parser.add_argument(
        "--connector-order", choices=CONNECTOR_ORDERS, default="shuffle",
        help="order of the 29 connector rows of every observation: 'shuffle' = a new random "
             "order every step (thesis Sec. 3.4.5), 'sorted' = nearest first, 'fixed' = the "
             "scene's (see InstallationConfig.connector_order)" + (f"; {note}" if note else ""))


def non_negative(text: str) -> float:
    """``argparse`` type of a finite float >= 0 (a penalty weight, a speed cap)."""
    import argparse

    value = float(text)
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


def count(text: str) -> int:
    """``argparse`` type of an integer >= 0 (a number of actors kept, of episodes)."""
    import argparse

    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0, got {text}")
    return value


def add_keep_top_argument(parser, directory: str) -> None:
    """Add ``--keep-top K`` (`best_policy_keeper`'s ``top``; its dirs under ``directory``)."""
    parser.add_argument("--keep-top", type=count, default=0, metavar="K",
                        help="also keep the actors of the K chunks with the best final-stage "
                             f"score, as policy dirs {directory}/step_<env step>/, to pick among "
                             "on fresh episodes (benchmarks/select_policy.py; implies "
                             "--keep-best); 0 (default): none")


def add_approach_arguments(parser, evaluation: bool = False) -> None:
    """Add ``--approach-penalty W``, ``--approach-speed-limit V`` and ``--approach-angular-limit
    W`` (`InstallationConfig.approach_penalty`, ``approach_speed_limit``,
    ``approach_angular_limit``; default 0 = off, the thesis) to an ``argparse`` parser.
    ``evaluation``: only the two caps, default None = as the run trained (`EVAL_ENV_FIELDS`,
    for `load_run`'s ``env_changes``)."""
    note = "default: as the run trained" if evaluation else "not the thesis; default 0: off"
    default = None if evaluation else 0.0
    if not evaluation:
        parser.add_argument(
            "--approach-penalty", type=non_negative, default=0.0, metavar="W",
            help="per-step penalty weight for the tool approaching the hardware fast, against "
                 f"cup crashes ({note}; InstallationConfig.approach_penalty)")
    parser.add_argument(
        "--approach-speed-limit", type=non_negative, default=default, metavar="V",
        help="cap UR5e-1's linear tool speed at V m/s within 50 mm of the hardware's connectors "
             f"({note}; 0: off; InstallationConfig.approach_speed_limit)")
    parser.add_argument(
        "--approach-angular-limit", type=non_negative, default=default, metavar="W",
        help=f"cap UR5e-1's angular tool speed at W rad/s there ({note}; 0: off; "
             "InstallationConfig.approach_angular_limit)")


DEFAULT_COMPILE_CACHE = "~/.cache/mjxassembly/jax"
"""Where ``train.py`` keeps compiled programs on a GPU unless told otherwise."""


def add_compile_cache_argument(parser) -> None:
    """``--compile-cache DIR|off`` (``train.py``; read by `use_compile_cache`)."""
    parser.add_argument(
        "--compile-cache", metavar="DIR",
        help="keep XLA's compiled programs in DIR (JAX's persistent compilation cache), so a "
             "second run or a --resume of the same settings reuses them instead of compiling "
             "again (the installation env compiles for 1.5-3 minutes on a GPU); 'off' to "
             "compile afresh. Default: "
             f"{DEFAULT_COMPILE_CACHE} on a GPU, off on the CPU, where JAX does not cache the "
             "`c` engine's programs (they call back into MuJoCo C); without the flag, a "
             "JAX_COMPILATION_CACHE_DIR set in the environment is used as it is")


def use_compile_cache(directory: str | Path | None = None) -> str | None:
    """Point JAX's persistent compilation cache at ``directory`` (``~`` expanded, created);
    ``"off"``: no cache, also where ``JAX_COMPILATION_CACHE_DIR`` set one; None: the default,
    `DEFAULT_COMPILE_CACHE` on a GPU unless the environment chose one, JAX's setting left
    alone otherwise. Takes effect for the programs compiled after the call, also in a process
    that compiled before (the cache is re-initialised). Programs that compile in under JAX's
    ``jax_persistent_cache_min_compile_time_secs`` (1 s) or call back into Python (the `c`
    engine) are not stored. Returns the directory used, or None.

    Raises:
        SystemExit: a ``directory`` given cannot be created. The default dir that cannot be
            (e.g. under a read-only home) only logs a warning and leaves the cache off."""
    required = directory is not None
    if directory is None:
        directory = _default_compile_cache()
        if directory is None:
            return None
    from jax.experimental.compilation_cache import compilation_cache

    path = None
    if str(directory) != "off":
        path = Path(directory).expanduser()
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            if required:
                raise SystemExit(f"--compile-cache {directory}: cannot create it ({err})") from None
            import logging

            logging.getLogger(__name__).warning(
                "no compile cache: cannot create %s (%s); pass --compile-cache DIR", path, err)
            path = None
    jax.config.update("jax_compilation_cache_dir", None if path is None else str(path))
    compilation_cache.reset_cache()
    return None if path is None else str(path)


def _default_compile_cache() -> str | None:
    """`DEFAULT_COMPILE_CACHE` on a GPU, None (no cache) on the CPU or where the environment
    already chose one (``JAX_COMPILATION_CACHE_DIR``)."""
    if jax.config.jax_compilation_cache_dir or jax.default_backend() != "gpu":
        return None
    return DEFAULT_COMPILE_CACHE


def installation_env(args: Mapping[str, Any], engine: str | None = None,
                     changes: Mapping[str, Any] | None = None):
    """The `InstallationEnv` of a run's flags (``train.py``'s, as saved in ``config.json``
    under ``"args"``, older ones read by `upgrade_args`); ``engine`` overrides the run's (None:
    the run's, which None itself means by device); ``changes``: `InstallationConfig` fields set
    other than the flags say (e.g. ``approach_speed_limit``: a policy evaluated under another
    setting than it trained with; ValueError for an unknown field)."""
    from mjxassembly.envs.installation import InstallationConfig, InstallationEnv

    unknown = set(changes or ()) - {f.name for f in dataclasses.fields(InstallationConfig)}
    if unknown:
        raise ValueError(f"not InstallationConfig fields: {sorted(unknown)}")
    config = installation_config(args, engine)
    return InstallationEnv(dataclasses.replace(config, **changes) if changes else config)


def installation_config(args: Mapping[str, Any], engine: str | None = None):
    """The `InstallationConfig` a run's flags describe (`installation_env` without building
    the env)."""
    from mjxassembly.envs.installation import InstallationConfig

    args = upgrade_args(args)
    return InstallationConfig(
        engine=engine if engine is not None else args.get("engine"),
        reward=args.get("reward", "r3"),
        connector_order=args["connector_order"],
        observation=args.get("observation", "task"),
        frame=args.get("frame", "world"),
        shaping_target=args["shaping_target"],
        singularity_penalty=args.get("singularity_penalty", 0.0),
        approach_penalty=args.get("approach_penalty", 0.0),
        approach_speed_limit=args.get("approach_speed_limit", 0.0),
        approach_angular_limit=args.get("approach_angular_limit", 0.0),
        ur1_setback=args.get("ur1_setback", 0.0),
    )


@dataclasses.dataclass(frozen=True)
class Run:
    """A trained run, loaded by :func:`load_run`.

    Attributes:
        run_dir: the run dir.
        step: env step of the checkpoint loaded.
        record: ``config.json`` as written by ``train.py``.
        sac: the run's `SACConfig`.
        env: the env it trained (unbatched; `InstallationEnv` or `PendulumEnv`).
        actor_params: the actor's parameters at ``step``.
        curriculum: the run's `Curriculum` with the stall insertions made up to ``step``
            (None without one).
        stage: index of the curriculum stage the run was in at ``step`` (None without one).
    """

    run_dir: Path
    step: int
    record: dict
    sac: Any
    env: Any
    actor_params: Any
    curriculum: Any = None
    stage: int | None = None

    def policy(self, obs: jax.Array, key: jax.Array | None = None) -> jax.Array:
        """Actions in [-1, 1] for ``obs [..., O]``: tanh of the mean without a key (as the
        training's evaluations), a sample of the squashed Gaussian with one."""
        return _inference(self.sac, self.env)(self.actor_params, obs, key)

    def stage_name(self, index: int) -> str:
        return self.curriculum.stages[index].name


def _sac_config(record: Mapping[str, Any], where: str | Path = "run"):
    """The `SACConfig` saved under ``record["sac"]`` for evaluation (fields it lacks take their
    defaults; `upgrade_sac` with ``continuing=False``, whose ``ValueError`` names ``where``)."""
    from mjxassembly.sac import SACConfig

    saved = upgrade_sac(record["sac"], str(where), continuing=False)
    return SACConfig(**{k: tuple(v) if isinstance(v, list) else v   # JSON turned tuples into lists
                        for k, v in saved.items()})


def _inference(sac, env) -> Policy:
    from mjxassembly.sac import make_inference_fn

    return make_inference_fn(sac, env.observation_size, env.action_size)


def load_run(run_dir: str | Path, step: int | None = None, engine: str | None = None,
             env_changes: Mapping[str, Any] | None = None) -> Run:
    """Load the policy of a ``train.py`` run dir at checkpoint ``step`` (default: the newest),
    or of a policy dir (:func:`save_policy`; ``step`` must then be its own or None).

    ``engine``: physics engine of the rebuilt env (None: the run's setting, i.e. by device
    unless the run forced one). ``env_changes``: `InstallationConfig` fields the env is built
    with other than the run trained with (`installation_env`'s ``changes``; installation runs
    only).

    Raises:
        CheckpointError: not a run dir, no checkpoint, or no checkpoint at ``step``; the
            message names the run dir and the steps there are.
        ValueError: ``env_changes`` that are not valid `InstallationConfig` fields or values,
            or any for a Pendulum run; a saved SAC config with fields this version lacks.
    """
    from mjxassembly.memory import CheckpointError, SACCheckpointer

    run_dir = Path(run_dir)
    if (run_dir / POLICY_FILE).is_file():
        return _load_policy(run_dir, step, engine, env_changes)
    config_path = run_dir / "config.json"
    if not config_path.is_file():
        raise CheckpointError(f"{run_dir}: no config.json there (not a train.py run dir)")
    record = json.loads(config_path.read_text())
    sac = _sac_config(record, run_dir)
    args = record.get("args", {})
    is_installation = record.get("env", args.get("env")) == "installation"
    parts = (("actor_params",), ("extra", "state")) if is_installation else (("actor_params",),)
    ckpt = SACCheckpointer(run_dir / "checkpoints")
    try:
        steps = ckpt.all_steps()
        if step is not None and step not in steps:
            raise CheckpointError(f"run dir {run_dir} has no checkpoint at env step {step} "
                                  f"(there are: {sorted(steps)})")
        step, restored = ckpt.restore_parts(parts, step)
    finally:
        ckpt.close()

    if not is_installation:
        from mjxassembly.envs.pendulum import PendulumEnv

        if env_changes:
            raise ValueError(f"{run_dir}: env settings apply to installation runs only")
        return Run(run_dir, int(step), record, sac, PendulumEnv(), restored["actor_params"])
    from mjxassembly import curriculum as cgrls

    env = installation_env(args, engine, env_changes)
    cstate = restored["extra"]["state"]
    curriculum = cgrls.with_insertions(cgrls.load(record.get("task", args.get("task", "task1"))),
                                       cstate["insertions"])
    return Run(run_dir, int(step), record, sac, env, restored["actor_params"], curriculum,
               int(cstate["stage"]))


POLICY_FILE = "policy.json"
"""A policy dir (:func:`save_policy`) holds this file and ``actor.msgpack``; `load_run` reads it
as it reads a run dir (``evaluate.py DIR`` works on either)."""


EVAL_ENV_FIELDS = ("approach_speed_limit", "approach_angular_limit")
"""`InstallationConfig` fields ``evaluate.py`` and ``benchmarks/crash_steps.py`` may set other
than the run trained with (``add_approach_arguments(parser, evaluation=True)``)."""


def env_changes(args) -> dict[str, Any]:
    """The `EVAL_ENV_FIELDS` an ``argparse`` namespace sets (not None), for `load_run`."""
    return {k: getattr(args, k) for k in EVAL_ENV_FIELDS if getattr(args, k, None) is not None}


def save_policy(directory: str | Path, *, sac, args: Mapping[str, Any], task: str, step: int,
                stage: int, insertions: list[int], actor_params,
                extra: Mapping[str, Any] | None = None) -> Path:
    """Write the actor of an installation run without its checkpoint: ``actor.msgpack`` (the
    parameters, `flax.serialization`) and ``policy.json`` (the flags that build the env, the
    `SACConfig`, the curriculum ``task`` with its stall ``insertions`` and the ``stage`` and
    env ``step`` it reached). About 1 MB for 400 x 300, where a checkpoint with its replay buffer
    is gigabytes: what a GPU run brings back to be evaluated on a CPU. ``extra``: more fields
    for ``policy.json`` (e.g. the ``score`` a kept best actor had). Returns the dir."""
    from flax import serialization

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "actor.msgpack").write_bytes(serialization.to_bytes(jax.device_get(actor_params)))
    record = {"env": "installation", "task": task, "step": int(step), "stage": int(stage),
              "insertions": [int(i) for i in insertions], "args": dict(args),
              "sac": dataclasses.asdict(sac), **dict(extra or {})}
    (directory / POLICY_FILE).write_text(json.dumps(record, indent=2, default=str))
    return directory


def script_result(name: str, args, compute: Callable[[dict], dict],
                  describe: Callable[[dict], str]) -> int:
    """The shared end of the evaluation scripts (``evaluate.py``, ``benchmarks/crash_steps.py``,
    ``benchmarks/select_policy.py``): ``compute(env_changes(args))`` into a result dict, a
    `CheckpointError` or ValueError as a one-line exit naming the script, the env changes
    recorded in the result, ``describe(result)`` printed and the result written as JSON to
    ``args.out`` if given. Returns the exit status."""
    from mjxassembly.memory import CheckpointError

    try:
        changes = env_changes(args)
        result = compute(changes)
    except (CheckpointError, ValueError) as err:
        raise SystemExit(f"{name}: {err}") from None
    result.update(changes)  # what the evaluation changed of the run's env
    print(describe(result))
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))
    return 0


def best_policy_keeper(directory: str | Path, score: Callable[[Mapping[str, float]], float | None],
                       *, sac, args: Mapping[str, Any], task: str,
                       where: Callable[[], tuple[int, list[int]]], resume: bool = True,
                       what: str = "score", top: int = 0, top_dir: str | Path | None = None):
    """A ``policy_params_fn`` for `mjxassembly.sac.train` that keeps the actor of the chunk
    that scored best so far (`mjxassembly.sac.BestPolicy` with ``score``) and writes it to
    ``directory`` as a policy dir (:func:`save_policy`, with its ``score``) each time a chunk
    beats it, so a run killed later still leaves it. ``where()`` gives the curriculum stage
    and stall insertions to record at that moment. ``resume``: start from the score a
    previous run saved there (the dir then keeps the best of the whole run); otherwise an
    old dir there is overwritten by the first qualifying chunk. The score comes from the
    training episodes: evaluate the kept actor on fresh ones (``evaluate.py``) before
    reporting it. The returned callable's ``best`` is the `BestPolicy`.

    ``top`` > 0 also keeps the actors of the ``top`` best-scoring chunks, each as a policy dir
    ``top_dir/step_<env step>`` (with its ``score``); a dir is removed when ``top`` better ones
    exist (the lowest score goes first, the earliest among equal ones). The best of many
    noisy training windows is biased upwards, and chunks of one run differ by more than their
    windows' sampling noise: ``benchmarks/select_policy.py`` picks among them on fresh
    episodes, and the pick is then measured on others."""
    import logging
    import shutil

    from mjxassembly.sac import BestPolicy

    if not isinstance(top, int) or isinstance(top, bool) or top < 0:
        raise ValueError(f"top must be a non-negative int, got {top!r}")
    if top and top_dir is None:
        raise ValueError("top > 0 needs a top_dir")
    directory = Path(directory)
    best = BestPolicy(score)
    record = directory / POLICY_FILE
    if resume and record.is_file():
        saved = json.loads(record.read_text())
        best.value, best.step = float(saved.get("score", -math.inf)), int(saved["step"])
    kept: list[tuple[float, int]] = []  # (score, env step) of the dirs in top_dir
    if top:
        top_dir = Path(top_dir)
        if not resume:
            shutil.rmtree(top_dir, ignore_errors=True)
        for f in sorted(top_dir.glob(f"step_*/{POLICY_FILE}")):
            saved = json.loads(f.read_text())
            kept.append((float(saved.get("score", -math.inf)), int(saved["step"])))

    def keep_top(env_steps: int, metrics, actor_params) -> None:
        value = score(metrics)
        if value is None or not math.isfinite(value):
            return
        if len(kept) >= top and not value > min(kept)[0]:
            return
        stage, insertions = where()
        save_policy(top_dir / f"step_{int(env_steps)}", sac=sac, args=args, task=task,
                    step=env_steps, stage=stage, insertions=insertions,
                    actor_params=actor_params, extra={"score": float(value)})
        kept.append((float(value), int(env_steps)))
        kept.sort()
        while len(kept) > top:
            shutil.rmtree(top_dir / f"step_{kept.pop(0)[1]}", ignore_errors=True)

    def keep(env_steps: int, metrics, actor_params) -> None:
        if top:
            keep_top(env_steps, metrics, actor_params)
        before = best.step
        best(env_steps, metrics, actor_params)
        if best.step == before:
            return
        stage, insertions = where()
        save_policy(directory, sac=sac, args=args, task=task, step=best.step, stage=stage,
                    insertions=insertions, actor_params=best.params, extra={"score": best.value})
        logging.getLogger(__name__).info("env step %d: best actor so far (%s %.3f) -> %s",
                                         best.step, what, best.value, directory)

    keep.best = best
    keep.top = kept
    return keep


def _read_policy(directory: Path):
    """``(record, actor_params, curriculum)`` of a policy dir (:func:`save_policy`)."""
    from flax import serialization

    from mjxassembly import curriculum as cgrls

    record = json.loads((directory / POLICY_FILE).read_text())
    params = serialization.msgpack_restore((directory / "actor.msgpack").read_bytes())
    curriculum = cgrls.with_insertions(cgrls.load(record["task"]), record["insertions"])
    return record, jax.tree.map(jnp.asarray, params), curriculum


def _load_policy(directory: Path, step: int | None, engine: str | None,
                 env_changes: Mapping[str, Any] | None) -> Run:
    from mjxassembly.memory import CheckpointError

    record, params, curriculum = _read_policy(directory)
    if step is not None and step != record["step"]:
        raise CheckpointError(f"policy dir {directory} holds env step {record['step']} only, not {step}")
    return Run(directory, int(record["step"]), record, _sac_config(record, directory),
               installation_env(record["args"], engine, env_changes), params, curriculum,
               int(record["stage"]))


def with_policy(run: Run, directory: str | Path) -> Run:
    """``run`` with the actor of another policy dir of the same run (same env flags, SAC
    config and curriculum task; e.g. one of `best_policy_keeper`'s ``top_dir``): its env and
    so its compiled evaluation are reused, where `load_run` would build and compile anew.

    Raises:
        ValueError: ``directory`` holds no policy dir, or one of another run.
    """
    directory = Path(directory)
    if not (directory / POLICY_FILE).is_file():
        raise ValueError(f"{directory}: no {POLICY_FILE} there (not a policy dir)")
    record, params, curriculum = _read_policy(directory)
    if run.curriculum is None:
        raise ValueError(f"{run.run_dir}: not an installation run")
    task_of = lambda r: r.get("task", r.get("args", {}).get("task"))  # noqa: E731 (train.py: in args)
    same = {"task": task_of(record) == task_of(run.record),
            "SAC config": _sac_config(record, directory) == run.sac,
            "env flags": installation_config(record["args"]) == installation_config(run.record["args"])}
    if not all(same.values()):
        raise ValueError(f"{directory}: another run than {run.run_dir} (its "
                         f"{', '.join(k for k, v in same.items() if not v)} differ)")
    return dataclasses.replace(run, run_dir=directory, step=int(record["step"]), record=record,
                               actor_params=params, curriculum=curriculum, stage=int(record["stage"]))


def resolve_stage(run: Run, stage: str | int | None) -> int:
    """Stage index for ``stage``: None or ``"current"`` = the run's, ``"final"`` = the last,
    a stage name (``"8"``, ``"5.5"``) or an int index."""
    names = [s.name for s in run.curriculum.stages]
    if stage is None or stage == "current":
        return run.stage
    if stage == "final":
        return len(names) - 1
    if isinstance(stage, int):
        if not 0 <= stage < len(names):
            raise ValueError(f"stage index {stage} outside 0..{len(names) - 1}")
        return stage
    if str(stage) in names:
        return names.index(str(stage))
    raise ValueError(f"unknown stage {stage!r}: the run's stages are {', '.join(names)} "
                     "(or 'current', 'final')")


def stage_vectors(run: Run, stage: str | int | None = "final") -> dict[str, jax.Array]:
    """Hardware name -> the env's curriculum vector ``[144]`` of ``stage`` (see
    :func:`resolve_stage`), for each hardware the stage trains (its active top tasks)."""
    from mjxassembly import curriculum as cgrls

    index = resolve_stage(run, stage)
    tables = cgrls.compile_tables(run.curriculum, cgrls.CurriculumConfig())
    active = np.asarray(tables.active[index])
    return {name: jnp.asarray(tables.vectors[index, t])
            for t, name in enumerate(run.curriculum.hardware) if active[t]}


def evaluate(run: Run, stage: str | int | None = "final", episodes: int = 256,
             num_envs: int = 64, deterministic: bool = True, seed: int = 0,
             still_baseline: bool = False,
             progress: Callable[[str], None] | None = None) -> dict:
    """The policy's outcome on fresh episodes, per hardware of ``stage`` (curriculum runs; see
    :func:`resolve_stage`) or overall (Pendulum).

    Each hardware the stage trains (its active top tasks) gets ``episodes`` episodes, drawn
    from that stage's sub-curricula (no replay of earlier stages), run in rounds of
    ``num_envs`` envs for one episode each (``episode_length`` steps at most).

    ``still_baseline`` also runs the same starts with UR5e-1 held still (zero actions), which
    tells the collisions UR5e-2's scripted move would cause anyway from those the policy
    makes: per hardware, ``"still_arm": {"collision_rate"`` (share of starts where the still
    arm is hit or touches something), ``"median_collision_step"`` (over those),
    ``"success_if_hit"``, ``"success_otherwise"`` (the policy's success rate on the starts
    where the still arm collides, and on the others; None where there are none)``}``.

    Returns:
        ``{"run_dir", "step", "stage", "deterministic", "episodes", "hardware": {name:
        {"episodes", "invalid_starts", "success_rate", "success_ci95", "causes": {cause: share},
        "collisions": {"<group>-<group>": share of episodes that collided so}, "ik_failures":
        {"ur1" | "ur2": share of episodes that ended without IK for that arm}, "mean_length",
        "mean_return", "collision_distance_mm", "cup_crash_distance_mm", "by_start"}}}``
        (Pendulum: ``"return"`` instead of ``"hardware"``). ``invalid_starts``: resets that
        found no valid start in ``reset_rounds x reset_candidates`` draws (left out of every
        other entry, whose ``episodes`` are the rest). ``success_ci95`` is the Wilson 95 % interval;
        ``collision_distance_mm`` the quartiles ``[25, 50, 75 %]`` of the tool's distance to
        the nearest connector in the step before each collision (None without collisions):
        how close the collisions came to success (``"success_distance_mm"``), and
        ``cup_crash_distance_mm`` the same for the episodes that ended in a cup crash;
        ``by_start`` the success per target screw point (0-based, as observed) and by whether
        UR5e-2 moves (its scripted LIN longer than `UR2_MOVES_M`): ``{"target_screw" | "ur2_moves": {value:
        {"episodes", "success_rate"}}}``.
    """
    if episodes < 1 or num_envs < 1:
        raise ValueError(f"need episodes >= 1 and num_envs >= 1, got {episodes}, {num_envs}")
    num_envs = min(num_envs, episodes)
    rounds = -(-episodes // num_envs)
    fn = _episode_fn(run.env, run.sac, run.curriculum is not None, num_envs, deterministic)
    key = jax.random.PRNGKey(seed)
    out: dict = {"run_dir": str(run.run_dir), "step": run.step, "deterministic": deterministic,
                 "episodes": rounds * num_envs}
    if run.curriculum is None:
        res = _rollouts(fn, run.actor_params, jnp.zeros((0,)), rounds, key)
        out["return"] = {"mean": float(np.mean(res["return"])), "std": float(np.std(res["return"]))}
        return out

    from mjxassembly.envs.installation import COLLISION_PAIRS, ik_failure_codes
    from mjxassembly.envs.installation_task import FAILURE_NAMES, FailureCause

    index = resolve_stage(run, stage)
    out["stage"] = run.stage_name(index)
    out["success_distance_mm"] = 1000.0 * run.env.config.success_distance
    out["hardware"] = {}
    for t, (name, vector) in enumerate(stage_vectors(run, index).items()):
        if progress is not None:
            progress(f"stage {out['stage']}: {name}, {rounds * num_envs} episodes")
        key_hw = jax.random.fold_in(key, t)
        res = _rollouts(fn, run.actor_params, vector, rounds, key_hw)
        valid = ~res["reset_failed"]  # a start the env could not draw is no episode of the task
        res = _select_envs(res, valid)
        n = res["success"].size
        if n == 0:
            raise ValueError(f"stage {out['stage']}, {name}: none of {valid.size} resets found a "
                             "valid start (a curriculum that admits none?)")
        wins = int(res["success"].sum())
        causes = np.bincount(res["cause"][~res["success"]], minlength=max(FAILURE_NAMES) + 1)
        pairs = {f"{a}-{b}": float(np.mean(res["collision_pairs"] >> bit & 1))
                 for bit, (a, b) in enumerate(COLLISION_PAIRS)}
        # both arms can fail in one step, so the shares can add up to more than causes' no_ik
        ik1, ik2 = ik_failure_codes(res["ik_failure"])
        ik_arms = {"ur1": float(np.mean(ik1 > 0)), "ur2": float(np.mean(ik2 > 0))}
        out["hardware"][name] = {
            "episodes": n,
            "invalid_starts": int((~valid).sum()),
            "success_rate": wins / n,
            "success_ci95": wilson_interval(wins, n),
            "causes": {FAILURE_NAMES[c]: int(causes[c]) / n for c in FAILURE_NAMES if causes[c]},
            "collisions": {pair: share for pair, share in pairs.items() if share},
            "ik_failures": {arm: share for arm, share in ik_arms.items() if share},
            "mean_length": float(res["length"].mean()),
            "mean_return": float(res["return"].mean()),
            "collision_distance_mm": _quartiles_mm(
                res["end_distance"][res["cause"] == FailureCause.COLLISION]),
            "cup_crash_distance_mm": _quartiles_mm(
                res["end_distance"][res["cause"] == FailureCause.CUP_CRASH]),
            "by_start": _by_start(res),
        }
        if still_baseline:
            still = _rollouts(fn, run.actor_params, vector, rounds, key_hw, still=True)
            still = _select_envs(still, valid)
            hit = still["cause"] == FailureCause.COLLISION
            rate = lambda m: float(res["success"][m].mean()) if m.any() else None  # noqa: E731
            out["hardware"][name]["still_arm"] = {
                "collision_rate": float(hit.mean()),
                "median_collision_step": (float(np.median(still["length"][hit])) if hit.any()
                                          else None),
                "success_if_hit": rate(hit),
                "success_otherwise": rate(~hit),
            }
    return out


def format_evaluation(result: dict) -> str:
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
        if h.get("cup_crash_distance_mm"):
            q = h["cup_crash_distance_mm"]
            ends += f"; cup crashes at {q[0]:.0f}/{q[1]:.0f}/{q[2]:.0f} mm"
        lines.append(f"{name:<12} {h['episodes']:>8} {h['success_rate']:>8.1%} "
                     f"{f'{lo:.2f}-{hi:.2f}':>13} {h['mean_length']:>7.1f}  {ends}")
        for what, label in (("target_screw", "target screw"), ("ur2_moves", "UR5e-2 moves")):
            groups = h.get("by_start", {}).get(what, {})
            if len(groups) > 1:  # a split only where the starts differ
                lines.append(f"{'':<12} by {label}: " + ", ".join(
                    f"{v} {g['success_rate']:.1%} of {g['episodes']}" for v, g in groups.items()))
        if "still_arm" in h:
            st = h["still_arm"]
            pct = lambda v: "-" if v is None else f"{v:.1%}"  # noqa: E731
            step = "" if st["median_collision_step"] is None else (
                f" (median step {st['median_collision_step']:.0f})")
            lines.append(f"{'':<12} still UR5e-1 collides in {st['collision_rate']:.1%}{step}; "
                         f"policy success there {pct(st['success_if_hit'])}, "
                         f"elsewhere {pct(st['success_otherwise'])}")
    if any(h.get("collision_distance_mm") or h.get("cup_crash_distance_mm")
           for h in result["hardware"].values()):
        lines.append("(collision and cup crash distances: quartiles 25/50/75 % of the tool's distance to the "
                     f"nearest connector in the step before; success is within "
                     f"{result['success_distance_mm']:.0f} mm)")
    return "\n".join(lines)


UR2_MOVES_M = 1e-3
"""A start whose UR5e-2 LIN (start to target screw point) is longer than this moves UR5e-2."""


def _by_start(res: dict[str, np.ndarray]) -> dict[str, dict[str, dict[str, float]]]:
    """The success split by what the start asked: ``{"target_screw": {index: {"episodes",
    "success_rate"}}, "ur2_moves": {"yes" | "no": ...}}`` (only the values that occurred)."""
    def split(labels):
        return {str(v): {"episodes": int((labels == v).sum()),
                         "success_rate": float(res["success"][labels == v].mean())}
                for v in np.unique(labels)}

    moves = np.where(res["ur2_travel"] > UR2_MOVES_M, "yes", "no")
    return {"target_screw": split(res["target_screw"]), "ur2_moves": split(moves)}


def _select_envs(res: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, np.ndarray]:
    return {k: v[mask] for k, v in res.items()}


def _quartiles_mm(distances: np.ndarray) -> list[float] | None:
    if distances.size == 0:
        return None
    return [float(q) for q in np.percentile(distances * 1000.0, [25, 50, 75])]


def round_starts(env, key: jax.Array, num_envs: int, vector: jax.Array | None = None):
    """The first states of one evaluation round of ``num_envs`` envs (`evaluate`), drawn from
    ``key`` alone (with the curriculum ``vector`` [144]; None: the env's default), and the key
    left for the round's steps. Jit-safe; returns ``(state, key_run)``."""
    key_reset, key_run = jax.random.split(key)
    keys = jax.random.split(key_reset, num_envs)
    if vector is None:
        return jax.vmap(env.reset)(keys), key_run
    return jax.vmap(env.reset)(keys, jnp.broadcast_to(vector, (num_envs, vector.shape[-1]))), key_run


@functools.lru_cache(maxsize=8)
def _episode_fn(env, sac, has_cause: bool, num_envs: int, deterministic: bool):
    """Jitted ``fn(actor_params, key, vector, still) -> outcome``: the first episode of
    ``num_envs`` envs started from the curriculum ``vector [144]`` (``has_cause``; ignored
    without): success, end cause, the contact pairs of a collision (bits of
    `installation.COLLISION_PAIRS`), the arms' IK failure codes of an episode that ended in
    ``NO_IK`` (``metrics["ik_failure"]``), length and return per env, and (``has_cause``) the tool's
    distance to the nearest connector at the start and in the state the episode's last
    transition started from (``start_distance``, ``end_distance``; the state it ended in is
    replaced by the auto-reset), and whether the reset found no valid start
    (``reset_failed``, see ``InstallationConfig.reset_rounds``). ``still`` (a bool array)
    replaces the policy by zero actions: UR5e-1 holds its start pose from the same starts (the
    starts depend on ``key`` alone). One compile serves every hardware of a stage, both modes and every later
    call with the same env and config."""
    from mjxassembly.sac.train import scan_while_alive

    length = sac.episode_length
    policy = _inference(sac, env)

    @jax.jit
    def fn(actor_params, key, vector, still):
        state, key_run = round_starts(env, key, num_envs, vector if has_cause else None)
        zeros = jnp.zeros((num_envs,), jnp.float32)
        reset_failed = state.metrics.get("reset_failed", zeros) > 0  # no valid start drawn
        distance = jax.vmap(env.connector_distance) if has_cause else (lambda s: zeros)
        start_distance = distance(state)
        if has_cause:  # what the start asks of the episode, to split the outcomes by
            ep = state.task.episode
            target_screw = ep.target_screw.astype(jnp.int32)
            ur2_travel = jnp.linalg.norm(ep.ur2_goal - ep.ur2_start, axis=-1)
        else:
            target_screw, ur2_travel = jnp.zeros((num_envs,), jnp.int32), zeros

        def step(carry, k):
            state, alive, ret, steps, success, cause, pairs, ik, end_distance = carry
            action = policy(actor_params, state.obs, None if deterministic else k)
            action = jnp.where(still, 0.0, action)
            before = distance(state)
            state = jax.vmap(env.step)(state, action)
            ret = ret + alive * state.reward
            steps = steps + alive
            ended = (alive > 0) & (state.done > 0)
            if has_cause:
                success = jnp.where(ended, state.metrics["success"] > 0, success)
                cause = jnp.where(ended, state.metrics["failure_cause"].astype(jnp.int32), cause)
                pairs = jnp.where(ended, state.metrics["collision_pairs"].astype(jnp.int32), pairs)
                ik = jnp.where(ended, state.metrics["ik_failure"].astype(jnp.int32), ik)
            end_distance = jnp.where(alive > 0, before, end_distance)
            alive = alive * (1.0 - (state.done > 0))
            return state, alive, ret, steps, success, cause, pairs, ik, end_distance

        ints = jnp.zeros((num_envs,), jnp.int32)
        init = (state, zeros + 1.0, zeros, zeros, jnp.zeros((num_envs,), bool), ints, ints, ints, zeros)
        # ends when every env's first episode has (mostly well before ``length``)
        _, _, ret, steps, success, cause, pairs, ik, end_distance = scan_while_alive(
            step, init, length, lambda carry: carry[1], xs=jax.random.split(key_run, length))
        return {"return": ret, "length": steps, "success": success, "cause": cause,
                "collision_pairs": pairs, "ik_failure": ik, "start_distance": start_distance,
                "end_distance": end_distance, "reset_failed": reset_failed,
                "target_screw": target_screw, "ur2_travel": ur2_travel}

    return fn


def _rollouts(fn, actor_params, vector, rounds: int, key: jax.Array,
              still: bool = False) -> dict[str, np.ndarray]:
    """``rounds`` calls of an `_episode_fn`, concatenated (numpy ``[rounds * num_envs]``)."""
    outs = [jax.device_get(fn(actor_params, k, vector, jnp.asarray(still)))
            for k in jax.random.split(key, rounds)]
    return {k: np.concatenate([np.asarray(o[k]) for o in outs]) for k in outs[0]}


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a success rate (95 % at the default ``z``)."""
    if n <= 0:
        return (math.nan, math.nan)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))
