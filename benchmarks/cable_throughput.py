"""Cable scene: physics steps per second while executing paths, and the random-path NaN check.

Everything runs through `mjxassembly.envs.cable.CableExecutor.rollout` (what the GA calls): a
batch of paths -> IK plan -> ``lax.scan`` over control steps of ``model.step`` (``substeps``
physics steps each). ``steps/s = batch * n_k * substeps / wall time`` of a compiled call
(compiled ahead of time; the compile time is reported apart).

Rows:

* ``mujoco-1thread``: the taught path on one ``MjData`` with ``mj_step`` (MuJoCo C, no JAX),
  the reference rate of one CPU thread.
* ``c`` / ``c-1thread``: the executor on the ``c`` engine with all cores / one thread (run on
  JAX's CPU backend, so a GPU host does not copy the state to the GPU every control step).
* ``mjx``: the executor on the ``mjx`` engine at each ``--batches`` size.

Every timed call executes fresh random paths: the taught path with every mutable waypoint moved
uniformly by up to ``--spread`` m per axis (clipped to the workspace), with randomised physics
(`CableExecutor.sample_params`). ``--nan-check N`` counts, per engine, how many of at least N
such paths diverged, returned a non-finite force, or were unreachable; the paths of the timed
rows of that engine count, and further batches of ``--nan-batch`` run until N are reached
(reusing a compiled row of that batch size) or the next batch would end past ``--time-budget``
(projected from the engine's last measured rate and compile time). The wrist force of
the reached paths is split into *drag* samples (TCP more than ``--clip-radius`` from every clip
in the table plane) and *clip* samples (within it), and the distribution over paths of the
median drag force, the drag peak and the clip peak is reported (the issue's plausibility
check: a few N while dragging, tens of N into a clip).

Outputs under ``--out``: ``cable_throughput.json`` and ``cable_throughput.md``, rewritten after
every row and batch (a run cut off by a timeout keeps what it finished).

CPU (here)::

    python benchmarks/cable_throughput.py --engines mujoco-1thread c c-1thread --batches 16 \\
        --nan-check 64 --nan-batch 16 --out /tmp/cable

GPU (one H100)::

    python benchmarks/cable_throughput.py --engines mujoco-1thread c mjx --batches 4096 8192 \\
        --nan-check 10000 --nan-engine mjx --nan-batch 4096 --time-budget 400 --out DIR
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import sys
import time
import warnings

# On the CPU backend XLA's fusion emitters make MJX's kinematic-tree scans exponentially slow in
# the chain depth (the Panda's kinematics: 17 s a call with them, 9 ms without), and the
# multi-threaded Eigen Cholesky was seen to deadlock vmapped MJX on 2 cores (tests/conftest.py
# sets the same flags). Both are CPU-backend flags; set before JAX starts.
from mjxassembly.xla_flags import set_cpu_flags  # noqa: E402  (never imports JAX)

set_cpu_flags()

import jax  # noqa: E402  (after XLA_FLAGS)
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from mjxassembly.envs import cable  # noqa: E402

TARGET_STEPS_PER_S = 100_000
"""Issue 6: >= 100,000 physics steps/s on one H100 at batch >= 4,096."""


def random_paths(key, batch, group, task, spread):
    """[batch, n_T, 3] the taught path with each mutable waypoint moved by U(-spread, spread) m
    per axis, clipped to the workspace (start and end stay fixed)."""
    points, mutable = cable.taught_path(group, task)
    mask = jnp.concatenate([jnp.zeros(1), jnp.asarray(mutable, jnp.float32), jnp.zeros(1)])
    noise = jax.random.uniform(key, (batch, points.shape[0], 3), minval=-spread, maxval=spread)
    low, high = cable.workspace()
    return jnp.clip(jnp.asarray(points, jnp.float32)[None] + noise * mask[None, :, None], low, high)


class RandomPathStats:
    """Accumulates the NaN check and the drag/clip force split over batches of one engine."""

    def __init__(self, layout, clip_radius):
        self._clips = np.asarray(layout.clips, float)  # [2, 2] xy
        self._radius = clip_radius
        self.paths = self.diverged = self.nonfinite = self.unreached = 0
        self.inserted_target = 0
        self.drag_median, self.drag_peak, self.clip_peak = [], [], []
        self.wall_s = 0.0

    def add(self, out, target_clip, wall_s):
        forces = np.asarray(out.forces, float)
        tcp = np.asarray(out.tcp, float)
        reached = np.asarray(out.reached)
        self.paths += len(reached)
        self.diverged += int(np.sum(np.asarray(out.diverged)))
        finite = np.all(np.isfinite(forces), axis=(1, 2))
        self.nonfinite += int(np.sum(~finite))
        self.unreached += int(np.sum(~reached))
        self.inserted_target += int(np.sum(np.asarray(out.inserted)[:, target_clip] & reached))
        self.wall_s += wall_s
        ok = reached & finite
        norms = np.linalg.norm(forces[ok], axis=-1)  # [n, n_k]
        dist = np.linalg.norm(tcp[ok][:, :, None, :2] - self._clips[None, None], axis=-1).min(-1)
        near = dist <= self._radius
        drag = np.where(near, np.nan, norms)
        clip = np.where(near, norms, np.nan)
        with warnings.catch_warnings():  # all-NaN rows (a path never near a clip) give NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            self.drag_median += np.nanmedian(drag, axis=1).tolist()
            self.drag_peak += np.nanmax(drag, axis=1).tolist()
            self.clip_peak += np.nanmax(clip, axis=1).tolist()

    def summary(self) -> dict:
        def dist(x):
            x = np.asarray(x, float)
            x = x[np.isfinite(x)]
            if not len(x):
                return None
            return {"median": float(np.median(x)), "p05": float(np.percentile(x, 5)),
                    "p95": float(np.percentile(x, 95)), "max": float(x.max()), "n": int(len(x))}

        return {"paths": self.paths, "diverged": self.diverged, "nonfinite_forces": self.nonfinite,
                "unreached": self.unreached, "inserted_target_clip": self.inserted_target,
                "wall_s": self.wall_s, "drag_median_N": dist(self.drag_median),
                "drag_peak_N": dist(self.drag_peak), "clip_peak_N": dist(self.clip_peak)}


def bench_mujoco_1thread(executor) -> dict:
    """The taught path on one MjData: the executor's IK targets replayed with mj_step."""
    m = executor.mj_model
    points, _ = cable.taught_path(executor.config.group, executor.config.task)
    with jax.default_device(jax.devices("cpu")[0]):
        q_plan, _ = jax.jit(executor.plan)(jnp.asarray(points, jnp.float32))
    q_plan = np.asarray(q_plan, float)
    d = mujoco.MjData(m)
    d.qpos[:] = executor._start_qpos
    sub = executor.config.substeps
    t0 = time.perf_counter()
    for q in q_plan:
        d.ctrl[:] = q
        mujoco.mj_step(m, d, nstep=sub)
    wall = time.perf_counter() - t0
    steps = len(q_plan) * sub
    return {"engine": "mujoco-1thread", "batch": 1, "steps_per_s": steps / wall, "compile_s": 0.0,
            "wall_s": wall, "paths_per_s": 1 / wall}


