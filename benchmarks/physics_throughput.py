"""Physics throughput per scene and engine (physics steps per second, summed over envs).

Rows, per scene and model variant:

* ``mujoco-1thread``: MuJoCo C on one thread, ``mj_step(m, d, n)`` on one ``MjData`` (the
  reference rate ``r1``).
* ``c``: the ``c`` engine of `mjxassembly.physics` through the jitted interface
  (``jit(lax.scan(vmap(model.step)))``, one ``pure_callback`` per call for the whole batch) on
  all cores, with the scene's contact groups (``c``: ``Batch.rollout`` recording ``ncon`` and
  ``qpos`` per substep, plus one ``mj_kinematics`` + ``mj_collision`` per (env, substep) that
  touched) and without (``c-nogroups``: no contact matrix, one ``Batch.step(nstep=substeps)``).
  ``efficiency = rate / (ncores * r1)`` (target >= 70 %). ``--c-devices`` says where the
  jitted scan around the callback runs: ``cpu`` (the JAX CPU device, as on a CPU-only host,
  where the ``c`` engine is the default) and/or ``default`` (JAX's default device: on a GPU
  host the state then lives on the GPU and every call adds device-host copies); on a
  CPU-only host the two are the same and one row is timed. The row's ``device`` says which.
  ``--c-device-sites on|off`` forces the engine's site-pose path (``auto``: site poses from
  the body poses on the JAX side only where JAX places arrays on an accelerator, else
  MuJoCo's site arrays through the callback), so the ``cpu`` and ``default`` rows can be
  compared on the same path; the row's ``device_sites`` says which was asked.
* ``mujoco.batch``: ``mujoco.batch.Batch.step`` (MuJoCo's own C++ thread pool, no Python per
  env): the ceiling a host-side engine can reach on these cores, for comparison.
* ``mjx``: ``jit(lax.scan(vmap(model.step)))`` at each batch size; compile time (lower +
  compile) reported separately; one warm-up call, then a timed call with
  ``block_until_ready``.

MJX knobs (``--variants``; names joined with ``+`` combine, e.g. ``iter2+ls4+maxcon32``):

* number of potential contacts: MJX reserves every contact a candidate geom pair can produce
  (the installation scene: 445 contacts, 457 constraint rows per env) and solves them all;
  ``maxconN`` adds the MJCF numeric ``max_contact_points`` (keep the N deepest contacts per
  condim group), ``maxpairsN`` adds ``max_geom_pairs`` (a bounding-sphere broad phase keeps the
  N closest pairs per collision function). Both change results when more contacts are active,
  and only MJX reads them; explicit ``<pair>`` / contype filtering in the scene is the exact fix.
* solver: ``iterN`` (``opt.iterations``), ``lsN`` (``opt.ls_iterations``), ``cg`` / ``newton``
  (``opt.solver``), ``dense`` / ``sparse`` (``opt.jacobian``), ``nowarmstart``
  (``mjDSBL_WARMSTART``), ``elliptic`` / ``pyramidal`` (``opt.cone``).
* others: ``euler`` (integrator), ``nocontact`` (``mjDSBL_CONTACT``: the contact-free upper
  bound), ``substepsN`` is the ``--substeps`` flag, not a variant.

Quick CPU check::

    python benchmarks/physics_throughput.py --batches 64 --steps 20

GPU (the lead)::

    python benchmarks/physics_throughput.py --engines mjx --batches 1024 4096 16384 32768 \\
        --variants base iter2+ls4 maxcon32 iter2+ls4+maxcon32 --out results.json
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import re
import time
from pathlib import Path
from typing import Callable, Optional

# The XLA:CPU flags of mjxassembly.xla_flags (the batched-Cholesky deadlock of vmapped MJX on
# few cores; MJX compile/run time growing with chain depth under jaxlib < 0.11's fusion
# emitters), as in the tests and the other benchmarks. Set before JAX starts.
from mjxassembly.xla_flags import set_cpu_flags  # noqa: E402  (never imports JAX)

set_cpu_flags()

import jax  # noqa: E402  (after XLA_FLAGS)
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjxassembly import SCENES_DIR, physics  # noqa: E402

ENGINES = ("mujoco-1thread", "c", "c-nogroups", "mujoco.batch", "mjx")


@dataclasses.dataclass(frozen=True)
class Scene:
    name: str
    xml: str
    """Self-contained MJCF text."""
    contact_groups: dict
    """Contact groups the task uses (passed to the ``c``/``mjx`` rows)."""
    base_dir: Optional[str] = None
    """Folder for relative includes/assets of ``xml`` (None: none needed)."""


def load_scene(name: str) -> Optional[Scene]:
    """``installation``, ``cable`` (``scenes/cable.xml``) or a path to an MJCF file."""
    if name == "installation":
        from mjxassembly import scene

        return Scene(name, scene.installation_xml(), dict(scene.CONTACT_GROUPS))
    path = SCENES_DIR / "cable.xml" if name == "cable" else Path(name)
    if not path.is_file():
        return None
    return Scene(name, path.read_text(), {}, str(path.parent))


# --- variants ---------------------------------------------------------------------------


def _numeric(xml: str, name: str, value: int) -> str:
    block = f'<custom><numeric name="{name}" data="{value}"/></custom>'
    return re.sub(r"</mujoco>\s*$", block + "\n</mujoco>\n", xml.rstrip() + "\n")


def _set_opt(field: str, value) -> Callable[[mujoco.MjModel], None]:
    def apply(m):
        setattr(m.opt, field, value)

    return apply


def _disable(bit) -> Callable[[mujoco.MjModel], None]:
    def apply(m):
        m.opt.disableflags |= bit

    return apply


_MODEL_KNOBS = {
    "cg": _set_opt("solver", mujoco.mjtSolver.mjSOL_CG),
    "newton": _set_opt("solver", mujoco.mjtSolver.mjSOL_NEWTON),
    "dense": _set_opt("jacobian", mujoco.mjtJacobian.mjJAC_DENSE),
    "sparse": _set_opt("jacobian", mujoco.mjtJacobian.mjJAC_SPARSE),
    "elliptic": _set_opt("cone", mujoco.mjtCone.mjCONE_ELLIPTIC),
    "pyramidal": _set_opt("cone", mujoco.mjtCone.mjCONE_PYRAMIDAL),
    "euler": _set_opt("integrator", mujoco.mjtIntegrator.mjINT_EULER),
    "nowarmstart": _disable(mujoco.mjtDisableBit.mjDSBL_WARMSTART),
    "nocontact": _disable(mujoco.mjtDisableBit.mjDSBL_CONTACT),
}


def parse_variant(variant: str) -> tuple[list, list]:
    """The knobs of ``variant`` (module docstring) as ``(numerics, edits)``: MJCF numerics
    ``[(name, value)]`` and ``MjModel`` edits; ValueError for an unknown knob."""
    numerics, edits = [], []
    for knob in variant.split("+"):
        if knob == "base":
            continue
        if knob in _MODEL_KNOBS:
            edits.append(_MODEL_KNOBS[knob])
        elif m := re.fullmatch(r"iter(\d+)", knob):
            edits.append(_set_opt("iterations", int(m.group(1))))
        elif m := re.fullmatch(r"ls(\d+)", knob):
            edits.append(_set_opt("ls_iterations", int(m.group(1))))
        elif m := re.fullmatch(r"maxcon(\d+)", knob):
            numerics.append(("max_contact_points", int(m.group(1))))
        elif m := re.fullmatch(r"maxpairs(\d+)", knob):
            numerics.append(("max_geom_pairs", int(m.group(1))))
        else:
            raise ValueError(f"unknown variant knob {knob!r} (see the module docstring)")
    return numerics, edits


def make_variant(scene: Scene, variant: str) -> mujoco.MjModel:
    """Compile ``scene`` with the knobs of ``variant`` (module docstring)."""
    numerics, edits = parse_variant(variant)
    xml = scene.xml
    for name, value in numerics:
        xml = _numeric(xml, name, value)
    if scene.base_dir:
        # includes and assets resolve relative to the scene file
        path = Path(scene.base_dir) / f".physics_throughput_{os.getpid()}.xml"
        path.write_text(xml)
        try:
            model = mujoco.MjModel.from_xml_path(str(path))
        finally:
            path.unlink()
    else:
        model = mujoco.MjModel.from_xml_string(xml)
    for edit in edits:
        edit(model)
    return model


# --- initial states ---------------------------------------------------------------------


def initial(m: mujoco.MjModel, batch: int, seed: int = 0):
    """qpos [B, nq] around the first keyframe (or qpos0) and servo targets holding it."""
    rng = np.random.default_rng(seed)
    q0 = m.key_qpos[0].copy() if m.nkey else m.qpos0.copy()
    qpos = np.tile(q0, (batch, 1))
    hinge = np.flatnonzero(
        (m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE) | (m.jnt_type == mujoco.mjtJoint.mjJNT_SLIDE)
    )
    adr = m.jnt_qposadr[hinge]
    qpos[:, adr] += rng.uniform(-0.05, 0.05, (batch, len(adr)))
    ctrl = np.zeros((batch, m.nu))
    for i in range(m.nu):
        if m.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT and m.actuator_biastype[i] == 1:
            ctrl[:, i] = qpos[:, m.jnt_qposadr[m.actuator_trnid[i, 0]]]  # position servo: hold
    return qpos, ctrl


# --- rows -------------------------------------------------------------------------------


def bench_single_thread(m: mujoco.MjModel, steps: int, clock=time.perf_counter) -> dict:
    qpos, ctrl = initial(m, 1)
    d = mujoco.MjData(m)
    d.qpos[:], d.ctrl[:] = qpos[0], ctrl[0]
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, min(steps, 100))  # warm caches
    t = clock()
    mujoco.mj_step(m, d, steps)
    return {"rate": steps / (clock() - t), "batch": 1, "threads": 1}


def bench_mujoco_batch(
    m: mujoco.MjModel, batch: int, steps: int, nthread: int, clock=time.perf_counter
) -> dict:
    from mujoco import batch as mjbatch

    qpos, ctrl = initial(m, batch)
    b = mjbatch.Batch(m, nsim=batch, nthread=nthread)
    b.qpos[...] = qpos
    b.ctrl[...] = ctrl
    b.forward()
    b.step(nstep=2)
    t = clock()
    b.step(nstep=steps)
    return {"rate": batch * steps / (clock() - t), "batch": batch, "threads": nthread}


def bench_interface(
    model: physics.Model, batch: int, calls: int, substeps: int, device=None,
    clock=time.perf_counter,
) -> dict:
    """jit(scan over ``calls`` of vmap(model.step)) from a broadcast single-env reset.

    ``device``: a ``jax.Device`` to run on (None: JAX's default device).
    """
    if device is not None:
        with jax.default_device(device):
            return bench_interface(model, batch, calls, substeps, clock=clock)
    qpos, ctrl = initial(model.mj_model, batch)
    one = jax.jit(model.reset)(jnp.asarray(qpos[0]), ctrl=jnp.asarray(ctrl[0]))
    state = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), one)
    state = state.replace(qpos=jnp.asarray(qpos, state.qpos.dtype))  # the state is complete
    ctrl = jnp.asarray(ctrl, state.qpos.dtype)
    step = jax.vmap(lambda s, u: model.step(s, u, substeps))

    def rollout(state, ctrl):
        return jax.lax.scan(lambda s, _: (step(s, ctrl), None), state, None, length=calls)[0]

    t = time.perf_counter()
    compiled = jax.jit(rollout, donate_argnums=0).lower(state, ctrl).compile()
    compile_s = time.perf_counter() - t
    state = jax.block_until_ready(compiled(state, ctrl))  # warm-up
    t = clock()
    state = jax.block_until_ready(compiled(state, ctrl))
    elapsed = clock() - t
    return {
        "rate": batch * calls * substeps / elapsed,
        "batch": batch,
        "compile_s": compile_s,
        "diverged": int(np.asarray(state.diverged).sum()),
    }


def run(args, emit: Callable[[dict], None]) -> None:
    """Time every requested row; ``emit`` receives each as soon as it is measured."""
    ncores = args.nthread or len(os.sched_getaffinity(0))
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    # on a CPU-only host JAX's default device is the CPU: one row, not two identical ones
    c_devices = list(dict.fromkeys(
        "cpu" if d == "default" and jax.default_backend() == "cpu" else d
        for d in args.c_devices
    ))
    for scene_name in args.scenes:
        scene = load_scene(scene_name)
        if scene is None:
            print(f"# scene {scene_name!r}: not found, skipped")
            continue
        for variant in args.variants:
            m = make_variant(scene, variant)
            base = {"scene": scene_name, "variant": variant, "substeps": args.substeps}
            r1 = None
            if "mujoco-1thread" in args.engines or "c" in args.engines:
                r1 = bench_single_thread(m, max(args.steps * args.substeps, 2000), clock)["rate"]
                if "mujoco-1thread" in args.engines:
                    emit({**base, "engine": "mujoco-1thread", "batch": 1, "threads": 1,
                          "rate": r1})
            for engine in ("c", "c-nogroups", "mujoco.batch"):
                if engine not in args.engines:
                    continue
                for batch in args.c_batches or [args.c_batch_per_core * ncores]:
                    for where in c_devices if engine != "mujoco.batch" else ["cpu"]:
                        if engine == "mujoco.batch":
                            res = bench_mujoco_batch(m, batch, args.steps * args.substeps, ncores,
                                                     clock)
                        else:
                            groups = scene.contact_groups if engine == "c" else None
                            model = physics.make_model(m, engine="c", contact_groups=groups,
                                                       nthread=ncores)
                            if args.c_device_sites != "auto":
                                model._impl.device_sites = args.c_device_sites == "on"
                            device = jax.devices("cpu")[0] if where == "cpu" else None
                            res = bench_interface(model, batch, args.steps, args.substeps, device,
                                                  clock)
                        res["threads"] = ncores
                        res["device"] = where
                        if engine != "mujoco.batch":
                            res["device_sites"] = args.c_device_sites
                        if r1:
                            res["efficiency"] = res["rate"] / (ncores * r1)
                        emit({**base, "engine": engine, **res})
            if "mjx" in args.engines:
                model = physics.make_model(m, engine="mjx", contact_groups=scene.contact_groups)
                for batch in args.batches:
                    res = bench_interface(model, batch, args.steps, args.substeps, clock=clock)
                    emit({**base, "engine": "mjx", **res})


_HEADER = f"{'scene':<13} {'variant':<22} {'engine':<15} {'device':<7} {'batch':>7} " \
          f"{'steps/s':>12} {'compile s':>9} {'eff.':>6} {'div.':>5}"


def _print(row: dict) -> None:
    eff = f"{100 * row['efficiency']:5.1f}%" if "efficiency" in row else ""
    comp = f"{row['compile_s']:9.1f}" if "compile_s" in row else ""
    div = str(row.get("diverged", ""))
    print(f"{row['scene']:<13} {row['variant']:<22} {row['engine']:<15} "
          f"{row.get('device', ''):<7} {row['batch']:>7} "
          f"{row['rate']:>12,.0f} {comp:>9} {eff:>6} {div:>5}", flush=True)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=__doc__.split("\n\n", 1)[1])
    p.add_argument("--scenes", "--scene", nargs="+", default=["installation", "cable"],
                   help="installation, cable (scenes/cable.xml) or MJCF paths")
    p.add_argument("--engines", nargs="+", default=list(ENGINES), choices=ENGINES)
    p.add_argument("--batches", nargs="+", type=int, default=[1024, 4096, 16384, 32768],
                   help="MJX batch sizes")
    p.add_argument("--c-batches", nargs="+", type=int, default=None,
                   help="C-engine batch sizes (default: --c-batch-per-core x cores)")
    p.add_argument("--c-batch-per-core", type=int, default=16)
    p.add_argument("--c-devices", nargs="+", default=["cpu", "default"],
                   choices=["cpu", "default"],
                   help="where the c rows' jitted scan runs (see above)")
    p.add_argument("--c-device-sites", choices=["auto", "on", "off"], default="auto",
                   help="c rows: site poses from the body poses on the JAX side (on) or "
                        "MuJoCo's site arrays through the callback (off); auto: the engine's "
                        "default, on only where JAX places arrays on an accelerator")
    p.add_argument("--steps", type=int, default=100, help="calls per timed scan")
    p.add_argument("--substeps", type=int, default=10, help="physics steps per call")
    p.add_argument("--variants", nargs="+", default=["base"],
                   help="model variants, knobs joined with '+' (see above)")
    p.add_argument("--nthread", type=int, default=None, help="C threads (default: all cores)")
    p.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                   help="cpu: rates from process CPU time (all threads) instead of wall time; "
                        "with --nthread 1 a load-robust measure of the engine's overhead on a "
                        "shared machine (mjx rows: XLA's threads count too)")
    p.add_argument("--out", type=Path, default=None, help="write the rows as JSON here")
    args = p.parse_args(argv)
    for v in args.variants:  # fail before any timing
        try:
            parse_variant(v)
        except ValueError as e:
            p.error(str(e))
    meta = {
        "date": datetime.date.today().isoformat(),
        "device": str(jax.devices()[0].device_kind),
        "backend": jax.default_backend(),
        "cpu_count": len(os.sched_getaffinity(0)),
        "machine": platform.processor() or platform.machine(),
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()},
    }
    print(f"# {meta['date']}  device {meta['device']} ({meta['backend']}), "
          f"{meta['cpu_count']} CPUs, jax {meta['jax']}, mujoco {meta['mujoco']}")
    print(_HEADER)
    rows = []

    def emit(row):  # print and save each row at once: a long MJX compile may be cut off
        rows.append(row)
        _print(row)
        if args.out:
            args.out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))

    run(args, emit)


if __name__ == "__main__":
    main()
