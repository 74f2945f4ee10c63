"""Where a call of the ``c`` physics engine spends its time, by batch (issue 2's 70 % target).

The ``c`` engine (`mjxassembly.physics`) steps every env of a call on MuJoCo's C++ thread pool
(``mujoco.batch.Batch``); the rest of the call runs on one thread while the pool waits: the
JAX side (packing the state into one row per env, the ``pure_callback`` itself, slicing the
outputs, the divergence check, and on a GPU host the device-host copies) and the numpy side of
``_host`` (writing the rows into the ``Batch``, converting its float64 outputs). By Amdahl's
law that serial part, per env and call, is what keeps the engine below the pool's own rate on
many cores. Per batch this script times, with ``--calls`` calls of ``--substeps`` substeps in
one jitted ``lax.scan`` (as `physics_throughput.py`'s ``c`` rows):

* ``call``: the whole jitted call (best of ``--repeats`` scans), per call;
* ``jax side``: the same scan with ``_host`` replaced by its cached outputs, so no physics runs
  and nothing is copied into the ``Batch`` (the JAX side and the callback's overhead);
* ``host``: ``_host`` on numpy inputs, outside JAX (the rows written, the rollout, the
  outputs converted), and ``host serial``: the same with the pool's call answered from a cache
  (the numpy side alone);
* ``rollout``: ``Batch.rollout`` alone (``Batch.step`` for a scene without contact groups; the
  parallel part);
* ``serial``: ``jax side + host serial``, in microseconds per env and call, both timed directly
  (a difference of two noisy call times would drown it), and the pool's share
  ``rollout / call``, which bounds the engine's rate at ``share x`` the pool's.

The ``pool at N threads`` column projects the call onto ``--project`` threads, taking the
rollout as perfectly parallel and the serial part as fixed: ``rollout x threads / N + serial``,
and prints the share that leaves the pool. Compare it with `physics_throughput.py`'s ``c`` /
``mujoco.batch`` ratio on a host with that many cores.

    python benchmarks/c_engine_split.py                                  # batches 256 1024 4096
    python benchmarks/c_engine_split.py --device default --project 16    # on a GPU host
    python benchmarks/c_engine_split.py --rows-per-copy 1000000          # copies on one thread
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import time
from pathlib import Path

import jax
import numpy as np

from mjxassembly import physics
from physics_throughput import bench_interface, initial, load_scene


def _best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def split(model: physics.Model, batch: int, calls: int, substeps: int, repeats: int,
          device=None) -> dict:
    """The call-time split of one batch (seconds per call; see the module docstring)."""
    if model.engine != "c":
        raise ValueError(f"c_engine_split: the model's engine is {model.engine!r}, not 'c'")
    eng = model._impl

    def per_call() -> float:
        rate = max(bench_interface(model, batch, calls, substeps, device)["rate"]
                   for _ in range(repeats))
        return batch * substeps / rate

    call = per_call()
    # the rows _host receives: the state packed as the JAX side packs it
    qpos, ctrl = initial(eng._m, batch)
    packed = np.zeros((batch, eng._nin), np.float32)
    packed[:, slice(*eng._slices_in["qpos"])] = qpos
    packed[:, slice(*eng._slices_in["ctrl"])] = ctrl
    packed[:, slice(*eng._slices_in["mocap_pos"])] = np.ravel(model._mocap_pos0)
    packed[:, slice(*eng._slices_in["mocap_quat"])] = np.ravel(model._mocap_quat0)
    with jax.default_device(device) if device is not None else contextlib.nullcontext():
        device_sites = eng.sites_on_device()  # the path the jitted calls above took
    host = functools.partial(eng._host, substeps, (), np.dtype(model._dtype), device_sites, packed)
    t_host = _best(host, repeats)
    b = eng._get_batch(batch)
    ids = None if batch == b.nsim else np.arange(batch, dtype=np.int32)
    kind = "rollout" if model.ngroups else "step"  # what _host calls
    if kind == "rollout":
        pool = functools.partial(b.rollout, substeps, record=("ncon", "qpos"), ids=ids)
    else:
        pool = functools.partial(b.step, ids, nstep=substeps)
    rollout = _best(pool, repeats)
    # _host without the physics: the pool's call answered by its last result
    done = pool()
    object.__setattr__(b, kind, lambda *a, **k: done)  # an instance attribute shadows the method
    try:
        host_serial = _best(host, repeats)
    finally:
        object.__delattr__(b, kind)
    # the JAX side without _host: each kind of callback (the single-env reset, the batched
    # step) answered by its first outputs
    real, answers = eng._host, {}

    def cached(substeps, names, dtype, device_sites, packed, *params):
        key = (substeps, names, device_sites, np.shape(packed))
        if key not in answers:
            answers[key] = real(substeps, names, dtype, device_sites, packed, *params)
        return answers[key]

    eng._host = cached  # an instance attribute shadows the method
    try:
        jax_side = per_call()
    finally:
        del eng._host
    serial = jax_side + host_serial
    return {"batch": batch, "threads": eng._nthread, "call_s": call, "jax_side_s": jax_side,
            "host_s": t_host, "host_serial_s": host_serial, "rollout_s": rollout,
            "serial_s": serial, "serial_us_per_env": 1e6 * serial / batch,
            "pool_share": rollout / call}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("--scene", default="installation", help="installation, cable or an MJCF path")
    p.add_argument("--batches", nargs="+", type=int, default=[256, 1024, 4096])
    p.add_argument("--calls", type=int, default=20, help="calls per timed scan")
    p.add_argument("--substeps", type=int, default=10, help="physics steps per call")
    p.add_argument("--repeats", type=int, default=3, help="best of this many timings")
    p.add_argument("--nthread", type=int, default=None, help="C threads (default: all cores)")
    p.add_argument("--device", choices=("cpu", "default"), default="cpu",
                   help="where the jitted scan runs: the JAX CPU device, or JAX's default "
                        "(a GPU host's GPU: the state then crosses to the host every call)")
    p.add_argument("--device-sites", choices=("auto", "on", "off"), default="auto",
                   help="the engine's site-pose path (physics._CEngine.device_sites; auto: "
                        "from the body poses on the JAX side only off a CPU)")
    p.add_argument("--rows-per-copy", type=int, default=None, metavar="R",
                   help="the engine's _ROWS_PER_COPY: blocks of at least R rows go to the copy "
                        "threads (default: the engine's, 512; a value above the batch copies on "
                        "one thread, as before the copy threads)")
    p.add_argument("--project", type=int, default=16, metavar="N",
                   help="threads to project the pool's share onto")
    p.add_argument("--out", type=Path, help="write the rows as JSON here")
    args = p.parse_args(argv)
    for name in ("calls", "substeps", "repeats", "project", "rows_per_copy"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if any(b < 1 for b in args.batches):
        p.error("--batches must be >= 1")
    scene = load_scene(args.scene)
    if scene is None:
        p.error(f"--scene {args.scene!r}: not found")
    nthread = args.nthread or len(os.sched_getaffinity(0))
    model = physics.make_model(scene.xml, engine="c", contact_groups=scene.contact_groups,
                               nthread=nthread)
    if args.device_sites != "auto":
        model._impl.device_sites = args.device_sites == "on"
    if args.rows_per_copy is not None:
        model._impl._ROWS_PER_COPY = args.rows_per_copy
    device = jax.devices("cpu")[0] if args.device == "cpu" else None
    print(f"# {time.strftime('%Y-%m-%d')}  {jax.devices()[0].device_kind} ({jax.default_backend()}),"
          f" {len(os.sched_getaffinity(0))} CPUs, {nthread} C threads, scan on {args.device},"
          f" {args.substeps} substeps per call, device sites {args.device_sites},"
          f" rows per copy {model._impl._ROWS_PER_COPY},"
          f" jax {jax.__version__}")
    print(f"{'batch':>6} {'call ms':>9} {'jax side':>9} {'host ms':>9} {'host ser.':>9} {'rollout':>9} "
          f"{'serial us/env':>14} {'pool share':>10} {f'pool at {args.project} thr':>15}")
    rows = []
    for batch in args.batches:
        r = split(model, batch, args.calls, args.substeps, args.repeats, device)
        projected = r["rollout_s"] * nthread / args.project
        r["projected_share"] = projected / (projected + r["serial_s"])
        rows.append(r)
        print(f"{batch:>6} {1e3 * r['call_s']:>9.2f} {1e3 * r['jax_side_s']:>9.2f} "
              f"{1e3 * r['host_s']:>9.2f} {1e3 * r['host_serial_s']:>9.2f} {1e3 * r['rollout_s']:>9.2f} "
              f"{r['serial_us_per_env']:>14.2f} {100 * r['pool_share']:>9.1f}% "
              f"{100 * r['projected_share']:>14.1f}%", flush=True)
        if args.out:
            args.out.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()},
                                            "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
