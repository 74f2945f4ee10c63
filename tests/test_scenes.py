"""Scene tests: the UR5e include against the published DH table, tools, installation scene."""

import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjxassembly import SCENES_DIR

# Universal Robots' published UR5e DH table: (a [m], d [m], alpha [rad]) per joint.
UR5E_DH = (
    (0.0, 0.1625, np.pi / 2),
    (-0.425, 0.0, 0.0),
    (-0.3922, 0.0, 0.0),
    (0.0, 0.1333, np.pi / 2),
    (0.0, 0.0997, -np.pi / 2),
    (0.0, 0.0996, 0.0),
)
UR5E_JOINTS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")


def dh_fk(q):
    """Flange pose (4x4) in the DH base frame: prod_i Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)."""
    pose = np.eye(4)
    for qi, (a, d, alpha) in zip(q, UR5E_DH):
        cq, sq, ca, sa = np.cos(qi), np.sin(qi), np.cos(alpha), np.sin(alpha)
        pose = pose @ np.array([
            [cq, -sq * ca, sq * sa, a * cq],
            [sq, cq * ca, -cq * sa, a * sq],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ])
    return pose


@pytest.fixture(scope="module")
def ur5e():
    return mujoco.MjModel.from_xml_path(str(SCENES_DIR / "ur5e.xml"))


def test_ur5e_zero_pose_matches_dh_by_hand(ur5e):
    data = mujoco.MjData(ur5e)
    mujoco.mj_forward(ur5e, data)
    # q = 0: x = a2 + a3 = -0.425 - 0.3922 = -0.8172; y = -(d4 + d6) = -(0.1333 + 0.0996)
    # = -0.2329; z = d1 - d5 = 0.1625 - 0.0997 = 0.0628.
    np.testing.assert_allclose(data.site("flange").xpos, [-0.8172, -0.2329, 0.0628], atol=1e-12)


def test_ur5e_flange_equals_dh_fk_at_random_q(ur5e):
    rng = np.random.default_rng(0)
    data = mujoco.MjData(ur5e)
    qadr = [ur5e.joint(name).qposadr[0] for name in UR5E_JOINTS]
    lo, hi = ur5e.jnt_range[[ur5e.joint(n).id for n in UR5E_JOINTS]].T
    for _ in range(50):
        q = rng.uniform(lo, hi)
        data.qpos[qadr] = q
        mujoco.mj_kinematics(ur5e, data)
        expected = dh_fk(q)
        np.testing.assert_allclose(data.site("flange").xpos, expected[:3, 3], atol=1e-12)
        np.testing.assert_allclose(data.site("flange").xmat.reshape(3, 3), expected[:3, :3],
                                   atol=1e-12)


def test_ur5e_limits_masses_and_torques(ur5e):
    two_pi = 2 * np.pi
    expected_range = [two_pi, two_pi, np.pi, two_pi, two_pi, two_pi]
    for name, limit in zip(UR5E_JOINTS, expected_range):
        np.testing.assert_allclose(ur5e.joint(name).range, [-limit, limit])
    masses = [ur5e.body(n).mass[0] for n in ("shoulder_link", "upper_arm_link", "forearm_link",
                                            "wrist_1_link", "wrist_2_link", "wrist_3_link")]
    np.testing.assert_allclose(masses, [3.761, 8.058, 2.846, 1.37, 1.3, 0.365])
    for name, torque in zip(UR5E_JOINTS, [150, 150, 150, 28, 28, 28]):
        actuator = ur5e.actuator(name)
        assert actuator.trntype == mujoco.mjtTrn.mjTRN_JOINT
        assert ur5e.joint(actuator.trnid[0]).name == name
        np.testing.assert_allclose(actuator.forcerange, [-torque, torque])
        assert actuator.biastype == mujoco.mjtBias.mjBIAS_AFFINE  # position servo


