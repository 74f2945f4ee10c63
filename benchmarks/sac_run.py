"""Shared pieces of the issue-5 training benchmarks (curriculum_task1.py, network_sizes.py,
reward_versions.py).

- :func:`installation_sac_config`: ``train.py``'s installation defaults (thesis Sec. 3.5.2:
  400 x 300, tau 0.02, batch 256, 100-step terminal limit; temperature 0.1), with the run
  length rounded up to whole chunks so every chunk runs one compiled program.
- :func:`precompile`: compile the training chunk and the evaluation before the clock of a
  wall-time budget starts (on a GPU the evaluation's XLA compile overlaps the first chunks),
  and report the seconds it took.
- :class:`Recorder`: the ``progress_fn`` of a run: CSV row per chunk with the wall seconds
  since the run began, and a clean stop before a chunk would end past the wall budget.
- :func:`train_recorded`: one such run (fresh CSV, clock from the call), and
  :func:`run_summary`: the per-run fields of the result JSONs.
- :func:`add_training_arguments`, :func:`parse_training_args`: the flags the three scripts
  share (env count, gradient steps, buffer, engine, compile cache: on a GPU each script keeps
  its compiled programs in ``~/.cache/mjxassembly/jax`` like ``train.py``, so that a second
  call of the same command on the same machine skips the compiles that finished; on an H200
  a second sac_vs_brax.py run of ours on the installation env reached its first report in
  71 s instead of 155 s, RESULTS.md), parsed with the cache applied.
- :data:`FIXED_TOOL`, :func:`fixed_hook`: the fixed setting of thesis Sec. 4.1
  (reward_versions.py, network_sizes.py) and the hook that starts every episode from one
  curriculum vector.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Mapping


FIXED_TOOL = {"tool_x": 0.06, "tool_y": 0.03, "tool_z": 0.0}
"""Thesis Sec. 4.1: 'the end-effector of UR5e-1 was set to the location from the hardware
[0.06, 0.03, 0] and the sucker pointed at the hardware surface perpendicularly'."""


def add_training_arguments(parser) -> None:
    """Add ``--num-envs``, ``--grad-updates``, ``--buffer-size``, ``--engine``,
    ``--shaping-target``, ``--connector-order``, ``--network``, ``--scripted-explore`` (defaults:
    :data:`mjxassembly.sac.presets.INSTALLATION`, the engine by device, the env's) and
    ``--compile-cache`` (`mjxassembly.runs.add_compile_cache_argument`; parse with
    :func:`parse_training_args`, which applies it) to ``parser``."""
    parser.add_argument("--num-envs", type=int, help="parallel envs (default 64 GPU / 8 CPU)")
    parser.add_argument("--grad-updates", type=int,
                        help="gradient steps per epoch (default: one per env step, mjxassembly.sac.presets)")
    parser.add_argument("--buffer-size", type=int, default=1_000_000)
    parser.add_argument("--engine", choices=("mjx", "c"), help="physics engine (default: by device)")
    parser.add_argument("--shaping-target", choices=("best", "nearest"), default="best",
                        help="connector of the reward's shaping terms: 'nearest' = Eq. 3-9 "
                             "as printed (see InstallationConfig.shaping_target)")
    from mjxassembly.runs import add_compile_cache_argument, add_connector_order_argument
    from mjxassembly.sac.presets import NETWORKS

    add_connector_order_argument(parser)
    parser.add_argument("--network", choices=NETWORKS, default="mlp",
                        help="'mlp' = the thesis's networks on the flat observation; 'set' = "
                             "the connector rows through an order-invariant encoder first "
                             "(SACConfig.set_slice)")
    parser.add_argument("--scripted-explore", type=float, default=0.0, metavar="F",
                        help="share of the envs whose random-phase actions are the env's noisy "
                             "straight approach (SACConfig.scripted_fraction; 0 = uniform, the "
                             "thesis)")
    add_compile_cache_argument(parser)


