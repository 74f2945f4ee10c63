"""Score-based genetic path learning: mutation, stages, redundancy, stopping (Sec. II of the paper).

Algorithm 1 of the paper, for many independent GA runs at once:

* Stage S_1 = {F, C_1, ..., C_{n_p-1}}: the taught path F and n_p - 1 children of F made by
  *fully random* mutation -- no score of F exists yet, so the mutated waypoint is drawn
  uniformly among the mutable ones (instead of by p_i); axis and displacement are random as in
  every mutation (Sec. II-C).
* Each stage executes all n_p paths (the fathers again too, as Algorithm 1 lines 8-11), each
  `repeats` times with randomised physics; a path's score is the mean over its repeats
  (redundancy, Sec. II-C). A path unreached in any repeat scores -inf.
* The best half (stable sort, fathers first, so a child replaces a father only with a strictly
  better score) become the fathers F_1..F_{n_p/2} of S_{k+1}; each makes one child by mutating a
  waypoint drawn with the windowed probabilities p_i of its own mean f(k) series (Sec. II-B).
  A -inf path is never a father: if fewer than n_p/2 paths were reached, the reached ones are
  reused in rank order; if none was, the taught path is the father of every child (uniform
  mutation).
* Mutation (Sec. II-B): waypoint by p_i, axis x/y/z uniformly, displacement magnitude
  U[d_L, d_M] with a random sign. A move that would leave the workspace is taken in the
  opposite direction; only if both leave it (workspace narrower than d) is it clipped.

Sign convention: scores are negative, higher is better (see `mjxassembly.ga.score`).

The whole stage of all runs -- n_runs x n_p x repeats executions -- is **one** executor call
inside one jitted function; selection and mutation are written for one run and vmapped. The
host loop (`GA.run`) only saves the memory, reports progress and decides to stop.

Devices: the same program runs on 1..D devices (`mjxassembly.sharding`; ``devices`` of `GA`
restricts D). The executions of a stage (runs x paths x repeats, run-major) are split over the
devices, so each executes a contiguous 1/D of them; the GA state (populations, keys, scores:
a few numbers a path) is replicated, and selection and breeding run on every device. All random
numbers (mutations, physics parameters) come from the runs' own keys as on one device, so D
devices give the one-device result. ``n_runs x n_paths x repeats`` must be divisible by D.
An executor behind a host callback (the ``c`` engine) still runs as one call on one host.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjxassembly import sharding
from mjxassembly.ga.path import Path, PathSpec
from mjxassembly.ga.protocol import Executor
from mjxassembly.ga.score import DLO, Score, improvement, mutation_probabilities

__all__ = ["GAConfig", "GAState", "StageRecord", "GA", "mutate", "stack_specs"]


@dataclasses.dataclass(frozen=True)
class GAConfig:
    """Settings of the GA (Sec. II-B, II-C). All fix shapes or are constants of the compiled stage.

    Attributes:
      n_paths: n_p, paths competing per stage; even (the paper uses 8).
      repeats: r, executions of each path per stage with randomised physics; scores averaged.
      d_min: d_L, smallest mutation displacement, m.
      d_max: d_M, largest mutation displacement, m.
      randomise_physics: draw `executor.sample_params` for every execution (else nominal
        physics, None).
      saturation_eps: saturation threshold: a stage "saturates" when the best score so far
        improves by less than this fraction (I_abs / 100 between consecutive stages).
      saturation_stages: K, a run stops after K consecutive saturated stages; 0: never stops on
        saturation.
    """

    n_paths: int = 8
    repeats: int = 1
    d_min: float = 0.005
    d_max: float = 0.03
    randomise_physics: bool = True
    saturation_eps: float = 1e-3
    saturation_stages: int = 0

    def __post_init__(self):
        if not isinstance(self.n_paths, int) or self.n_paths < 2 or self.n_paths % 2:
            raise ValueError(f"n_paths (n_p) must be an even integer >= 2, got {self.n_paths}")
        if not isinstance(self.repeats, int) or self.repeats < 1:
            raise ValueError(f"repeats must be an integer >= 1, got {self.repeats}")
        if not (0 <= self.d_min and self.d_max > 0):
            raise ValueError(f"need 0 <= d_min and d_max > 0 (m), got {self.d_min}, {self.d_max}")
        if self.d_min > self.d_max:
            raise ValueError(f"d_min (d_L={self.d_min} m) must not exceed d_max "
                             f"(d_M={self.d_max} m)")
        if self.saturation_eps < 0 or self.saturation_stages < 0:
            raise ValueError("saturation_eps and saturation_stages must be >= 0")


@struct.dataclass
class GAState:
    """The evolving arrays of one GA run (a leading run axis [R] when batched).

    Attributes:
      population: float32 [n_p, n_T, 3], the stage to execute next: fathers (best first) then
        their children; at stage 0: F then its n_p - 1 random children.
      spec: the taught path and its mask and workspace (`PathSpec`).
      key: uint32 [2], the run's PRNG key.
      stage: int32 [], stages executed so far.
      paths_performed: int32 [], paths executed (n_p per stage; repeats not counted).
      father_scores: float32 [n_p / 2], scores of population[:n_p/2] in the last stage.
      winner_score: float32 [], R(F_1) of the last stage (-inf before the first).
      winner_stats: float32 [3], (|F|_max N, mu_|F| N, sigma^2_|F| N^2) of F_1, mean over repeats.
      winner_force: float32 [n_k], |F|_k of F_1 (mean over repeats), N.
      initial_score, initial_stats, initial_force: the same for the taught path F at stage 1.
      best_score: float32 [], best winner score so far (for saturation).
      improvement: float32 [], I of Eq. (2) after the last stage, percent.
      stall: int32 [], consecutive saturated stages.
      active: bool [], False once the run has saturated (its state no longer changes).
    """

    population: jax.Array
    spec: PathSpec
    key: jax.Array
    stage: jax.Array
    paths_performed: jax.Array
    father_scores: jax.Array
    winner_score: jax.Array
    winner_stats: jax.Array
    winner_force: jax.Array
    initial_score: jax.Array
    initial_stats: jax.Array
    initial_force: jax.Array
    best_score: jax.Array
    improvement: jax.Array
    stall: jax.Array
    active: jax.Array


@struct.dataclass
class StageRecord:
    """What one executed stage produced (per run; leading [R] when batched).

    Attributes:
      stage: int32 [], the stage number (1-based, S_k).
      paths: float32 [n_p, n_T, 3], the executed paths in execution order.
      scores: float32 [n_p], mean score over repeats (-inf: unreached).
      reached: bool [n_p], reached in every repeat with finite forces.
      stats: float32 [n_p, 3], (|F|_max, mu, sigma^2) mean over repeats.
      fathers: int32 [n_p / 2], indices into `paths` of the new fathers, best first.
      bad_score: int32 [], reached executions with finite forces whose f(k) (strict scores
        only) was non-finite or >= 0 somewhere.
      nonfinite: int32 [], reached executions whose forces or score were non-finite (-> -inf).
      active: bool [], whether the run was active (state updated) in this stage.
    """

    stage: jax.Array
    paths: jax.Array
    scores: jax.Array
    reached: jax.Array
    stats: jax.Array
    fathers: jax.Array
    bad_score: jax.Array
    nonfinite: jax.Array
    active: jax.Array


def mutate(points, p, low, high, d_min, d_max, key):
    """One mutation of a path (Sec. II-B): waypoint ~ p, axis ~ U{x,y,z}, d ~ ±U[d_L, d_M].

    Args:
      points: [n_T, 3] path (m); p: [n] probabilities of the waypoints (0 for non-mutable);
      low, high: [3] workspace box (m); d_min, d_max: d_L, d_M (m); key: PRNG key.
    Returns:
      [n_T, 3], the child path; inside the workspace. The displacement is d or -d (whichever
      stays inside, preferring the drawn sign) and only clipped when neither fits.
    """
    k_wp, k_axis, k_mag, k_sign = jax.random.split(key, 4)
    waypoint = jax.random.categorical(k_wp, jnp.log(p)) + 1  # row in points (0 is the start)
    axis = jax.random.randint(k_axis, (), 0, 3)
    d = jax.random.uniform(k_mag, (), minval=d_min, maxval=d_max)
    step = jnp.where(jax.random.bernoulli(k_sign), d, -d)
    cur = points[waypoint, axis]
    lo, hi = low[axis], high[axis]
    cand = cur + step
    cand = jnp.where((cand < lo) | (cand > hi), cur - step, cand)
    return points.at[waypoint, axis].set(jnp.clip(cand, lo, hi))


def _uniform_p(mutable):
    return mutable / jnp.sum(mutable)


def stack_specs(specs: Sequence[PathSpec]) -> PathSpec:
    """Stack per-run `PathSpec`s (same n_T) into one with a leading run axis."""
    shapes = {s.points.shape for s in specs}
    if len(shapes) != 1:
        raise ValueError(f"all paths of a batch of GA runs need the same n_T, got {sorted(shapes)}")
    return jax.tree.map(lambda *x: jnp.stack(x), *specs)


class GA:
    """Score-based path learning over a batch of independent runs (Sec. II, Algorithm 1).

    Args:
      executor: follows `mjxassembly.ga.Executor`.
      config: `GAConfig`.
      score: `Score` (default: the paper's DLO score, Sec. III-A).
      devices: devices to split each stage's executions over (the first ones of
        ``jax.devices()``); None: all of them.

    `init` -> `GAState` batch; `stage` (jitted) executes one stage of every run in one executor
    call and breeds the next; `run` is the host loop (memory, progress, stopping).
    """

    def __init__(self, executor: Executor, config: GAConfig = GAConfig(), score: Score = DLO,
                 devices: int | None = None):
        if not isinstance(executor, Executor):
            raise ValueError("executor must provide n_k, execute(waypoints, key, physics_params) "
                             "and sample_params(key, batch) (mjxassembly.ga.Executor)")
        self.executor = executor
        self.config = config
        self.score = score
        self.n_k = int(executor.n_k)
        self.mesh = sharding.data_mesh(devices)
        self._whole = sharding.replicated(self.mesh)
        self._stage_jit = jax.jit(self._stage, out_shardings=self._whole)
        self._init_runs = jax.jit(jax.vmap(self._init_one), out_shardings=self._whole)

    def stage(self, state: GAState) -> tuple[GAState, StageRecord]:
        """Execute S_k of every run (one executor call, split over the devices) and breed
        S_{k+1}; returns the new state and the stage's `StageRecord` (both replicated)."""
        return self._stage_jit(jax.device_put(state, self._whole))

    # ---- initialisation ------------------------------------------------------------------

    def init(self, key: jax.Array, paths: Path | Sequence[Path] | PathSpec) -> GAState:
        """Stage S_1 for every run.

        Args:
          key: PRNG key (uint32 [2]), split into one stream per run; or keys [R, 2], one per
            run (a run then evolves the same whatever else is in the batch).
          paths: one `Path`, a sequence of them (one per run, same n_T), or a `PathSpec`
            with a leading run axis.
        Returns:
          `GAState` with leading axis R = number of runs.
        """
        if isinstance(paths, Path):
            paths = [paths]
        if isinstance(paths, PathSpec):
            spec = paths
        else:
            if len(paths) == 0:
                raise ValueError("need at least one path")
            spec = stack_specs([p.spec() for p in paths])
        if spec.points.ndim != 3 or spec.points.shape[-1] != 3:
            raise ValueError(f"PathSpec.points must be [R, n_T, 3], got {spec.points.shape}")
        sharding.check_divisible(
            "runs x n_paths x repeats (executions per stage)",
            spec.points.shape[0] * self.config.n_paths * self.config.repeats, self.mesh,
            "change the number of runs or pass devices (evolve.py --devices)")
        if not np.all(np.any(np.asarray(spec.mutable), axis=-1)):
            raise ValueError("every path needs at least one mutable waypoint")
        n_runs = spec.points.shape[0]
        key = jnp.asarray(key)
        if key.shape == (2,):
            keys = jax.random.split(key, n_runs)
        elif key.shape == (n_runs, 2):
            keys = key
        else:
            raise ValueError(f"key must be one PRNG key [2] or one per run [{n_runs}, 2], "
                             f"got shape {key.shape}")
        return self._init_runs(keys, spec)

    def _init_one(self, key, spec: PathSpec) -> GAState:
        cfg = self.config
        key_children, key_state = jax.random.split(key)
        p = _uniform_p(spec.mutable)
        children = jax.vmap(lambda k: mutate(spec.points, p, spec.low, spec.high, cfg.d_min,
                                             cfg.d_max, k))(
            jax.random.split(key_children, cfg.n_paths - 1))
        h = cfg.n_paths // 2
        ninf = jnp.float32(-jnp.inf)
        return GAState(
            population=jnp.concatenate([spec.points[None], children]),
            spec=spec,
            key=key_state,
            stage=jnp.int32(0),
            paths_performed=jnp.int32(0),
            father_scores=jnp.full((h,), ninf),
            winner_score=ninf,
            winner_stats=jnp.zeros(3),
            winner_force=jnp.zeros(self.n_k),
            initial_score=ninf,
            initial_stats=jnp.zeros(3),
            initial_force=jnp.zeros(self.n_k),
            best_score=ninf,
            improvement=jnp.float32(0.0),
            stall=jnp.int32(0),
            active=jnp.bool_(True),
        )

    # ---- one stage -----------------------------------------------------------------------

    def _stage(self, state: GAState) -> tuple[GAState, StageRecord]:
        """Execute S_k of every run (one executor call) and breed S_{k+1}."""
        cfg = self.config
        n_runs, n_p, n_t, _ = state.population.shape
        r = cfg.repeats
        batch = n_runs * n_p * r
        keys = jax.vmap(lambda k: jax.random.split(k, 4))(state.key)
        key_next, key_params, key_exec, key_mut = (keys[:, i] for i in range(4))

        flat = jnp.broadcast_to(state.population[:, :, None], (n_runs, n_p, r, n_t, 3))
        flat = sharding.constrain_batch(flat.reshape(batch, n_t, 3), self.mesh)
        params = None
        if cfg.randomise_physics:
            # Drawn per run so a run's physics does not depend on the other runs of the batch.
            per_run = jax.vmap(lambda k: self.executor.sample_params(k, n_p * r))(key_params)
            if per_run is not None:
                params = jax.tree.map(lambda x: x.reshape((batch,) + x.shape[2:]), per_run)
                params = sharding.constrain_batch(params, self.mesh)
        # The executor's own noise key comes from the first run's stream.
        forces, reached = self.executor.execute(flat, key_exec[0], params)
        if forces.shape != (batch, self.n_k, 3) or reached.shape != (batch,):
            raise ValueError(
                f"executor returned forces {forces.shape} and reached {reached.shape}, expected "
                f"({batch}, {self.n_k}, 3) and ({batch},)")
        forces, reached = sharding.constrain_batch((forces, reached), self.mesh)

        f = jax.vmap(self.score.step_contributions)(forces)  # [batch, n_k]
        total = jax.vmap(self.score.total)(forces, f)  # [batch]
        finite = jnp.all(jnp.isfinite(forces), axis=(-1, -2)) & jnp.isfinite(total)
        ok = reached & finite
        bad_f = reached & finite & ~jnp.all(jnp.isfinite(f) & (f < 0), axis=-1)
        norms = jnp.linalg.norm(jnp.where(finite[:, None, None], forces, 0.0), axis=-1)
        stats = jnp.stack([norms.max(-1), norms.mean(-1), norms.var(-1)], axis=-1)

        def per_path(x):
            return x.reshape((n_runs, n_p, r) + x.shape[1:])

        ok_r = per_path(ok)
        path_ok = jnp.all(ok_r, axis=-1)
        scores = jnp.where(path_ok, jnp.mean(per_path(jnp.where(ok, total, 0.0)), axis=-1),
                           -jnp.inf)
        f_mean = jnp.mean(per_path(jnp.where(ok[:, None], f, 0.0)), axis=2)
        norm_mean = jnp.mean(per_path(norms), axis=2)
        stats_mean = jnp.mean(per_path(stats), axis=2)

        new_state, fathers = jax.vmap(self._tell)(
            state, scores, path_ok, f_mean, norm_mean, stats_mean, key_mut, key_next)
        record = StageRecord(
            stage=state.stage + 1,
            paths=state.population,
            scores=scores,
            reached=path_ok,
            stats=stats_mean,
            fathers=fathers,
            bad_score=jnp.sum(per_path(bad_f), axis=(1, 2)).astype(jnp.int32)
            if self.score.strict else jnp.zeros(n_runs, jnp.int32),
            nonfinite=jnp.sum(per_path(reached & ~finite), axis=(1, 2)).astype(jnp.int32),
            active=state.active,
        )
        return new_state, record

    def _tell(self, state: GAState, scores, path_ok, f_mean, norm_mean, stats, key_mut, key_next):
        """Selection and breeding of one run (Sec. II-C): best half -> fathers, one child each.

        Args: scores [n_p], path_ok [n_p], f_mean [n_p, n_k], norm_mean [n_p, n_k],
        stats [n_p, 3], two PRNG keys. Returns (new state, father indices [n_p/2]).
        """
        cfg = self.config
        n_p = cfg.n_paths
        h = n_p // 2
        spec = state.spec
        n = spec.mutable.shape[0]
        order = jnp.argsort(-scores, stable=True)
        n_ok = jnp.sum(path_ok)
        fathers = order[jnp.arange(h) % jnp.maximum(n_ok, 1)]
        any_ok = n_ok > 0

        father_paths = jnp.where(any_ok, state.population[fathers],
                                 jnp.broadcast_to(spec.points, (h,) + spec.points.shape))
        probs = jax.vmap(lambda x: mutation_probabilities(x, n, spec.mutable))(f_mean[fathers])
        probs = jnp.where(any_ok, probs, _uniform_p(spec.mutable))
        children = jax.vmap(lambda pts, p, k: mutate(pts, p, spec.low, spec.high, cfg.d_min,
                                                     cfg.d_max, k))(
            father_paths, probs, jax.random.split(key_mut, h))

        w = fathers[0]
        winner_score = jnp.where(any_ok, scores[w], state.winner_score)
        first = state.stage == 0
        # Eq. (2): I_k = I_{k-1} + 100 (|1/R_k| - |1/R_{k-1}|) / |1/R_{k-1}|, I_1 = 0.
        step_gain = jnp.where(any_ok & ~first & jnp.isfinite(state.winner_score),
                              improvement(state.winner_score, winner_score), 0.0)
        best = jnp.maximum(state.best_score, winner_score)
        rel = jnp.where(jnp.isfinite(state.best_score),
                        improvement(state.best_score, best) / 100.0, jnp.inf)
        stall = jnp.where(rel < cfg.saturation_eps, state.stall + 1, 0).astype(jnp.int32)
        active = (cfg.saturation_stages == 0) | (stall < cfg.saturation_stages)

        new = GAState(
            population=jnp.concatenate([father_paths, children]),
            spec=spec,
            key=key_next,
            stage=state.stage + 1,
            paths_performed=state.paths_performed + n_p,
            father_scores=jnp.where(any_ok, scores[fathers], jnp.full((h,), -jnp.inf)),
            winner_score=winner_score,
            winner_stats=jnp.where(any_ok, stats[w], state.winner_stats),
            winner_force=jnp.where(any_ok, norm_mean[w], state.winner_force),
            initial_score=jnp.where(first, scores[0], state.initial_score),
            initial_stats=jnp.where(first, stats[0], state.initial_stats),
            initial_force=jnp.where(first, norm_mean[0], state.initial_force),
            best_score=best,
            improvement=state.improvement + step_gain,
            stall=stall,
            active=active,
        )
        new = jax.tree.map(lambda a, b: jnp.where(state.active, a, b), new, state)
        return new, fathers

    # ---- host loop -------------------------------------------------------------------------

    def run(
        self,
        state: GAState,
        max_stages: int | None = None,
        memory: Any | None = None,
        progress_fn: Callable[[int, dict], None] | None = None,
    ) -> GAState:
        """Host loop (not jittable): run stages until the budget, saturation of every run, or never.

        Args:
          state: batched `GAState` (from `init` or a restored memory).
          max_stages: total stage budget (counting stages already in `state`); None: no budget
            (stops only on saturation; never if `saturation_stages == 0`).
          memory: an object with `save(state, record)` (e.g. `mjxassembly.ga.memory.Memory`),
            called after every stage (Sec. II-D).
          progress_fn: called as progress_fn(stage, metrics) after every stage with metrics
            "best_score", "improvement", "paths_per_second", "active" (numpy, per run).
        Returns:
          the final state.
        """
        if max_stages is not None and max_stages < 0:
            raise ValueError(f"max_stages must be >= 0, got {max_stages}")
        while True:
            done = int(np.max(np.asarray(state.stage)))
            if max_stages is not None and done >= max_stages:
                return state
            if not np.any(np.asarray(state.active)):
                return state
            t0 = time.perf_counter()
            state, record = self.stage(state)
            record = jax.device_get(record)
            elapsed = time.perf_counter() - t0
            if np.any(record.bad_score):
                raise ValueError(
                    f"score {self.score.name!r}: f(k) must be finite and < 0 for every step "
                    f"(Eq. 1 of the paper), but {int(np.sum(record.bad_score))} reached "
                    f"executions of stage {int(np.max(record.stage))} broke this")
            if memory is not None:
                memory.save(state, record)
            if progress_fn is not None:
                n_exec = int(np.sum(record.active)) * self.config.n_paths
                progress_fn(int(np.max(record.stage)), {
                    "best_score": np.asarray(state.winner_score),
                    "improvement": np.asarray(state.improvement),
                    "paths_per_second": n_exec / elapsed,
                    "active": np.asarray(state.active),
                    "nonfinite": np.asarray(record.nonfinite),
                })