def test_ur5e_inertia_is_published_mass_as_cylinder(ur5e):
    # Link 2, r 0.054, L 0.425, m 8.058: axial 8.058 * 0.054^2 / 2 = 0.0117486;
    # transverse 8.058 * (3 * 0.054^2 + 0.425^2) / 12 = 8.058 * 0.189373 / 12 = 0.127164.
    np.testing.assert_allclose(sorted(ur5e.body("upper_arm_link").inertia),
                               [0.0117486, 0.127164, 0.127164], rtol=1e-5)
    # Centre of mass of link 2 in the world at q = 0: DH frame 2 is at x = -0.425 (z = d1),
    # the published CoM (0.2125, 0, 0.11336) there is at (-0.2125, -0.11336, 0.1625) since
    # y2 = z_world and z2 = -y_world at q = 0 (alpha_1 = pi/2).
    data = mujoco.MjData(ur5e)
    mujoco.mj_forward(ur5e, data)
    np.testing.assert_allclose(data.body("upper_arm_link").xipos, [-0.2125, -0.11336, 0.1625],
                               atol=1e-12)


@pytest.mark.parametrize("name", ["ur5e", "suction_tool", "screwdriver"])
def test_include_loads_in_mujoco_and_mjx_with_primitive_collision_geoms(name):
    model = mujoco.MjModel.from_xml_path(str(SCENES_DIR / f"{name}.xml"))
    mjx.put_model(model)
    colliding = (model.geom_contype | model.geom_conaffinity) != 0
    allowed = {mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_SPHERE,
               mujoco.mjtGeom.mjGEOM_BOX}
    assert colliding.any()
    assert {mujoco.mjtGeom(t) for t in model.geom_type[colliding]} <= allowed


def test_tool_sites_on_axis():
    suction = mujoco.MjModel.from_xml_path(str(SCENES_DIR / "suction_tool.xml"))
    driver = mujoco.MjModel.from_xml_path(str(SCENES_DIR / "screwdriver.xml"))
    # Cup capsule fromto z 0.125..0.130, r 0.020: its face is at 0.130 + 0.020 = 0.150.
    np.testing.assert_allclose(suction.site("tool").pos, [0, 0, 0.150])
    cup = suction.geom("cup")
    np.testing.assert_allclose(cup.pos[2] + cup.size[1] + cup.size[0], 0.150)
    # Bit capsule fromto z 0.237..0.277, r 0.004: tip at 0.277 + 0.004 = 0.281.
    bit = driver.geom("bit")
    np.testing.assert_allclose(driver.site("tip").pos, [0, 0, bit.pos[2] + bit.size[1] + bit.size[0]])
    np.testing.assert_allclose(driver.site("tip").pos, [0, 0, 0.281])


# --------------------------------------------------------------------------------------------
# The installation station (mjxassembly.scene).

from mjxassembly import scene, window  # noqa: E402

_CAPSULE, _SPHERE, _BOX = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE),
                           int(mujoco.mjtGeom.mjGEOM_BOX))
# Geom-type pairs with an MJX (JAX) collision function among the primitives we use; MJX has
# none for cylinder-box, for instance.
_ALLOWED_MJX_PAIRS = {frozenset(p) for p in [(_CAPSULE,), (_CAPSULE, _BOX), (_SPHERE, _BOX),
                                             (_SPHERE, _CAPSULE), (_SPHERE,)]}


def _group(name):
    for group, prefixes in scene.CONTACT_GROUPS.items():
        if name.startswith(prefixes):
            return group
    raise AssertionError(f"geom {name!r} in no contact group")


def _candidate_pairs(model):
    """Geom pairs that MuJoCo's contype/conaffinity and weld filters let through."""
    pairs = []
    weld = model.body_weldid[model.geom_bodyid]
    for g1 in range(model.ngeom):
        for g2 in range(g1 + 1, model.ngeom):
            if weld[g1] == weld[g2]:
                continue
            if (model.geom_contype[g1] & model.geom_conaffinity[g2]) or \
                    (model.geom_contype[g2] & model.geom_conaffinity[g1]):
                pairs.append((g1, g2))
    return pairs


@pytest.fixture(scope="module")
def station():
    return scene.load_installation()


@pytest.fixture(scope="module")
def station_500x700():
    return scene.load_installation(500, 700)


def test_committed_installation_xml_equals_generator_output():
    committed = (SCENES_DIR / "installation.xml").read_text()
    assert committed == scene.installation_xml(), (
        "scenes/installation.xml is stale: regenerate it with "
        "python -c \"from mjxassembly import scene; "
        "open('scenes/installation.xml', 'w').write(scene.installation_xml())\"")