def parse_training_args(parser, argv=None):
    """``parser.parse_args(argv)`` for a parser with ``--compile-cache`` (as
    :func:`add_training_arguments` adds it), with the cache applied
    (`mjxassembly.runs.use_compile_cache`) before anything compiles."""
    from mjxassembly.runs import use_compile_cache

    args = parser.parse_args(argv)
    use_compile_cache(args.compile_cache)
    return args


def installation_sac_config(steps: int, num_envs: int | None, gpu: bool, *, hidden=(400, 300),
                            seed: int = 0, grad_updates: int | None = None,
                            buffer_size: int = 1_000_000, reports: int = 100,
                            network: str = "mlp", scripted_fraction: float = 0.0,
                            evaluations: int = 10):
    """``SACConfig`` of ``train.py``'s installation defaults for ``steps`` env steps
    (`mjxassembly.sac.presets.sac_config`), rounded up to whole chunks (at most one chunk,
    ``<= steps / reports``, longer) with ``evaluations`` evaluations (0: none, and none
    compiled).

    ``num_envs``: None takes the preset's value for the device kind; ``grad_updates``: None
    takes one gradient step per env step (the preset's update-to-data ratio).
    ``reports``: about how many chunks (CSV rows, stage-change and budget checks) the run is
    split into. ``network``: ``--network`` (`mjxassembly.sac.presets.network_fields`);
    ``scripted_fraction``: ``--scripted-explore`` (`SACConfig.scripted_fraction`).
    """
    from mjxassembly.sac import presets

    given = {} if grad_updates is None else {"grad_updates_per_step": grad_updates}
    return presets.sac_config(
        presets.INSTALLATION, "gpu" if gpu else "cpu", steps, num_envs=num_envs, reports=reports,
        evaluations=evaluations, whole_chunks=True, hidden_sizes=hidden, buffer_size=buffer_size,
        seed=seed, scripted_fraction=scripted_fraction, **given, **presets.network_fields(network),
    )


def precompile(env, config, hook, key) -> float:
    """Compile the chunk program and the evaluation that ``sac.train(env, config, hook=hook)``
    will use (the trainer cache shares them) before the training's clock starts.

    On a GPU the evaluation is only lowered here and its XLA compile left to a thread while
    training starts; the first evaluation waits for it (`Trainer.compile_evaluate`). On the
    CPU the `c` engine trains on every core, so there it is compiled here. A config without
    evaluations (``num_eval_envs`` 0, as network_sizes.py's, whose training time is the
    result) compiles none. Returns the seconds spent here (the initial state, the chunk's
    compile, the evaluation's lowering and, on the CPU, its compile)."""
    import jax

    from mjxassembly.sac.train import get_trainer

    background_evaluation = jax.default_backend() != "cpu"
    t0 = time.perf_counter()
    trainer = get_trainer(env, config, hook)
    state = trainer.init(key)
    trainer.compile_chunk(state, config.epochs_per_chunk)
    trainer.compile_evaluate(state.actor_params, key, state.extra, background=background_evaluation)
    del state
    return time.perf_counter() - t0


class Recorder:
    """``progress_fn`` that writes a CSV row per chunk and enforces a wall budget.

    Each row gets ``wall_seconds`` (since ``t0``, :func:`time.perf_counter` seconds) and the
    ``extra`` columns (e.g. the seed). ``deadline``: perf-counter time by which the run must
    end (None: no budget); after a chunk, if another chunk as long as the last one would end
    past it, :attr:`budget_reached` is set (the row is written first), which
    :func:`train_recorded` hands to ``sac.train`` as its ``stop``.
    """

    def __init__(self, csv_path: str | Path, t0: float, deadline: float | None = None,
                 extra: Mapping[str, float] | None = None):
        from mjxassembly import report

        path = Path(csv_path)
        self.sink = report.CSVSink(path)
        self.t0 = t0
        self.deadline = deadline
        self.extra = dict(extra or {})
        self.rows: list[dict[str, Any]] = []
        self.budget_reached = False
        self._last = time.perf_counter()

    def __call__(self, step: int, metrics: Mapping[str, float]) -> None:
        now = time.perf_counter()
        row = {**metrics, **self.extra, "wall_seconds": now - self.t0}
        self.rows.append({"step": step, **row})
        self.sink(step, row)
        chunk, self._last = now - self._last, now
        if self.deadline is not None and now + chunk > self.deadline:
            self.budget_reached = True


