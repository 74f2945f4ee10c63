"""The cable-routing cell (`mjxassembly.envs.cable_scene`) and its path executor (`envs.cable`).

The full scene runs on the `c` engine (MJX takes minutes to compile it on a CPU, DESIGN.md
"Physics"); one MJX check runs a reduced variant (3 segments) for a few control steps.
"""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjxassembly import SCENES_DIR
from mjxassembly.envs import cable, cable_scene
from mjxassembly.xla_flags import set_cpu_flags


# --- scene ---------------------------------------------------------------------------------


@pytest.mark.parametrize("group", sorted(cable_scene.GROUPS))
def test_scene_loads_in_mujoco_and_mjx(group):
    from mujoco import mjx

    m = cable_scene.load_cable(group, 8)
    # 7 arm hinges + the guide's press pad + 8 segments x 2 hinges + 4 clip jaws = 28 dofs
    assert (m.nq, m.nv, m.nu) == (28, 28, 7)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    mjx.put_model(m)


def test_committed_scene_files_are_the_builder_output():
    for group in cable_scene.GROUPS:
        text = (SCENES_DIR / f"cable_{group.lower()}.xml").read_text()
        assert text == cable_scene.cable_xml(group, 8, inline_panda=False)
    assert (SCENES_DIR / "cable.xml").read_text() == cable_scene.cable_xml("SPC", 8, inline_panda=False)
    m = mujoco.MjModel.from_xml_path(str(SCENES_DIR / "cable.xml"))
    assert m.nv == cable_scene.load_cable("SPC", 8).nv


def test_cable_groups_follow_the_bundle_model():
    spc = cable_scene.GROUPS["SPC"]
    # 6 wires: 1.3 mm * sqrt(6 / 0.7) + 0.6 mm = 1.3 * 2.92770 + 0.6 = 4.406 mm -> 4.41 mm;
    # 6 * 5 + 5 = 35 g/m; EI = 36 * 2e-5 = 7.2e-4 N m^2
    assert spc.diameter == pytest.approx(4.41e-3)
    assert spc.linear_density == pytest.approx(0.035)
    assert spc.bending_stiffness == pytest.approx(7.2e-4)
    m = cable_scene.load_cable("SPC", 8)
    seg = m.joint("cable_j3_yaw").id
    # hinge stiffness EI / l = 7.2e-4 / 0.075 = 0.0096 N m / rad; segment mass 0.035 * 0.075
    assert m.jnt_stiffness[seg] == pytest.approx(0.0096)
    assert m.body("cable_3").mass[0] == pytest.approx(0.035 * 0.075)
    assert m.geom("cable_g3").size[0] == pytest.approx(4.41e-3 / 2)
    assert cable_scene.GROUPS["TPC"].bending_stiffness > spc.bending_stiffness


def _colliding_pairs(m):
    pairs = set()
    for i in range(m.ngeom):
        for j in range(i + 1, m.ngeom):
            if m.geom_bodyid[i] == m.geom_bodyid[j]:
                continue
            if (m.geom_contype[i] & m.geom_conaffinity[j]) or (m.geom_contype[j] & m.geom_conaffinity[i]):
                pairs.add(frozenset((m.geom(i).name, m.geom(j).name)))
    return pairs


def test_contact_filter_selects_only_the_pairs_that_can_touch():
    m = cable_scene.load_cable("SPC", 8)
    pairs = _colliding_pairs(m)
    # Route lengths in the table plane: |(0.55, -0.30) -> (0.50, -0.10)| = sqrt(0.05^2 + 0.2^2)
    # = 0.20616 m to clip 1, twice that, 0.41231 m, to clip 2. Segment i spans
    # [0.075 i, 0.075 (i + 1)]; it gets a clip's bit if its end is past route - 0.0375 and its
    # start before route + 0.25: clip 1 -> i in 2..6, clip 2 -> i in 4..7.
    expected = set()
    for i in range(8):
        for other in ("table", "panda_left_pad", "panda_right_pad", "panda_press_pad"):
            expected.add(frozenset((f"cable_g{i}", other)))
        for k, segments in ((1, range(2, 7)), (2, range(4, 8))):
            if i in segments:
                for side in ("left", "right"):
                    expected.add(frozenset((f"cable_g{i}", f"clip{k}_{side}")))
    assert pairs == expected
    assert len(pairs) == 8 * 4 + 5 * 2 + 4 * 2  # 50


def test_scene_builder_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown cable group"):
        cable_scene.cable_xml("XYZ")
    with pytest.raises(ValueError, match="n_segments"):
        cable_scene.cable_xml("SPC", 1)
    with pytest.raises(ValueError, match="cone"):
        cable_scene.cable_xml("SPC", cone="round")
    with pytest.raises(ValueError, match="clip_gap"):
        cable_scene.CellLayout(clip_gap=1.5)
    with pytest.raises(ValueError, match="poles"):
        cable_scene.CableGroup.from_poles("X", 0)