def test_ur1_setback_moves_only_ur5e1(station):
    # installation_xml(ur1_setback=d): UR5e-1's whole arm d further along -x, nothing else moves.
    moved = scene.load_installation(ur1_setback=0.15)
    assert moved.nbody == station.nbody and moved.ngeom == station.ngeom
    d0, d1 = mujoco.MjData(station), mujoco.MjData(moved)
    for m, d in ((station, d0), (moved, d1)):
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_forward(m, d)
    names = [mujoco.mj_id2name(station, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(station.nbody)]
    ur1 = np.array([n.startswith("ur1_") for n in names])
    assert ur1.sum() >= 7  # base, six links (and the tool)
    np.testing.assert_allclose(d1.xpos[ur1] - d0.xpos[ur1], np.tile([-0.15, 0, 0], (ur1.sum(), 1)),
                               atol=1e-9)
    np.testing.assert_allclose(d1.xpos[~ur1], d0.xpos[~ur1], atol=1e-12)
    assert "ur1_setback=0.15" in scene.installation_xml(ur1_setback=0.15)
    assert "ur1_setback" not in scene.installation_xml()


def test_installation_loads_in_mujoco_and_mjx(station):
    mjx.put_model(station)
    from_file = mujoco.MjModel.from_xml_path(str(SCENES_DIR / "installation.xml"))
    assert (from_file.ngeom, from_file.nsite, from_file.nu) == (station.ngeom, station.nsite,
                                                                 station.nu)
    assert station.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert station.opt.timestep == 0.002
    assert station.opt.iterations == 4 and station.opt.ls_iterations == 8


def test_installation_names_follow_the_shared_contract(station):
    for prefix in ("ur1_", "ur2_"):
        for name in UR5E_JOINTS:
            joint = station.joint(prefix + name)
            actuator = station.actuator(prefix + name)
            assert station.joint(actuator.trnid[0]).name == joint.name
            limit = np.pi if name == "elbow" else 2 * np.pi
            np.testing.assert_allclose(joint.range, [-limit, limit])
        for i in range(1, 7):
            station.site(f"{prefix}j{i}")
    for name in ("ur1_tool", "ur2_tip", "ur2_plate"):
        station.site(name)
    assert station.geom("ur1_cup").type == mujoco.mjtGeom.mjGEOM_CAPSULE
    ids = scene.InstallationIds.from_model(station)
    assert ids.connectors.shape == (3, scene.N_CONNECTORS)
    assert [len(s) for s in ids.screws] == [1, 3, 6]
    for name in window.HARDWARE:
        body = station.body(name)
        assert station.body_mocapid[body.id] >= 0, f"{name} must be a mocap body"


def test_station_flanges_equal_dh_fk_from_the_bases(station):
    # UR5e-1's DH base is turned by pi about z at (-0.5, 0, 0); UR5e-2's is unturned at
    # (+0.5, 0, 0): both point at each other at q = 0.
    turn = np.diag([-1.0, -1.0, 1.0])
    rng = np.random.default_rng(1)
    data = mujoco.MjData(station)
    ids = scene.InstallationIds.from_model(station)
    for _ in range(10):
        q1, q2 = rng.uniform(-np.pi, np.pi, 6), rng.uniform(-np.pi, np.pi, 6)
        data.qpos[ids.ur1_qpos], data.qpos[ids.ur2_qpos] = q1, q2
        mujoco.mj_kinematics(station, data)
        for prefix, q, rot, origin in (("ur1_", q1, turn, [-0.5, 0, 0]),
                                       ("ur2_", q2, np.eye(3), [0.5, 0, 0])):
            pose = dh_fk(q)
            np.testing.assert_allclose(data.site(prefix + "flange").xpos,
                                       rot @ pose[:3, 3] + origin, atol=1e-12)
            np.testing.assert_allclose(data.site(prefix + "flange").xmat.reshape(3, 3),
                                       rot @ pose[:3, :3], atol=1e-12)


def test_only_arm_arm_arm_obstacle_pairs_are_tested_and_mjx_has_them(station):
    pairs = _candidate_pairs(station)
    groups = {tuple(sorted((_group(station.geom(a).name), _group(station.geom(b).name))))
              for a, b in pairs}
    obstacles = ("frame", "ramp", "hinge_track", "operator", "storage")
    expected = {("ur1", "ur2")} | {tuple(sorted((arm, o))) for arm in ("ur1", "ur2")
                                   for o in obstacles}
    assert groups == expected
    types = {frozenset((int(station.geom_type[a]), int(station.geom_type[b]))) for a, b in pairs}
    assert types <= _ALLOWED_MJX_PAIRS
    # Bases and shoulders meet only the other arm's wrist and tool.
    for a, b in pairs:
        names = {station.geom(a).name, station.geom(b).name}
        for name in names:
            if name[4:] in ("base", "shoulder", "shoulder_lift_housing"):
                (other,) = names - {name}
                assert other[:4] != name[:4] and other[4:] in (
                    "wrist_1", "wrist_2", "wrist_3", "tool_body", "cup", "driver_plate_col",
                    "driver_body", "extension", "bit"), (name, other)


def test_each_hardware_has_29_connectors_on_its_surface_with_outward_z(station):
    data = mujoco.MjData(station)
    mujoco.mj_forward(station, data)
    layout = scene.station_layout()
    for name, hw in layout.hardware.items():
        sites = [i for i in range(station.nsite) if station.site(i).name.startswith(f"{name}_c")]
        assert len(sites) == 29
        assert len(hw.connectors) == 29
        for site in sites:
            local = station.site_pos[site]
            normal = data.site_xmat[site].reshape(3, 3)[:, 2]
            body_rot = data.xmat[station.body(name).id].reshape(3, 3)
            n_local = body_rot.T @ normal
            inside = [np.all(np.abs(local - np.array(b.pos)) <= np.array(b.half_size) + 1e-9)
                      for b in hw.boxes]
            assert any(inside), f"{station.site(site).name} is not on {name}"
            out = local + 1e-4 * n_local
            assert not any(np.all(np.abs(out - np.array(b.pos)) < np.array(b.half_size))
                           for b in hw.boxes), f"+z of {station.site(site).name} points inwards"
            assert n_local[2] > -1e-9, "no connector on a mounting (bottom) face"


def _screw_world(model, name):
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    n = sum(1 for i in range(model.nsite) if model.site(i).name.startswith(f"{name}_s"))
    return np.array([data.site(f"{name}_s{i}").xpos for i in range(n)]), data


def test_screw_sites_sit_where_the_window_layout_says(station):
    # Sill inner face at z = 0.06; sill frame x from the hinge-side jamb at y = -0.425 + 0.06
    # = -0.365; sill frame y (depth) from the exterior face at x = +0.035.
    ramp, data = _screw_world(station, "ramp")
    # Ramp: y = -0.365 + 0.6284 = 0.2634; x = 0.035 - 0.017 = 0.018; z = 0.06 + 0.016 = 0.076.
    np.testing.assert_allclose(ramp, [[0.018, 0.2634, 0.076]], atol=1e-12)
    track, _ = _screw_world(station, "hinge_track")
    # y = -0.365 + (0.0318, 0.1334, 0.2445); z = 0.06 + 0.004 strip.
    np.testing.assert_allclose(track, [[0.018, -0.3332, 0.064], [0.018, -0.2316, 0.064],
                                       [0.018, -0.1205, 0.064]], atol=1e-12)
    operator, _ = _screw_world(station, "operator")
    # y = -0.365 + 0.216 = -0.149 ...; x = 0.035 - 0.0434 = -0.0084; z = 0.06 + 0.008 plate.
    np.testing.assert_allclose(operator[0], [-0.0084, -0.149, 0.068], atol=1e-12)
    np.testing.assert_allclose(operator[-1], [-0.0084, -0.041, 0.068], atol=1e-12)
    for site in range(station.nsite):
        if "_s" in station.site(site).name and station.site(site).name[:2] != "ur":
            np.testing.assert_allclose(data.site_xmat[site].reshape(3, 3)[:, 2], [0, 0, 1],
                                       atol=1e-12)


def test_another_window_size_moves_frame_and_hardware(station_500x700):
    model = station_500x700
    ramp, data = _screw_world(model, "ramp")
    # Inner length 380: ramp at 380 - 101.6 = 278.4 mm -> y = -0.25 + 0.06 + 0.2784 = 0.0884.
    np.testing.assert_allclose(ramp, [[0.018, 0.0884, 0.076]], atol=1e-12)
    track, _ = _screw_world(model, "hinge_track")
    np.testing.assert_allclose(track[0], [0.018, -0.1582, 0.064], atol=1e-12)
    operator, _ = _screw_world(model, "operator")
    # Single arm operator: s1 = 151 -> y = -0.19 + 0.151 = -0.039; D_sy 24.7 ->
    # x = 0.035 - (0.070 - 0.0247) = -0.0103.
    assert len(operator) == 6
    np.testing.assert_allclose(operator[0], [-0.0103, -0.039, 0.068], atol=1e-12)
    # Frame: head centre at 0.7 - 0.03 = 0.67, jambs at +-(0.25 - 0.03) = +-0.22.
    np.testing.assert_allclose(data.geom("frame_head").xpos, [0, 0, 0.67], atol=1e-12)
    np.testing.assert_allclose(data.geom("frame_jamb_lock").xpos, [0, 0.22, 0.35], atol=1e-12)
    np.testing.assert_allclose(model.geom("frame_sill").size, [0.035, 0.25, 0.03])


@pytest.mark.parametrize("size", [(850, 600), (500, 700)])
def test_home_keyframe_has_no_contacts(size, station, station_500x700):
    model = station if size == (850, 600) else station_500x700
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    assert data.ncon == 0, [(model.geom(c.geom1).name, model.geom(c.geom2).name)
                            for c in data.contact[:data.ncon]]
    # The home pose holds: 1 s of servoing to the keyframe's ctrl keeps it within 1e-6 rad.
    q_home = data.qpos.copy()
    for _ in range(500):
        mujoco.mj_step(model, data)
    np.testing.assert_allclose(data.qpos, q_home, atol=1e-6)
    assert data.ncon == 0


def test_hardware_contacts_are_detected_but_do_not_move_it(station):
    data = mujoco.MjData(station)
    mujoco.mj_resetDataKeyframe(station, data, station.key("home").id)
    mujoco.mj_forward(station, data)
    ids = scene.InstallationIds.from_model(station)
    # Put the ramp block's centre 5 mm inside the cup face.
    cup_face = data.site_xpos[ids.ur1_tool].copy()
    mocap = ids.hardware_mocap[0]
    data.mocap_pos[mocap] = cup_face - np.array([0, 0, scene.RAMP_SIZE[2] / 2 + 0.003])
    mujoco.mj_forward(station, data)
    touching = {(station.geom(c.geom1).name, station.geom(c.geom2).name)
                for c in data.contact[:data.ncon]}
    assert ("ur1_cup", "ramp_block") in touching or ("ramp_block", "ur1_cup") in touching
    before = data.mocap_pos[mocap].copy()
    for _ in range(50):
        mujoco.mj_step(station, data)
    np.testing.assert_array_equal(data.mocap_pos[mocap], before)
    np.testing.assert_allclose(data.xpos[station.body("ramp").id], before)


@pytest.mark.parametrize("kwargs, match", [
    (dict(width_mm=350), "beyond the sill's inner face"),
    (dict(width_mm=500, hinge="13in_standard"), "the ramp and the hinge_track overlap"),
    (dict(width_mm=1000), "350-950 mm"),
    (dict(hinge="9in"), "allowed: 10in_standard, 13in_standard, 10in_egress"),
    (dict(ur1_setback=0.25), "ur1_setback must lie in 0-0.2 m"),
    (dict(ur1_setback=-0.05), "ur1_setback must lie in 0-0.2 m"),
    (dict(ur1_setback=float("nan")), "ur1_setback must lie in 0-0.2 m"),
])
def test_installation_rejects_windows_it_cannot_build(kwargs, match):
    with pytest.raises(ValueError, match=match):
        scene.installation_xml(**kwargs)


# Reachability (thesis 3.3.1: both end-effectors reach all hardware with the bases 1 m apart).

def _ik(model, data, qadr, dadr, site, target_pos, target_axis, starts, max_tilt=0.0,
        iters=300):
    """Damped least squares on position and tool axis (within max_tilt rad of target_axis).

    Returns the smallest (position error [m], axis angle [rad]) over the starts.
    """
    lo, hi = model.jnt_range[model.dof_jntid[dadr]].T
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    best = (np.inf, np.inf)
    for q in starts:
        q = q.copy()
        for _ in range(iters):
            data.qpos[qadr] = q
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            axis = data.site_xmat[site].reshape(3, 3)[:, 2]
            angle = np.arccos(np.clip(axis @ target_axis, -1.0, 1.0))
            cross = np.cross(axis, target_axis)
            rot_err = (cross / max(np.linalg.norm(cross), 1e-12) * (angle - max_tilt)
                       if angle > max_tilt else np.zeros(3))
            err = np.concatenate([target_pos - data.site_xpos[site], rot_err])
            pos_err = np.linalg.norm(err[:3])
            if pos_err < 1e-4 and angle <= max_tilt + 1e-3:
                return pos_err, angle
            mujoco.mj_jacSite(model, data, jacp, jacr, site)
            jac = np.concatenate([jacp[:, dadr], jacr[:, dadr]])
            dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
            dq *= min(1.0, 0.3 / max(np.linalg.norm(dq), 1e-12))
            q = np.clip(q + dq, lo, hi)
        if pos_err + max(angle - max_tilt, 0.0) < best[0] + max(best[1] - max_tilt, 0.0):
            best = (pos_err, angle)
    return best


def test_both_tools_reach_every_screw_and_connector_of_the_850x600_window(station):
    model = station
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    ids = scene.InstallationIds.from_model(model)
    rng = np.random.default_rng(0)
    failures = []
    for arm, site, qadr, dadr in (("ur1", ids.ur1_tool, ids.ur1_qpos, ids.ur1_dof),
                                  ("ur2", ids.ur2_tip, ids.ur2_qpos, ids.ur2_dof)):
        home = data.qpos[qadr].copy()
        starts = [home] + [home + rng.normal(0.0, 0.8, 6) for _ in range(5)]
        work = mujoco.MjData(model)
        work.qpos[:] = data.qpos
        for h in range(len(window.HARDWARE)):
            targets = [(s, 0.0) for s in ids.screws[h]]
            # The cup must meet a connector straight on; the bit only needs to come from
            # outside the surface, within 45 degrees of its normal (module docstring).
            tilt = 0.0 if arm == "ur1" else np.radians(45.0)
            connectors = ids.connectors[h]
            if arm == "ur2":
                # Except the operator's room-side faces (housing and boss, x = -0.0084 - 0.100
                # = -0.1084, 73 mm beyond the sill's room-side face at -0.035, normals at
                # UR5e-1): the bit would point back at its own base from 0.6 m away.
                connectors = [s for s in connectors
                              if not (data.site_xpos[s][0] < -0.1
                                      and data.site_xmat[s].reshape(3, 3)[0, 2] < -0.5)]
                if h == window.HARDWARE.index("operator"):
                    assert len(connectors) == 29 - 6
            targets += [(s, tilt) for s in connectors]
            for target, max_tilt in targets:
                normal = data.site_xmat[target].reshape(3, 3)[:, 2]
                pos_err, angle = _ik(model, work, qadr, dadr, site, data.site_xpos[target],
                                     -normal, starts, max_tilt)
                if pos_err > 1e-3 or angle > max_tilt + np.radians(0.5):
                    failures.append((arm, model.site(target).name, pos_err, np.degrees(angle)))
    assert not failures


# The default curriculum's initial states (envs.installation's rejection sampler, C engine).

@pytest.fixture(scope="module")
def installation_env():
    from mjxassembly.envs.installation import InstallationConfig, InstallationEnv

    return InstallationEnv(InstallationConfig(engine="c"))


@pytest.mark.parametrize("hardware", list(window.HARDWARE))
def test_default_curriculum_initial_states_are_found_for_each_hardware(installation_env,
                                                                       hardware):
    import jax
    import jax.numpy as jnp

    from mjxassembly.envs import installation_task as task

    # The first sub-curricula, restricted to one hardware. Before the slim screwdriver and the
    # operator's stem boss, UR5e-2 at operator screw 2 or 3 put its 30 mm driver 43 mm from the
    # cup on the housing top: every operator draw was rejected (8 of 8).
    vec = np.asarray(task.default_curriculum(), np.float32).copy()
    weights = np.zeros(len(window.HARDWARE), np.float32)
    weights[window.HARDWARE.index(hardware)] = 1.0
    vec[task.curriculum_slice(None, "hardware_weights")] = weights
    n = 8
    candidates = jax.vmap(installation_env._candidate, (0, None))
    starts, valid = candidates(jax.random.split(jax.random.PRNGKey(0), n), jnp.asarray(vec))
    assert np.all(np.asarray(starts.episode.hardware) == window.HARDWARE.index(hardware))
    # At most one of the 8 draws rejected (measured: 0 of 64 per hardware; at a true
    # rejection rate of 2 %, two or more in 8 happen 1 % of the time).
    assert np.asarray(valid).sum() >= n - 1, np.asarray(valid)