def train_recorded(env, config, hook, key, csv_path: str | Path, deadline: float | None = None,
                   stop=None, policy_params_fn=None):
    """``sac.train(env, config, key=key, hook=hook)`` logged by a :class:`Recorder` to a fresh
    ``csv_path`` (an old file is removed), wall seconds counted from this call. ``stop``:
    ``stop(rows) -> bool`` asked after every chunk; True ends the run there (e.g. once what
    is measured has been reached); the wall budget ends it the same way. ``policy_params_fn``
    goes to ``sac.train`` (e.g. a `mjxassembly.sac.BestPolicy`). Returns ``(rows,
    stopped, actor_params)``: the recorder's rows, whether the wall budget ended the run, and
    the actor's parameters at its end (for an evaluation after the run)."""
    from mjxassembly.sac import train

    csv = Path(csv_path)
    if csv.exists():
        csv.unlink()
    rec = Recorder(csv, time.perf_counter(), deadline)
    params, _ = train(env, config, progress_fn=rec, key=key, hook=hook,
                      stop=lambda: rec.budget_reached or (stop is not None and bool(stop(rec.rows))),
                      policy_params_fn=policy_params_fn)
    return rec.rows, rec.budget_reached, params


def run_summary(rows, stopped: bool, env, config, compile_seconds: float) -> dict:
    """The per-run fields of the result JSONs from :func:`train_recorded`'s ``rows``: device,
    engine, env count, network, scripted exploration share, shaping target and connector
    order, env steps and episodes
    reached, last-100-episode success, wall and compile s (``config``: the run's
    `SACConfig`)."""
    last = rows[-1] if rows else {}
    return {
        "device": device_name(), "engine": env.physics.engine, "num_envs": config.num_envs,
        "network": "set" if config.set_slice else "mlp", "scripted_fraction": config.scripted_fraction,
        "shaping_target": env.config.shaping_target, "connector_order": env.config.connector_order,
        "env_steps": last.get("step", 0), "episodes": last.get("training/episodes"),
        "success_rate_last_100": last.get("training/success_rate"),
        "train_wall_seconds": last.get("wall_seconds"), "compile_seconds": compile_seconds,
        "steps_per_second": last.get("steps_per_second"), "stopped_by_time_budget": stopped,
    }


def fixed_hook(vector):
    """An `EpisodeHook` that starts every episode from one curriculum vector."""
    import jax
    import jax.numpy as jnp

    from mjxassembly.sac.train import EpisodeHook

    vec = jnp.asarray(vector)

    class Fixed(EpisodeHook):
        def reset(self, env, extra, keys):
            return jax.vmap(env.reset)(keys, jnp.broadcast_to(vec, (keys.shape[0],) + vec.shape))

        eval_reset = reset

    return Fixed()


def first_reaching(rows, key: str, threshold: float, min_key: str | None = None, min_value: float = 0.0):
    """The first row whose ``key`` is >= ``threshold`` (and ``min_key`` >= ``min_value``), or
    None. NaN cells never qualify."""
    for row in rows:
        value = row.get(key, math.nan)
        if value == value and value >= threshold and (min_key is None or row.get(min_key, 0.0) >= min_value):
            return row
    return None


def last_value(rows, key: str):
    """The last non-NaN ``key`` in ``rows`` (e.g. the latest evaluation), or None."""
    for row in reversed(rows):
        value = row.get(key)
        if value is not None and value == value:
            return float(value)
    return None


def device_name() -> str:
    import jax

    return f"{jax.default_backend()}: {jax.devices()[0].device_kind}"