# --- executor (c engine, full scene) -----------------------------------------------------------


@pytest.fixture(scope="module")
def t1():
    ex = cable.CableExecutor(cable.CableConfig(group="SPC", task="T1"), engine="c")
    return ex, jax.jit(ex.rollout)


@pytest.fixture(scope="module")
def taught_rollout(t1):
    ex, run = t1
    points, _ = cable.taught_path("SPC", "T1")
    return run(jnp.asarray(points, jnp.float32)[None])


def test_taught_path_inserts_the_cable_with_plausible_forces(t1, taught_rollout):
    ex, _ = t1
    out = taught_rollout
    assert bool(out.reached[0]) and not bool(out.diverged[0])
    assert out.forces.shape == (1, ex.n_k, 3) == (1, 300, 3)
    assert bool(out.inserted[0, 0]) and not bool(out.inserted[0, 1])
    norm = np.linalg.norm(np.asarray(out.forces[0]), axis=-1)
    # Measured (SPC T1, nominal physics): dragging the cable through the guide 2.4-3.5 N (the
    # press pad's ~3.5 N times the pads' friction 0.3 on press and lips, plus table friction),
    # the peak 15.0 N while the cable snaps under clip 1's jaws (the paper, Table I: 9.7 N
    # peak, 4.3 N mean on SPC T1).
    drag = norm[40:220]
    assert 1.5 < np.median(drag) < 5.0
    assert drag.max() < 8.0
    assert 10.0 < norm[240:].max() < 40.0
    # the TCP follows the path: the end is within 3 mm of P_e (servo sag under the load)
    points, _ = cable.taught_path("SPC", "T1")
    assert np.linalg.norm(np.asarray(out.tcp[0, -1]) - points[-1]) < 3e-3


def test_random_paths_with_randomised_physics_stay_finite(t1):
    ex, run = t1
    key = jax.random.PRNGKey(0)
    k_path, k_params = jax.random.split(key)
    points, mutable = cable.taught_path("SPC", "T1")
    batch = 6
    # the GA's mutations: waypoints P_w1..P_w7 moved by up to 3 cm on each axis
    noise = jax.random.uniform(k_path, (batch, 11, 3), minval=-0.03, maxval=0.03)
    mask = jnp.concatenate([jnp.zeros(1), jnp.asarray(mutable, jnp.float32), jnp.zeros(1)])
    low, high = cable.workspace()
    paths = jnp.clip(jnp.asarray(points)[None] + noise * mask[None, :, None], low, high)
    params = ex.sample_params(k_params, batch)
    out = run(paths, params)
    assert not bool(jnp.any(out.diverged))
    assert bool(jnp.all(out.reached))
    assert bool(jnp.all(jnp.isfinite(out.forces)))
    # bounded by what the arm can push: 87 N m at joints 2 and 4 over >= 0.3 m levers (a path
    # that presses the cable into the table reaches 180 N; 256 random paths peaked there)
    assert float(jnp.max(jnp.linalg.norm(out.forces, axis=-1))) < 400.0


def test_unreachable_paths_are_flagged(t1):
    ex, run = t1
    points, _ = cable.taught_path("SPC", "T1")
    outside = points.copy()
    outside[5] = [1.2, 0.0, 0.10]  # outside the workspace and out of the Panda's reach
    wrong_start = points.copy()
    wrong_start[0] += [0.0, 0.01, 0.0]  # 1 cm off the task's start
    paths = jnp.asarray(np.stack([points, outside, wrong_start]), jnp.float32)
    forces, reached = ex.execute(paths, jax.random.PRNGKey(0))
    assert forces.shape == (3, ex.n_k, 3)
    assert reached.tolist() == [True, False, False]


def test_plan_flags_ik_failure_out_of_reach(t1):
    ex, _ = t1
    points, _ = cable.taught_path("SPC", "T1")
    # widen the workspace so only the IK can fail: a point 1.5 m away is out of reach
    ex._ws_low, ex._ws_high = np.full(3, -5.0), np.full(3, 5.0)
    try:
        bad = points.copy()
        bad[5] = [1.5, 0.0, 0.1]
        _, ok = jax.jit(ex.plan)(jnp.asarray(bad, jnp.float32))
        _, ok_taught = jax.jit(ex.plan)(jnp.asarray(points, jnp.float32))
    finally:
        ex._ws_low, ex._ws_high = cable.workspace(ex.config.layout)
    assert not bool(ok)
    assert bool(ok_taught)