def _device(engine):
    return jax.devices("cpu")[0] if engine == "c" else jax.devices()[0]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--group", default="SPC", choices=sorted(cable.cable_scene.GROUPS))
    p.add_argument("--task", default="T1", choices=list(cable.TASKS))
    p.add_argument("--segments", type=int, default=cable.CableConfig.n_segments)
    p.add_argument("--duration", type=float, default=cable.CableConfig.duration, help="path duration, s")
    p.add_argument("--iterations", type=int, default=cable.CableConfig.iterations, help="solver iterations")
    p.add_argument("--ls-iterations", type=int, default=cable.CableConfig.ls_iterations)
    p.add_argument("--cone", default=cable.CableConfig.cone, choices=["elliptic", "pyramidal"])
    p.add_argument("--engines", nargs="+", default=["mujoco-1thread", "c", "c-1thread"],
                   choices=["mujoco-1thread", "c", "c-1thread", "mjx"])
    p.add_argument("--batches", nargs="+", type=int, default=[16])
    p.add_argument("--repeats", type=int, default=1, help="timed calls per row (fresh random paths each)")
    p.add_argument("--nan-check", "--paths", dest="nan_check", type=int, default=0,
                   help="random paths for the NaN count per checked engine (0: only the timed rows' paths)")
    p.add_argument("--nan-engine", default=None, choices=["c", "mjx"],
                   help="engine of the extra NaN-check batches (default: mjx on a GPU, else c)")
    p.add_argument("--nan-batch", type=int, default=4096)
    p.add_argument("--spread", type=float, default=0.03, help="waypoint perturbation, m per axis")
    p.add_argument("--clip-radius", type=float, default=0.03,
                   help="TCP within this xy distance of a clip: a clip sample, else a drag sample (m)")
    p.add_argument("--time-budget", type=float, default=None,
                   help="s of wall time; no row or NaN batch starts that would end past it (projected "
                        "from the engine's last rate and compile time)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=pathlib.Path, default=None, help="output directory")
    args = p.parse_args(argv)
    if min(args.batches) < 1 or args.nan_batch < 1 or args.repeats < 1 or args.nan_check < 0:
        p.error("batches, --nan-batch and --repeats must be >= 1, --nan-check >= 0")

    start = time.perf_counter()
    config = cable.CableConfig(group=args.group, task=args.task, n_segments=args.segments,
                               duration=args.duration, iterations=args.iterations,
                               ls_iterations=args.ls_iterations, cone=args.cone)
    target_clip = 0 if args.task == "T1" else 1
    key = jax.random.PRNGKey(args.seed)
    executors, compiled, stats = {}, {}, {}
    rows, notes = [], []

    def executor(engine, nthread=None):
        if (engine, nthread) not in executors:
            executors[engine, nthread] = cable.CableExecutor(config, engine=engine, nthread=nthread)
        return executors[engine, nthread]

    def compiled_rollout(label, engine, nthread, batch):
        """(AOT executable, compile s) of rollout for (engine, nthread) at this batch size."""
        if (label, batch) not in compiled:
            ex = executor(engine, nthread)
            with jax.default_device(_device(engine)):
                paths = random_paths(key, batch, args.group, args.task, args.spread)
                t0 = time.perf_counter()
                fn = jax.jit(ex.rollout).lower(paths, ex.sample_params(key, batch)).compile()
            compiled[label, batch] = (fn, time.perf_counter() - t0)
        return compiled[label, batch]

    def run_batch(label, engine, nthread, batch):
        """One call on fresh random paths: (wall s, Rollout), its paths added to the stats."""
        nonlocal key
        fn, _ = compiled_rollout(label, engine, nthread, batch)
        ex = executor(engine, nthread)
        key, k_path, k_params = jax.random.split(key, 3)
        with jax.default_device(_device(engine)):
            paths = random_paths(k_path, batch, args.group, args.task, args.spread)
            params = ex.sample_params(k_params, batch)
            jax.block_until_ready((paths, params))
            t0 = time.perf_counter()
            out = fn(paths, params)
            jax.block_until_ready(out.forces)
            wall = time.perf_counter() - t0
        if label not in stats:
            stats[label] = RandomPathStats(config.layout, args.clip_radius)
        stats[label].add(out, target_clip, wall)
        rate[label] = batch * steps_per_path / wall
        return wall, out

    steps_per_path = config.n_k * config.substeps
    rate = {}  # engine label -> physics steps/s of its last call

    def over_budget(label=None, batch=None, calls=1):
        """Would starting `calls` calls of (label, batch) end past --time-budget? Projected from
        the label's last rate and compile time (0 when the label has not run yet)."""
        if args.time_budget is None:
            return False
        projected = 0.0
        if label in rate:
            projected = calls * batch * steps_per_path / rate[label]
            if (label, batch) not in compiled:
                projected += max(c for (lab, _), (_, c) in compiled.items() if lab == label)
        return time.perf_counter() - start + projected >= args.time_budget

    m = executor("c").mj_model
    device = jax.devices()[0].device_kind
    header = (f"cable scene {args.group} {args.task}: nq {m.nq} nv {m.nv} ngeom {m.ngeom}, {args.segments} "
              f"segments; n_k {config.n_k} x {config.substeps} substeps = {config.n_k * config.substeps} "
              f"physics steps a path; device {device}; {os.cpu_count()} CPUs; jax {jax.__version__}; "
              f"{platform.node()}; {datetime.datetime.now():%Y-%m-%d %H:%M}")
    print("# " + header)
    print(f"{'engine':<16} {'batch':>7} {'steps/s':>12} {'paths/s':>9} {'compile s':>10} {'wall s':>8} "
          f"{'diverged':>8} {'unreached':>9}", flush=True)

    def write():
        if args.out is None:
            return
        args.out.mkdir(parents=True, exist_ok=True)
        result = {"header": header, "command": " ".join(sys.argv), "args": {k: str(v) for k, v in vars(args).items()},
                  "device": device, "host": platform.node(), "nq": m.nq, "nv": m.nv, "ngeom": m.ngeom,
                  "n_k": config.n_k, "substeps": config.substeps, "rows": rows, "notes": notes,
                  "random_paths": {k: s.summary() for k, s in stats.items()}}
        (args.out / "cable_throughput.json").write_text(json.dumps(result, indent=1) + "\n")
        (args.out / "cable_throughput.md").write_text(markdown(result))

    for engine in args.engines:
        if engine == "mujoco-1thread":
            batches = [None]
        else:
            batches = args.batches
        for b in batches:
            if over_budget(engine, b, args.repeats):
                notes.append(f"time budget: row {engine} batch {b} skipped (would end past "
                             f"{args.time_budget:.0f} s)")
                print("# " + notes[-1])
                continue
            if engine == "mujoco-1thread":
                r = bench_mujoco_1thread(executor("c"))
            else:
                eng, nthread = ("c", 1) if engine == "c-1thread" else (engine, None)
                walls, diverged, unreached = [], 0, 0
                for _ in range(args.repeats):
                    wall, out = run_batch(engine, eng, nthread, b)
                    walls.append(wall)
                    diverged += int(np.sum(np.asarray(out.diverged)))
                    unreached += int(np.sum(~np.asarray(out.reached)))
                wall = float(np.median(walls))
                r = {"engine": engine, "batch": b, "steps_per_s": b * config.n_k * config.substeps / wall,
                     "paths_per_s": b / wall, "compile_s": compiled[engine, b][1], "wall_s": wall,
                     "diverged": diverged, "unreached": unreached, "calls": args.repeats}
            rows.append(r)
            print(f"{r['engine']:<16} {r['batch']:>7} {r['steps_per_s']:>12,.0f} {r['paths_per_s']:>9.2f} "
                  f"{r['compile_s']:>10.1f} {r['wall_s']:>8.2f} {r.get('diverged', ''):>8} "
                  f"{r.get('unreached', ''):>9}", flush=True)
            write()

    if args.nan_check:
        engine = args.nan_engine or ("mjx" if jax.default_backend() == "gpu" else "c")
        while (stats[engine].paths if engine in stats else 0) < args.nan_check:
            if over_budget(engine, args.nan_batch):
                notes.append(f"time budget: NaN check on {engine} stopped at "
                             f"{stats[engine].paths if engine in stats else 0} of {args.nan_check} paths")
                print("# " + notes[-1])
                break
            run_batch(engine, engine, None, args.nan_batch)
            s = stats[engine]
            print(f"# NaN check {engine}: {s.paths} paths, {s.diverged} diverged, {s.nonfinite} non-finite, "
                  f"{s.unreached} unreachable ({time.perf_counter() - start:.0f} s)", flush=True)
            write()
    write()
    for label, s in stats.items():
        print(f"# random paths on {label}: " + _stats_line(s.summary()))
    print(f"# total {time.perf_counter() - start:.0f} s")
    return rows, {k: s.summary() for k, s in stats.items()}


def _q(d):
    return "-" if d is None else f"{d['median']:.1f} [{d['p05']:.1f}, {d['p95']:.1f}] max {d['max']:.0f}"


def _stats_line(s):
    return (f"{s['paths']} paths: {s['diverged']} diverged, {s['nonfinite_forces']} non-finite forces, "
            f"{s['unreached']} unreachable, {s['inserted_target_clip']} in the target clip; |F| N median "
            f"[p5, p95]: drag median {_q(s['drag_median_N'])}, drag peak {_q(s['drag_peak_N'])}, clip peak "
            f"{_q(s['clip_peak_N'])}")


def markdown(result) -> str:
    lines = [result["header"], "", f"`{result['command']}`", "",
             "| engine | batch | physics steps/s | paths/s | compile s | wall s a call | diverged | unreached |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in result["rows"]:
        lines.append(f"| {r['engine']} | {r['batch']} | {r['steps_per_s']:,.0f} | {r['paths_per_s']:.2f} | "
                     f"{r['compile_s']:.1f} | {r['wall_s']:.2f} | {r.get('diverged', '')} | {r.get('unreached', '')} |")
    mjx = [r for r in result["rows"] if r["engine"] == "mjx" and r["batch"] >= 4096]
    if mjx:
        best = max(r["steps_per_s"] for r in mjx)
        lines += ["", f"MJX at batch >= 4,096: best {best:,.0f} steps/s; target {TARGET_STEPS_PER_S:,} "
                      f"({'met' if best >= TARGET_STEPS_PER_S else 'not met'})."]
    lines += ["", "Random paths (every timed call and NaN-check batch; |F| of reached, finite paths, N: "
              "median [5th, 95th percentile] and max over paths):", "",
              "| engine | paths | diverged | non-finite forces | unreachable | in target clip | drag median | "
              "drag peak | clip peak |", "| --- | ---: | ---: | ---: | ---: | ---: | --- | --- | --- |"]
    for label, s in result["random_paths"].items():
        lines.append(f"| {label} | {s['paths']} | {s['diverged']} | {s['nonfinite_forces']} | {s['unreached']} | "
                     f"{s['inserted_target_clip']} | {_q(s['drag_median_N'])} | {_q(s['drag_peak_N'])} | "
                     f"{_q(s['clip_peak_N'])} |")
    lines += [f"- {n}" for n in result["notes"]]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