def test_sample_params_scale_the_documented_fields(t1):
    ex, _ = t1
    m = ex.mj_model
    params = ex.sample_params(jax.random.PRNGKey(3), 64)
    fr = np.asarray(params["geom_friction"])
    st = np.asarray(params["jnt_stiffness"])
    assert fr.shape == (64, m.ngeom, 3) and st.shape == (64, m.njnt)
    pad = m.geom("panda_press_pad").id
    # guide pads: 0.3 * (1 +- 0.25) -> [0.225, 0.375]
    assert fr[:, pad, 0].min() >= 0.225 - 1e-6 and fr[:, pad, 0].max() <= 0.375 + 1e-6
    assert fr[:, pad, 0].std() > 0.02
    # one factor for the whole cable: every hinge scaled alike
    hinges = [m.joint(f"cable_j{i}_{a}").id for i in range(8) for a in ("yaw", "pitch")]
    ratio = st[:, hinges] / m.jnt_stiffness[hinges]
    np.testing.assert_allclose(ratio, ratio[:, :1].repeat(len(hinges), 1), rtol=1e-5)
    assert ratio.min() >= 0.75 - 1e-6 and ratio.max() <= 1.25 + 1e-6
    # arm joints and cable geoms untouched
    np.testing.assert_array_equal(st[:, m.joint("panda_joint1").id], m.jnt_stiffness[m.joint("panda_joint1").id])
    np.testing.assert_allclose(fr[:, m.geom("cable_g0").id], np.broadcast_to(m.geom_friction[m.geom("cable_g0").id], (64, 3)))
    again = ex.sample_params(jax.random.PRNGKey(3), 64)
    np.testing.assert_array_equal(np.asarray(again["jnt_stiffness"]), st)


def test_executor_rejects_bad_input(t1):
    ex, _ = t1
    with pytest.raises(ValueError, match="waypoints"):
        ex.rollout(jnp.zeros((2, 3)))
    with pytest.raises(ValueError, match="leading axis"):
        ex.rollout(jnp.zeros((2, 11, 3)), {"jnt_stiffness": jnp.zeros((3, ex.mj_model.njnt))})
    with pytest.raises(ValueError, match="unknown cable group"):
        cable.CableConfig(group="ABC")
    with pytest.raises(ValueError, match="unknown task"):
        cable.CableConfig(task="T3")
    with pytest.raises(ValueError, match="multiple"):
        cable.CableConfig(control_dt=0.003)


def test_polyline_samples_follow_the_arc_length():
    points = jnp.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    samples = np.asarray(cable._polyline_samples(points, 10, 0.2))
    # t = k / 10, k = 1..10; the trapezoid is symmetric, so s(0.5) = 0.5 of the 2 m -> the
    # corner (1, 0, 0); s(1) = 1 -> the end. t = 0.1 lies in the acceleration phase:
    # v_max = 1 / (1 - 0.2) = 1.25, a = 1.25 / 0.2 = 6.25, s = 0.5 * 6.25 * 0.01 = 0.03125 of
    # 2 m = 0.0625 m along x.
    np.testing.assert_allclose(samples[4], [1.0, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(samples[-1], [1.0, 1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(samples[0], [0.0625, 0.0, 0.0], atol=1e-6)


# --- MJX on a reduced variant ------------------------------------------------------------------

_MJX_VS_C = """
import json, numpy as np, jax, jax.numpy as jnp
from mjxassembly.envs import cable
config = cable.CableConfig(group="SPC", task="T1", n_segments=3, duration=0.2)
points, _ = cable.taught_path("SPC", "T1")
path = jnp.asarray(np.stack([points[0], points[0] + [0.0, 0.004, 0.002]]), jnp.float32)[None]
out = {}
for engine in ("c", "mjx"):
    r = jax.jit(cable.CableExecutor(config, engine=engine).rollout)(path)
    out[engine] = {"reached": bool(r.reached[0]), "tcp": np.asarray(r.tcp).tolist(),
                   "forces": np.asarray(r.forces).tolist()}
print("RESULT" + json.dumps(out))
"""


def test_mjx_agrees_with_c_on_a_reduced_cable():
    # 3 segments, 0.2 s (10 control steps of 10 physics steps), in a subprocess with XLA's CPU
    # fusion emitters off: with them, XLA CPU code for MJX's kinematic tree scan slows down
    # exponentially with the chain's depth (the Panda's forward kinematics alone took 17 s a
    # call, 9 ms without), which is what made MJX compile and run so slowly here.
    env = dict(os.environ)
    set_cpu_flags(env)
    proc = subprocess.run([sys.executable, "-c", _MJX_VS_C], env=env, capture_output=True, text=True,
                          timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.split("RESULT", 1)[1])
    assert out["c"]["reached"] and out["mjx"]["reached"]
    # float32 MJX vs float64 C through contact-rich dynamics (measured: TCP 1e-6 m apart, wrist
    # force 0.09 N apart on a 3 N drag): TCP within 0.1 mm, wrist force within 0.3 N
    np.testing.assert_allclose(out["mjx"]["tcp"], out["c"]["tcp"], atol=1e-4)
    np.testing.assert_allclose(out["mjx"]["forces"], out["c"]["forces"], atol=0.3)
    drag = np.linalg.norm(np.asarray(out["c"]["forces"])[0, 3:], axis=-1)
    assert drag.min() > 1.0  # the guide drags the cable: a real signal, not two zero series
