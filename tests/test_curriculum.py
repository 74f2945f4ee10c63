"""CGRLS curriculum (thesis Sec. 3.6): shipped data, readings, rules, in-jit sampling,
advancement, the stall rule, task mixing and the SAC hook. Pure JAX, no scene.

Expected values are worked out by hand in the comments.
"""

import copy
import math

import jax
import jax.numpy as jnp
import flax.struct
import numpy as np
import pytest

from mjxassembly import curriculum as C
from mjxassembly.envs import installation_task as task

DEG = math.pi / 180

_choose = jax.jit(C.choose, static_argnums=3)
_sample = jax.jit(C.sample, static_argnums=3)
_record = jax.jit(C.record)
_assign = jax.jit(C.assign, static_argnums=4)


@pytest.fixture(scope="module")
def task1():
    return C.load("task1")


@pytest.fixture(scope="module")
def task2():
    return C.load("task2")


def sub_of(cur, label):
    q, k = cur.sub(label)
    return cur.parameters[q][1].subs[k]


def stage_subs(cur, name):
    return cur.stages[cur.stage_index(name)].subs


# ---------------------------------------------------------------------------------------------
# shipped data and readings


def test_load_gives_the_thesis_stage_counts(task1, task2):
    assert len(task1.stages) == 8 and [s.name for s in task1.stages] == [str(i) for i in range(1, 9)]
    assert len(task2.stages) == 11
    assert task1.hardware == ("ramp",)
    assert task2.hardware == ("hinge_track", "operator", "ramp")
    # Table 3-4: 7 parameters; Table 3-6: 7 (hinge track) + 9 (operator) + 7 (ramp)
    assert len(task1.parameters) == 7 and len(task2.parameters) == 23
    with pytest.raises(ValueError, match="unknown curriculum"):
        C.load("task3")


def test_task1_readings_of_garbled_cells(task1):
    # C13 = [0, 0.01, 0.02,, 0.1]: 0.1 / 0.01 + 1 = 11 values
    assert sub_of(task1, "C13").values == tuple((round(0.01 * k, 9),) for k in range(11))
    # C22 = [-0.02, -0.01,, 0.04]: (0.04 + 0.02) / 0.01 + 1 = 7 values from -0.02
    assert [v[0] for v in sub_of(task1, "C22").values] == [-0.02, -0.01, 0.0, 0.01, 0.02, 0.03, 0.04]
    # printed C_{132} in the C3 column is C32 = [-0.03..0.03]
    assert [v[0] for v in sub_of(task1, "C32").values] == [-0.03, -0.02, -0.01, 0.0, 0.01, 0.02, 0.03]
    # the second row printed C_42 is C43 = [-30..30] deg, in rad: -30 deg = -0.523598776
    c43 = sub_of(task1, "C43")
    assert len(c43.values) == 7 and c43.values[0][0] == pytest.approx(-30 * DEG, abs=1e-9)
    # printed C_44 = range(-90, 90) deg is C45; printed C_53 = range(0, 90) deg is C54
    assert sub_of(task1, "C45").kind == "range"
    assert sub_of(task1, "C45").lo[0] == pytest.approx(-math.pi / 2) and sub_of(task1, "C45").hi[0] == pytest.approx(math.pi / 2)
    assert (sub_of(task1, "C54").lo[0], sub_of(task1, "C54").hi[0]) == pytest.approx((0.0, math.pi / 2))
    # C62 = [-0.2, -0.1,, 0.02] read as -0.2..0.2 step 0.1
    assert [v[0] for v in sub_of(task1, "C62").values] == [-0.2, -0.1, 0.0, 0.1, 0.2]
    # C72: move from offset [X, Y, Z] = [-0.1, 0, 0.2], Z mirrored away from the lock jamb:
    # (ur2_moves, ur2_x, ur2_y, ur2_z)
    q, _ = task1.sub("C72")
    assert task1.parameters[q][1].fields == ("ur2_moves", "ur2_x", "ur2_y", "ur2_z")
    assert sub_of(task1, "C72").values == ((1.0, -0.1, 0.0, -0.2),)
    # stage 3 prints "C13, C22, C4-11, ...": C4-11 = C32
    assert stage_subs(task1, "3") == ("C13", "C22", "C32", "C41", "C51", "C62", "C71")
    # stage 8 as printed, with the renumbered rows: C44 = [-60..60] deg, C53 = [0..50] deg
    assert stage_subs(task1, "8") == ("C15", "C24", "C34", "C44", "C53", "C63", "C72")
    assert sub_of(task1, "C44").values[-1][0] == pytest.approx(60 * DEG)


def test_task2_readings_of_garbled_cells(task2):
    # C_{4-111} = C321 (ramp Y, first) = 0; C_{34-11} = C332 = [-0.03..0.03]; C_{24-11} = C232
    assert sub_of(task2, "C321").values == ((0.0,),)
    assert len(sub_of(task2, "C332").values) == 7 and len(sub_of(task2, "C232").values) == 7
    # C27's fourth row printed C_282 = range(-0.03, 0.03) is C274
    assert (sub_of(task2, "C274").kind, sub_of(task2, "C274").lo, sub_of(task2, "C274").hi) == ("range", (-0.03,), (0.03,))
    # C29: the first of two rows printed C_293 is C292, stay at offset [-0.1, 0.1, 0]
    assert sub_of(task2, "C292").values == ((0.0, -0.1, 0.1, 0.0),)
    # C293 stays (flag 0), C294 moves (flag 1), offsets [-0.1, range(0.05, 0.35), range(-0.1, 0.1)]
    assert sub_of(task2, "C293").lo == (0.0, -0.1, 0.05, -0.1) and sub_of(task2, "C293").hi == (0.0, -0.1, 0.35, 0.1)
    assert sub_of(task2, "C294").lo[0] == 1.0
    # screw pairs, 0-based: C161 = 3 -> (2, 2); C165 within triples: 2 x 3 x 3 = 18 pairs; C166: 36
    assert sub_of(task2, "C161").values == ((2.0, 2.0),)
    c165 = set(sub_of(task2, "C165").values)
    assert len(c165) == 18 and (0.0, 2.0) in c165 and (2.0, 3.0) not in c165
    assert len(sub_of(task2, "C166").values) == 36
    # the operator block's C28 sets the operator's hardware_z
    q, _ = task2.sub("C282")
    assert task2.parameters[q] [0] == 1 and task2.parameters[q][1].fields == ("hardware_z",)
    # stage 4 prints C291 between C292 and C293: read as C292; stage 11 C152/C252 -> C153/C253
    assert "C292" in stage_subs(task2, "4")
    assert {"C153", "C253", "C173", "C294"} <= set(stage_subs(task2, "11"))
    # the ramp enters at stage 6 with its first sub-curricula and stays to stage 11 (deviation)
    assert not any(s.startswith("C3") for s in stage_subs(task2, "5"))
    assert [s for s in stage_subs(task2, "6") if s.startswith("C3")] == ["C311", "C321", "C331", "C341", "C351", "C361", "C371"]
    assert [s for s in stage_subs(task2, "7") if s.startswith("C3")] == ["C312", "C321", "C332", "C341", "C351", "C361", "C371"]
    # ... and ends at Task 1's final stage
    assert [s for s in stage_subs(task2, "11") if s.startswith("C3")] == ["C315", "C324", "C334", "C344", "C353", "C363", "C372"]


def test_to_dict_round_trips(task1, task2):
    for cur in (task1, task2):
        assert C.from_dict(copy.deepcopy(cur.to_dict())) == cur


# ---------------------------------------------------------------------------------------------
# CGRLS rules


def test_rule_violations_of_the_shipped_data_are_exactly_the_acknowledged_ones(task1, task2):
    # Table 3-5: C7 (2 sub-curricula) completes at stage 5, C5 is first advanced at stage 6;
    # C4 stops at C44, C5 at C53
    assert {v.id for v in C.validate(task1)} == {"advance_before_complete:C7", "all_selected:C45", "all_selected:C54"}
    assert set(task1.acknowledged_violations) == {v.id for v in C.validate(task1)}
    assert {v.id for v in C.validate(task2)} == {
        "all_selected:C145", "all_selected:C154", "all_selected:C245", "all_selected:C254",
        "all_selected:C345", "all_selected:C354"}


def test_difficulty_of_task1_by_hand(task1):
    # normalised index k / (K - 1), K = 5, 4, 4, 5, 4, 3, 2 for C1..C7
    # stage 2: C12 1/4 + C62 1/2 = 0.75
    # stage 3: C13 2/4 + C22 1/3 + C32 1/3 + C62 1/2 = 1.6667
    # stage 5: C14 3/4 + C23 2/3 + C33 2/3 + C42 1/4 + C62 1/2 + C72 1 = 3.8333
    # stage 8: 1 + 1 + 1 + C44 3/4 + C53 2/3 + 1 + 1 = 6.4167
    d = C.difficulty(task1)
    np.testing.assert_allclose(d[[0, 1, 2, 4, 7]], [0, 0.75, 5 / 3, 23 / 6, 77 / 12], atol=1e-9)
    # largest step: stage 7 (C15, C24, C34, C63: 1/4 + 1/3 + 1/3 + 1/2 = 1.4167) over the mean
    # step 6.4167 / 7 = 0.9167: ratio 1.545 < 2
    steps = np.diff(d)
    assert steps.max() == pytest.approx(17 / 12) and steps.max() / steps.mean() == pytest.approx(1.5455, abs=1e-4)


def minimal_tree():
    """One top task (ramp), two parameters with three sub-curricula each, three stages."""
    return {
        "name": "mini",
        "top_tasks": [{
            "key": "C", "hardware": "ramp", "parameters": [
                {"key": "C1", "fields": ["tool_x"], "units": ["m"], "subs": [
                    {"label": "C11", "list": [0.03]}, {"label": "C12", "grid": [0, 0.03, 0.01]},
                    {"label": "C13", "range": [0, 0.3]}]},
                {"key": "C2", "fields": ["tool_rz"], "units": ["deg"], "subs": [
                    {"label": "C21", "list": [0]}, {"label": "C22", "list": [-10, 0, 10]},
                    {"label": "C23", "range": [-90, 90]}]},
            ]}],
        "stages": [{"name": "1", "subs": ["C11", "C21"]}, {"name": "2", "subs": ["C12", "C22"]},
                   {"name": "3", "subs": ["C13", "C23"]}],
    }


def test_minimal_tree_is_valid():
    cur = C.from_dict(minimal_tree())
    assert C.validate(cur) == ()
    assert sub_of(cur, "C23").lo == (pytest.approx(-math.pi / 2),)


def _mutate(path_value):
    d = minimal_tree()
    path, value = path_value
    target = d
    for k in path[:-1]:
        target = target[k]
    target[path[-1]] = value
    return d


P1 = ("top_tasks", 0, "parameters", 0)


@pytest.mark.parametrize("change, match", [
    ((("stages", 1, "subs"), ["C12", "C29"]), "unknown sub-curriculum 'C29'"),
    ((P1 + ("subs", 0, "list"), []), "non-empty list"),
    ((P1 + ("subs", 2, "range"), [0.3, 0.0]), "lo > hi"),
    ((("stages", 1, "subs"), ["C12"]), r"parameters \['C2'\] have no sub-curriculum"),
    ((("stages", 1, "subs"), ["C12", "C13", "C22"]), "parameter C1 appears twice"),
    ((P1 + ("subs", 1, "label"), "C11"), "duplicate sub-curriculum labels"),
    ((P1 + ("fields",), ["tool_w"]), "unknown field 'tool_w'"),
    ((P1 + ("units",), ["deg"]), "does not fit field 'tool_x'"),
    ((P1 + ("subs", 0, "list"), [0, 0.01, 0.03]), "not an arithmetic grid"),
    ((P1 + ("subs", 1, "grid"), [0, 0.025, 0.01]), "not a multiple"),
    ((P1 + ("subs", 2), {"label": "C13", "list": [1], "range": [0, 1]}), "exactly one of"),
    ((P1 + ("subs",), []), "non-empty 'subs'"),
    ((("top_tasks", 0, "hardware"), "window"), "unknown hardware"),
    ((("stages", 1, "name"), "two"), "stage names are numbers"),
    ((("stages",), []), "non-empty 'stages'"),
    ((P1 + ("subs", 2, "range"), [0, math.inf]), "finite"),
])
def test_invalid_trees_raise_clear_errors(change, match):
    with pytest.raises(C.CurriculumError, match=match):
        C.from_dict(_mutate(change))


def test_invalid_categorical_and_field_clashes():
    d = minimal_tree()
    d["top_tasks"][0]["parameters"][1]["fields"] = ["tool_x"]
    d["top_tasks"][0]["parameters"][1]["units"] = ["m"]
    with pytest.raises(C.CurriculumError, match="both set field tool_x"):
        C.from_dict(d)
    screws = {"key": "C3", "fields": ["initial_screw", "target_screw"], "units": ["index1", "index1"],
              "subs": [{"label": "C31", "list": [[7, 7]]}]}
    d = minimal_tree()
    d["top_tasks"][0]["parameters"].append(screws)
    with pytest.raises(C.CurriculumError, match="screw indices must be integers"):
        C.from_dict(d)
    screws["subs"] = [{"label": "C31", "range": [[1, 1], [2, 2]]}]
    with pytest.raises(C.CurriculumError, match="categorical"):
        C.from_dict(d)
    # pairs (1,2) and (2,1) only: none of same / any / within-triple
    screws["subs"] = [{"label": "C31", "list": [[1, 2], [2, 1]]}]
    with pytest.raises(C.CurriculumError, match="screw pairs are none of"):
        C.from_dict(d)


def test_rule_violations_are_errors_unless_acknowledged():
    d = minimal_tree()
    # C1 completes (C13) at stage 2 while C2 is first advanced at stage 3
    d["stages"] = [{"name": "1", "subs": ["C11", "C21"]}, {"name": "2", "subs": ["C13", "C21"]},
                   {"name": "3", "subs": ["C13", "C22"]}, {"name": "4", "subs": ["C13", "C23"]}]
    with pytest.raises(C.CurriculumError, match=r"unacknowledged violations \['advance_before_complete:C1', 'all_selected:C12', 'min_advanced:2', 'min_advanced:3', 'min_advanced:4'\]"):
        C.from_dict(d)
    cur = C.from_dict(d, check_rules=False)
    ids = [v.id for v in C.validate(cur)]
    d["acknowledged_violations"] = [{"id": i, "why": "test"} for i in ids]
    assert C.from_dict(d).acknowledged_violations == tuple(ids)
    d["acknowledged_violations"].append("harder:2")
    with pytest.raises(C.CurriculumError, match=r"acknowledgements matching nothing \['harder:2'\]"):
        C.from_dict(d)


def test_rules_monotone_starts_easiest_harder_even_steps():
    d = minimal_tree()
    d["stages"] = [{"name": "1", "subs": ["C12", "C21"]}, {"name": "2", "subs": ["C11", "C22"]},
                   {"name": "3", "subs": ["C13", "C23"]}]
    ids = {v.id for v in C.validate(C.from_dict(d, check_rules=False))}
    # stage 1 starts C1 at C12; C1 steps back at stage 2; stage 2 advances one parameter and its
    # difficulty 0.5 (C22) equals stage 1's 0.5 (C12): not harder
    assert {"starts_easiest:C1", "monotone:C1@2", "min_advanced:2", "harder:2"} <= ids
    # two steps, the first 1.99 x their mean (< 2, the default ratio); a ratio of 1.5 flags it
    d = minimal_tree()
    d["top_tasks"][0]["parameters"][0]["subs"] = [{"label": f"C1{k}", "list": [0.01 * k]} for k in range(1, 102)]
    d["top_tasks"][0]["parameters"][1]["subs"] = d["top_tasks"][0]["parameters"][1]["subs"][:2]
    d["stages"] = [{"name": "1", "subs": ["C11", "C21"]}, {"name": "2", "subs": ["C1100", "C22"]},
                   {"name": "3", "subs": ["C1101", "C22"]}]
    cur = C.from_dict(d, check_rules=False)
    # stage 2: 99/100 + 1 = 1.99; stage 3: 1 + 1 = 2.0 -> steps 1.99, 0.01, mean 1.0
    assert "even_steps:2" not in {v.id for v in C.validate(cur)}
    assert "even_steps:2" in {v.id for v in C.validate(cur, max_step_ratio=1.5)}


# ---------------------------------------------------------------------------------------------
# compiled tables and in-jit sampling


def _block_offset(field):
    return task.curriculum_slice(0, field).start - len(task.HARDWARE)


@jax.jit
def _env_draws(vectors, key):
    """The env's own sampler (as ``InstallationEnv._candidate``) on vectors [M, 144]:
    64 draws each of the 11 distribution fields [M, 64, 11], the screws [M, 64, 2], the move
    flag [M] and the hardware [M]."""

    def one(vec, k):
        hw = jnp.argmax(vec[:3])
        block = jax.lax.dynamic_slice(vec, (3 + hw * task._BLOCK_SIZE,), (task._BLOCK_SIZE,))
        triples = block[: 3 * len(task.DIST_FIELDS)].reshape(len(task.DIST_FIELDS), 3)

        def draw(kk):
            k1, k2 = jax.random.split(kk)
            vals = jax.vmap(task.sample_distribution)(jax.random.split(k1, len(task.DIST_FIELDS)), triples)
            o_i, o_t, o_m = (_block_offset(f) for f in ("initial_screws", "target_screws", "target_mode"))
            i, t = task.sample_screws(k2, block[o_i:o_i + 6], block[o_t:o_t + 6], block[o_m], 6)
            return vals, jnp.stack([i, t]).astype(jnp.float32)

        vals, screws = jax.vmap(draw)(jax.random.split(k, 64))
        return vals, screws, block[_block_offset("ur2_moves")], hw

    return jax.vmap(one)(vectors, jax.random.split(key, vectors.shape[0]))


def test_env_draws_from_every_stage_land_in_its_sub_curricula(task1, task2):
    pairs, vectors = [], []
    for cur in (task1, task2):
        tables = C.compile_tables(cur, C.CurriculumConfig())
        for s in range(len(cur.stages)):
            for t in range(len(cur.top_tasks)):
                if bool(tables.active[s, t]):
                    pairs.append((cur, s, t))
                    vectors.append(tables.vectors[s, t])
    # Task 1: 8 stages x 1 task; Task 2: stages 1-5 x 2 tasks + stages 6-11 x 3 = 28
    assert len(pairs) == 8 + 28
    vals, screws, moves, hw = jax.device_get(_env_draws(jnp.stack(vectors), jax.random.PRNGKey(3)))
    dist = {f: j for j, f in enumerate(task.DIST_FIELDS)}
    for m, (cur, s, t) in enumerate(pairs):
        top = cur.top_tasks[t]
        assert task.HARDWARE[hw[m]] == top.hardware
        chosen = set(cur.stages[s].subs)
        for p in top.parameters:
            sub = next(x for x in p.subs if x.label in chosen)
            cols = []
            for f in p.fields:
                if f in dist:
                    cols.append(vals[m, :, dist[f]])
                elif f == "ur2_moves":
                    cols.append(np.full(64, moves[m]))
                else:
                    cols.append(screws[m, :, C._SCREW_FIELDS.index(f)])
            got = np.stack(cols, axis=1)
            if sub.kind == "list":
                # lists: only listed values (and, over 64 draws, more than one of a long list)
                allowed = np.asarray(sub.values)
                hit = np.all(np.abs(got[:, None, :] - allowed[None]) < 1e-6, axis=2).any(axis=1)
                assert hit.all(), (cur.name, cur.stages[s].name, sub.label, got[~hit][:3])
                if len(allowed) >= 7:
                    assert len(np.unique(got.round(6), axis=0)) > 1, sub.label
            else:
                assert np.all(got >= np.asarray(sub.lo) - 1e-6) and np.all(got <= np.asarray(sub.hi) + 1e-6), (sub.label,)


def test_sample_in_jit_gives_the_current_stage_vectors(task1):
    cfg = C.CurriculumConfig(replay_fraction=0.0, window=10)
    tables = C.compile_tables(task1, cfg)
    state = C.init_state(tables, cfg, 4).replace(stage=jnp.asarray(3, jnp.int32))
    params = _sample(tables, state, jax.random.PRNGKey(0), 16)
    assert params.shape == (16, task.CURRICULUM_SIZE)
    np.testing.assert_array_equal(params, np.broadcast_to(tables.vectors[3, 0], (16, task.CURRICULUM_SIZE)))
    # ramp weight one-hot; stage 4 = C14: tool_x grid (0, 0.2, 0.01)
    np.testing.assert_array_equal(params[0, :3], [1, 0, 0])
    np.testing.assert_allclose(params[0, task.curriculum_slice("ramp", "tool_x")], [0, 0.2, 0.01], atol=1e-7)


def test_a_task_entering_late_explores_until_its_first_successes_or_an_episode_bound(task1, task2):
    # Task 2: the ramp (top task 2) enters at stage 6, after the hinge track and operator; its
    # envs act at random until it has new_task_explore successes. Task 1's only task is in
    # the first stage: never.
    cfg = C.CurriculumConfig(new_task_explore=3)
    tables = C.compile_tables(task2, cfg)
    ramp = task2.hardware.index("ramp")
    state = C.init_state(tables, cfg, 4).replace(
        env_task=jnp.asarray([0, 1, ramp, ramp], jnp.int32),
        task_successes=jnp.asarray([50, 40, 0], jnp.int32))
    np.testing.assert_array_equal(C.explore_mask(tables, state, 3), [False, False, True, True])
    np.testing.assert_array_equal(
        C.explore_mask(tables, state.replace(task_successes=jnp.asarray([50, 40, 3], jnp.int32)), 3),
        [False, False, False, False])
    assert C.explore_mask(tables, state, 0) is None
    # new_task_explore_episodes: the ramp stops exploring after that many episodes without
    # its successes (random actions under the approach caps hardly ever reach it)
    tried = state.replace(task_episodes=jnp.asarray([900, 900, 40], jnp.int32))
    np.testing.assert_array_equal(C.explore_mask(tables, tried, 3, 41), [False, False, True, True])
    np.testing.assert_array_equal(C.explore_mask(tables, tried, 3, 40), [False, False, False, False])
    np.testing.assert_array_equal(C.explore_mask(tables, tried, 3, 0), [False, False, True, True])
    # the trainer's hook reads both from its config
    bounded = C.CurriculumConfig(new_task_explore=3, new_task_explore_episodes=40)
    hook = C.CurriculumHook(task2, bounded, 4)
    extra = hook.init(jax.random.PRNGKey(0))
    hooked = extra.replace(state=extra.state.replace(
        env_task=tried.env_task, task_successes=tried.task_successes, task_episodes=tried.task_episodes))
    np.testing.assert_array_equal(hook.explore(hooked), [False, False, False, False])
    t1 = C.compile_tables(task1, cfg)
    s1 = C.init_state(t1, cfg, 4)
    assert not np.any(np.asarray(C.explore_mask(t1, s1, 3)))
    with pytest.raises(ValueError, match="new_task_explore"):
        C.CurriculumConfig(new_task_explore=-1)
    with pytest.raises(ValueError, match="new_task_explore_episodes must be an int >= 0"):
        C.CurriculumConfig(new_task_explore_episodes=1.5)


def test_tables_keep_their_shapes_when_a_stage_is_inserted(task1):
    cfg = C.CurriculumConfig()
    before = C.compile_tables(task1, cfg)
    after = C.compile_tables(C.insert_intermediate(task1, 2), cfg, max_stages=len(task1.stages) + cfg.spare_stages)
    assert jax.tree.map(lambda a, b: a.shape == b.shape and a.dtype == b.dtype, before, after) == jax.tree.map(lambda _: True, before)
    assert int(after.n_stages) == 9 and float(after.stage_numbers[2]) == 2.5


# ---------------------------------------------------------------------------------------------
# advancement


def _run_stream(tables, state, done, success, steps):
    """``steps`` env steps of a fixed done/success pattern; finished envs are reassigned."""
    stages = []
    for i in range(steps):
        state, _ = _record(tables, state, done, success)
        _, state = _assign(tables, state, jax.random.PRNGKey(i), done, True)
        stages.append(int(state.stage))
    return state, stages


def test_advance_when_the_window_success_rate_passes_the_threshold(task1):
    cfg = C.CurriculumConfig(window=10, success_threshold=0.9, replay_fraction=0.0)
    tables = C.compile_tables(task1, cfg)
    state = C.init_state(tables, cfg, 5)
    ones = jnp.ones(5, bool)
    # all 5 envs succeed every step: 5, 10 episodes -> the window (10) is full at step 2 with
    # rate 10/10 >= 0.9: advance; the new stage needs 2 more steps
    _, stages = _run_stream(tables, state, ones, ones, 5)
    assert stages == [0, 1, 1, 2, 2]


def test_no_advance_below_the_threshold_and_none_past_the_last_stage(task1):
    cfg = C.CurriculumConfig(window=10, success_threshold=0.9, replay_fraction=0.0)
    tables = C.compile_tables(task1, cfg)
    state = C.init_state(tables, cfg, 5)
    done = jnp.ones(5, bool)
    success = jnp.array([False, True, True, True, True])
    # 4 of 5 succeed: the last 10 episodes hold 8 successes, 0.8 < 0.9
    state, stages = _run_stream(tables, state, done, success, 6)
    assert stages == [0] * 6 and float(C.metrics(tables, state, ("ramp",))["success_rate"]) == pytest.approx(0.8)
    # at the threshold 0.8 the same stream advances once the window is full (step 2)
    cfg8 = C.CurriculumConfig(window=10, success_threshold=0.8, replay_fraction=0.0)
    tables8 = C.compile_tables(task1, cfg8)
    _, stages = _run_stream(tables8, C.init_state(tables8, cfg8, 5), done, success, 2)
    assert stages == [0, 1]
    last = C.init_state(tables, cfg, 5).replace(stage=jnp.asarray(7, jnp.int32))
    _, stages = _run_stream(tables, last, done, done, 4)
    assert stages == [7] * 4


def test_recent_success_reads_the_last_episodes_of_the_stage_only(task1):
    # the LR strategy's rate (CurriculumHook.lr_success): the newest n current-stage episodes
    cfg = C.CurriculumConfig(window=10, success_threshold=1.0, replay_fraction=0.0)
    tables = C.compile_tables(task1, cfg)
    state = C.init_state(tables, cfg, 5)
    done = jnp.ones(5, bool)
    state, _ = _record(tables, state, done, jnp.array([False, False, False, False, True]))
    rate, full = C.recent_success(state, 4)
    assert float(rate) == pytest.approx(0.25) and bool(full)  # 0, 0, 0, 1
    assert not bool(C.recent_success(state, 8)[1])  # 5 episodes so far
    # two more steps: 15 episodes through a ring of 10; the newest 4 are 1, 1, 0, 1
    state, _ = _record(tables, state, done, done)
    state, _ = _record(tables, state, done, jnp.array([True, True, True, False, True]))
    assert float(C.recent_success(state, 4)[0]) == pytest.approx(0.75)
    # a replayed episode (env 4, written last, playing an earlier stage) does not count: the
    # newest 4 of this stage are envs 3, 2, 1, 0 (0.25 if env 4's success were counted)
    state = state.replace(env_stage=state.env_stage.at[4].set(-1))
    state, _ = _record(tables, state, done, jnp.array([False, False, False, False, True]))
    assert float(C.recent_success(state, 4)[0]) == 0.0


def test_window_end_causes_are_logged_and_cleared_at_an_advance(task1):
    causes = {2: "collision", 3: "cup_crash"}
    cfg = C.CurriculumConfig(window=10, success_threshold=0.9, replay_fraction=0.0)
    tables = C.compile_tables(task1, cfg)
    state = C.init_state(tables, cfg, 5)
    done = jnp.ones(5, bool)
    success = jnp.array([True, True, True, False, False])
    cause = jnp.array([0, 0, 0, 2, 3], jnp.int32)
    state, _ = _record(tables, state, done, success, cause)
    m = C.metrics(tables, state, ("ramp",), causes)
    assert float(m["ended/collision"]) == pytest.approx(0.2) and float(m["ended/cup_crash"]) == pytest.approx(0.2)
    # 5 more, one collision: the window (10) is full with 2 collisions and 1 cup crash
    state, _ = _record(tables, state, done, jnp.array([True, True, True, True, False]),
                       jnp.array([0, 0, 0, 0, 2], jnp.int32))
    m = C.metrics(tables, state, ("ramp",), causes)
    assert float(m["ended/collision"]) == pytest.approx(0.2) and float(m["ended/cup_crash"]) == pytest.approx(0.1)
    # all succeed: the window passes 0.9 and the next stage starts with an empty window
    for _ in range(2):
        state, _ = _record(tables, state, done, done, jnp.zeros(5, jnp.int32))
    assert int(state.stage) == 1
    m = C.metrics(tables, state, ("ramp",), causes)
    assert float(m["ended/collision"]) == 0.0 and float(m["ended/cup_crash"]) == 0.0


def test_episodes_of_other_stages_do_not_count(task1):
    cfg = C.CurriculumConfig(window=10, replay_fraction=0.0)
    tables = C.compile_tables(task1, cfg)
    state = C.init_state(tables, cfg, 5).replace(
        stage=jnp.asarray(2, jnp.int32), env_stage=jnp.array([2, 1, 0, 2, 1], jnp.int32))
    state, _ = _record(tables, state, jnp.ones(5, bool), jnp.array([0, 1, 1, 1, 0]))
    # envs 1, 2, 4 replay / began before the advance: only envs 0 and 3 count; the stage's
    # first success is its 2nd episode (env 3)
    assert int(state.stage_episodes) == 2 and int(state.stage_successes) == 1 and int(state.episodes) == 5
    assert int(state.task_episodes[0]) == 5 and int(state.task_successes[0]) == 3 and int(state.first_success) == 2


def test_advancement_inside_a_scan(task1):
    cfg = C.CurriculumConfig(window=10, replay_fraction=0.0)
    tables = C.compile_tables(task1, cfg)
    state = C.init_state(tables, cfg, 5)
    ones = jnp.ones(5, bool)

    @jax.jit
    def run(state):
        def body(s, k):
            s, adv = C.record(tables, s, ones, ones)
            _, s = C.assign(tables, s, k, ones)
            return s, adv

        return jax.lax.scan(body, state, jax.random.split(jax.random.PRNGKey(0), 7))

    state, advanced = run(state)
    # as the host loop above: advances at steps 2 and 4, then every 2 steps
    np.testing.assert_array_equal(advanced, [0, 1, 0, 1, 0, 1, 0])
    assert int(state.stage) == 3 and int(state.stage_start_episode[1]) == 10 and int(state.stage_start_episode[2]) == 20


def test_deferred_assignment_for_self_resetting_envs(task1):
    cfg = C.CurriculumConfig(window=10, replay_fraction=0.0)
    tables = C.compile_tables(task1, cfg)
    state = C.init_state(tables, cfg, 5).replace(
        stage=jnp.asarray(3, jnp.int32), env_stage=jnp.full(5, 1, jnp.int32), pending_stage=jnp.full(5, 2, jnp.int32))
    _, state = _assign(tables, state, jax.random.PRNGKey(0), jnp.array([True, False, False, False, False]), False)
    # env 0's next episode was drawn from its pending vector (stage 2); its new vector (stage 3)
    # waits for the episode after; the others are untouched
    np.testing.assert_array_equal(state.env_stage, [2, 1, 1, 1, 1])
    np.testing.assert_array_equal(state.pending_stage, [3, 2, 2, 2, 2])


# ---------------------------------------------------------------------------------------------
# stall rule


def test_intermediate_stage_is_midway_for_lists(task1):
    new = C.insert_intermediate(task1, 2)
    assert [s.name for s in new.stages] == ["1", "2", "2.5", "3", "4", "5", "6", "7", "8"]
    subs = new.stages[2].subs
    assert subs == ("C12|C13", "C21|C22", "C31|C32", "C41", "C51", "C62", "C71")
    # C12 [0..0.03] -> C13 [0..0.1]: 7 new values, the ceil(7/2) = 4 nearest (0.04..0.07) join
    assert [v[0] for v in sub_of(new, "C12|C13").values] == [0.0, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07]
    # C21 [0] -> C22 [-0.02..0.04]: new at distances .02 .01 .01 .02 .03 .04; the 3rd nearest
    # is at 0.02, ties kept: -0.02, -0.01, 0.01, 0.02
    assert [v[0] for v in sub_of(new, "C21|C22").values] == [-0.02, -0.01, 0.0, 0.01, 0.02]
    # the new sub-curriculum sits between its neighbours in the parameter's list
    q, k = new.sub("C12|C13")
    assert [s.label for s in new.parameters[q][1].subs][1:4] == ["C12", "C12|C13", "C13"]


def test_intermediate_stage_is_midway_for_ranges(task1):
    new = C.insert_intermediate(task1, 6)
    subs = new.stages[6].subs
    # list -> range: bounds midway between the list's min/max and the range:
    # C14 [0, 0.2] -> C15 (0, 0.3): (0, 0.25); C23 [0, 0.16] -> C24 (0, 0.3): (0, 0.23);
    # C33 [-0.08, 0.08] -> C34 (-0.15, 0.15): (-0.115, 0.115); C62 [-0.2, 0.2] -> C63: C63 itself
    assert subs == ("C14|C15", "C23|C24", "C33|C34", "C43", "C52", "C63", "C72")
    assert (sub_of(new, "C14|C15").lo, sub_of(new, "C14|C15").hi) == ((0.0,), (0.25,))
    assert sub_of(new, "C23|C24").hi == (0.23,)
    assert (sub_of(new, "C33|C34").lo, sub_of(new, "C33|C34").hi) == ((-0.115,), (0.115,))


def test_intermediate_stage_never_averages_flags(task2):
    # stage 10 -> 11: C17 and C29 go from "stay" to "move" (a flag, not averaged: they keep
    # C172 / C293); the ramp's parameters get midway sub-curricula
    new = C.insert_intermediate(task2, 10)
    assert new.stages[10].name == "10.5"
    ramp = [s for s in new.stages[10].subs if s.startswith("C3")]
    assert {"C172", "C293"} <= set(new.stages[10].subs)
    assert ramp == ["C314|C315", "C323|C324", "C333|C334", "C343|C344", "C352|C353", "C363", "C372"]
    # C343 [-30..30] -> C344 [-60..60] deg: new +-40, +-50, +-60 at 10, 20, 30 deg; the 3rd
    # nearest is at 20 deg, ties kept: [-50..50]. C352 [0, 10, 20] -> C353 [0..50]: 30, 40 join
    assert [round(v[0] / DEG) for v in sub_of(new, "C343|C344").values] == list(range(-50, 51, 10))
    assert [round(v[0] / DEG) for v in sub_of(new, "C352|C353").values] == [0, 10, 20, 30, 40]
    assert C.insert_intermediate(task2, 0) is None
    # Task 1 stage 4 -> 5: C41 [0] -> C42 [-10, 0, 10] (both new values tie: the whole list),
    # C71 -> C72 (flag: kept)
    t1 = C.load("task1")
    assert C.insert_intermediate(t1, 4).stages[4].subs == ("C14", "C23", "C33", "C42", "C51", "C62", "C71")


def test_intermediate_stage_splits_changes_with_nothing_in_between():
    # range -> list cannot be interpolated: the first changing parameter advances, the other waits
    d = minimal_tree()
    d["top_tasks"][0]["parameters"][0]["subs"] = [{"label": "C11", "range": [0, 0.1]}, {"label": "C12", "list": [0.2]}]
    d["top_tasks"][0]["parameters"][1]["subs"] = [{"label": "C21", "range": [0, 10]}, {"label": "C22", "list": [20]}]
    d["stages"] = [{"name": "1", "subs": ["C11", "C21"]}, {"name": "2", "subs": ["C12", "C22"]}]
    cur = C.from_dict(d)
    assert C.insert_intermediate(cur, 1).stages[1].subs == ("C12", "C21")
    d["stages"] = [{"name": "1", "subs": ["C11", "C21"]}, {"name": "2", "subs": ["C12", "C21"]}]
    assert C.insert_intermediate(C.from_dict(d, check_rules=False), 1) is None


def test_stall_inserts_a_stage_through_the_hook(task1):
    cfg = C.CurriculumConfig(window=10, stall_episodes=20, replay_fraction=0.0)
    hook = C.CurriculumHook(task1, cfg, num_envs=5)
    extra = jax.jit(hook.init)(jax.random.PRNGKey(0))
    extra = hook.after_chunk(extra, 0)
    state = extra.state.replace(stage=jnp.asarray(2, jnp.int32), stage_episodes=jnp.asarray(20, jnp.int32),
                                env_stage=jnp.array([2, 2, 1, 3, 0], jnp.int32))
    extra = hook.after_chunk(extra.replace(state=state), 1000)
    # stage index 2 ("3") stalled: "2.5" inserted at index 2, the run continues there
    assert [e["event"] for e in hook.history] == ["start", "advance", "advance", "insert"]
    assert hook.history[-1]["stage_name"] == "2.5" and int(extra.tables.n_stages) == 9
    s = extra.state
    assert int(s.stage) == 2 and int(s.stage_episodes) == 0 and int(s.insertions[0]) == 2
    assert hook.insertions == [2]
    # episodes drawn from stage "3" (index 2 -> 3) and later no longer count as current
    np.testing.assert_array_equal(s.env_stage, [3, 3, 1, 4, 0])
    # a resumed run (fresh hook, original curriculum) rebuilds the inserted stage from the state
    again = C.CurriculumHook(task1, cfg, num_envs=5)
    assert again.insertions == []
    again.after_chunk(extra, 1000)
    assert [st.name for st in again.curriculum.stages] == [st.name for st in hook.curriculum.stages]
    assert again.insertions == [2]  # read from the state: what a saved policy records


# ---------------------------------------------------------------------------------------------
# task mixing


def _binomial_tolerance(p, n):
    return 4.0 * math.sqrt(p * (1 - p) / n)


def test_new_task_proportion_when_the_ramp_enters(task2):
    n = 20000
    cfg = C.CurriculumConfig(new_task_fraction=0.6, replay_fraction=0.0)
    tables = C.compile_tables(task2, cfg)
    state = C.init_state(tables, cfg, 1)
    _, t = _choose(tables, state.replace(stage=jnp.asarray(5, jnp.int32)), jax.random.PRNGKey(1), n)
    share = np.bincount(np.asarray(t), minlength=3) / n
    # stage 6 introduces the ramp: 60 %; hinge track and operator 20 % each.
    # 4 binomial std at n = 20000: 4 sqrt(0.6 * 0.4 / 20000) = 0.0139
    assert abs(share[2] - 0.6) < _binomial_tolerance(0.6, n)
    assert abs(share[0] - 0.2) < _binomial_tolerance(0.2, n) and abs(share[1] - 0.2) < _binomial_tolerance(0.2, n)
    # stage 7: no new task, the three are uniform
    _, t = _choose(tables, state.replace(stage=jnp.asarray(6, jnp.int32)), jax.random.PRNGKey(2), n)
    share = np.bincount(np.asarray(t), minlength=3) / n
    assert np.all(np.abs(share - 1 / 3) < _binomial_tolerance(1 / 3, n))


def test_replay_fraction(task1):
    n = 20000
    cfg = C.CurriculumConfig(replay_fraction=0.2)
    tables = C.compile_tables(task1, cfg)
    state = C.init_state(tables, cfg, 1).replace(stage=jnp.asarray(4, jnp.int32))
    s, _ = _choose(tables, state, jax.random.PRNGKey(4), n)
    counts = np.bincount(np.asarray(s), minlength=8) / n
    # 80 % play stage index 4, 20 % replay one of 0..3 uniformly (5 % each); nothing later
    assert abs(counts[4] - 0.8) < _binomial_tolerance(0.8, n)
    assert np.all(np.abs(counts[:4] - 0.05) < _binomial_tolerance(0.05, n)) and counts[5:].sum() == 0
    s, _ = _choose(tables, state.replace(stage=jnp.asarray(0, jnp.int32)), jax.random.PRNGKey(5), n)
    assert np.all(np.asarray(s) == 0)  # nothing to replay at the first stage


def test_success_per_hardware(task2):
    cfg = C.CurriculumConfig(window=10)
    tables = C.compile_tables(task2, cfg)
    state = C.init_state(tables, cfg, 5).replace(env_task=jnp.array([0, 0, 1, 1, 2], jnp.int32))
    success = jnp.array([1, 1, 1, 0, 0])
    state, _ = _record(tables, state, jnp.ones(5), success)
    rate, count = C.success_by_task(state)
    # hinge track 2/2, operator 1/2, ramp 0/1
    np.testing.assert_allclose(rate, [1.0, 0.5, 0.0])
    np.testing.assert_array_equal(count, [2, 2, 1])
    m = C.metrics(tables, state, task2.hardware)
    assert float(m["success_rate/operator"]) == 0.5 and float(m["episodes/ramp"]) == 1
    assert float(m["success_rate"]) == pytest.approx(3 / 5)


# ---------------------------------------------------------------------------------------------
# SAC hook and plots


@flax.struct.dataclass
class _EnvState:
    vec: jax.Array
    done: jax.Array


class _FakeEnv:
    """Just what the hook touches: ``reset(key, vector)``, ``set_curriculum``, ``done``."""

    @staticmethod
    def reset(key, vec):
        return _EnvState(vec=vec, done=jnp.zeros(()))

    @staticmethod
    def set_curriculum(state, vec):
        return state.replace(vec=vec)


def test_hook_resets_envs_from_their_vectors(task1):
    cfg = C.CurriculumConfig(window=10, replay_fraction=0.0)
    hook = C.CurriculumHook(task1, cfg, num_envs=5)
    extra = jax.jit(hook.init)(jax.random.PRNGKey(0))
    states = hook.reset(_FakeEnv(), extra, jax.random.split(jax.random.PRNGKey(1), 5))
    np.testing.assert_array_equal(states.vec, extra.vectors)
    finished = jnp.array([1.0, 0.0, 1.0, 0.0, 0.0])
    batch = _EnvState(vec=states.vec, done=finished)
    extra, out, advanced = hook.update(extra, batch, finished, {"success": finished}, None)
    # the trainer resets envs that ended through hook.reset: the env state is left alone
    assert out is batch and not bool(advanced) and int(extra.state.stage_episodes) == 2
    assert {"stage", "stage_number", "success_rate", "success_rate/ramp", "stalled"} <= set(hook.metrics(extra))


def test_final_stage_score_is_the_worst_hardware_window_at_the_last_stage(task2):
    # the score --keep-best keeps the actor by (mjxassembly.sac.BestPolicy)
    hook = C.CurriculumHook(task2, C.CurriculumConfig(window=1000), num_envs=4)
    last = len(task2.stages) - 1
    at_final = {"curriculum/stage": float(last), "curriculum/window_episodes": 1000.0,
                "curriculum/success_rate/hinge_track": 0.957,
                "curriculum/success_rate/operator": 0.992, "curriculum/success_rate/ramp": 0.991}
    assert hook.final_stage_score(at_final) == pytest.approx(0.957)
    assert hook.final_stage_score({**at_final, "curriculum/stage": last - 1.0}) is None
    assert hook.final_stage_score({**at_final, "curriculum/window_episodes": 999.0}) is None
    assert hook.final_stage_score({**at_final, "curriculum/success_rate/ramp": math.nan}) is None
    # a stall insertion adds a stage: the old last one is no longer final
    hook.curriculum = C.insert_intermediate(task2, 3)
    assert len(hook.curriculum.stages) == last + 2
    assert hook.final_stage_score(at_final) is None
    assert hook.final_stage_score({**at_final, "curriculum/stage": last + 1.0}) == pytest.approx(0.957)


def test_hook_hands_vectors_to_self_resetting_envs(task2):
    cfg = C.CurriculumConfig(window=10, replay_fraction=0.0)
    hook = C.CurriculumHook(task2, cfg, num_envs=5, set_curriculum=_FakeEnv.set_curriculum)
    extra = jax.jit(hook.init)(jax.random.PRNGKey(0))
    held = extra.vectors
    running = extra.state.env_task
    # init assigns immediately (pending == running): make the pending top tasks differ, so the
    # check below tells the running episode's assignment from the pending one
    pending = (running + 1) % len(task2.top_tasks)
    extra = extra.replace(state=extra.state.replace(pending_task=pending))
    # env 4's transition was invalid: done, not finished; env 2 restarted from its last start
    done = jnp.array([1.0, 0.0, 1.0, 0.0, 1.0])
    finished = jnp.array([1.0, 0.0, 1.0, 0.0, 0.0])
    batch = _EnvState(vec=jnp.zeros_like(held), done=done)
    metrics = {"success": jnp.array([1.0, 0, 0, 0, 0]), "reset_reused": jnp.array([0.0, 0, 1, 0, 0])}
    update = jax.jit(hook.update)
    extra, out, _ = update(extra, batch, finished, metrics, None)
    # envs 0, 2, 4 ended and got new vectors; 1 and 3 keep theirs (zeros here)
    np.testing.assert_array_equal(out.vec[np.array([0, 2, 4])], extra.vectors[np.array([0, 2, 4])])
    np.testing.assert_array_equal(out.vec[np.array([1, 3])], 0)
    # two finished episodes recorded, one success; the new episodes of envs 0 and 4 came from
    # the vectors they held (the pending assignment), env 2's from its previous start (the
    # running one); envs 1 and 3 did not end and keep both
    assert int(extra.state.stage_episodes) == 2 and int(extra.state.stage_successes) == 1
    took_pending = np.array([True, False, False, False, True])
    np.testing.assert_array_equal(extra.state.env_task, np.where(took_pending, pending, running))
    np.testing.assert_array_equal(extra.state.pending_task[np.array([1, 3])], pending[np.array([1, 3])])


def test_stage_change_markers_and_plot():
    history = [
        {"env_steps": 0, "curriculum/stage_number": 1.0},
        {"env_steps": 100, "curriculum/stage_number": 1.0},
        {"env_steps": 200, "curriculum/stage_number": 2.0},
        {"env_steps": 250, "training/reward": 3.0},
        {"env_steps": 300, "curriculum/stage_number": 2.5},
    ]
    steps, labels = C.stage_change_markers(history)
    assert steps == [0.0, 200.0, 300.0] and labels == ["stage 1", "stage 2", "stage 2.5"]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    C.plot_stage_markers(ax, steps, labels)
    assert len(ax.lines) == 3 and [t.get_text() for t in ax.texts] == [" stage 1", " stage 2", " stage 2.5"]
    plt.close(fig)
    with pytest.raises(ValueError, match="2 steps but 1 labels"):
        C.plot_stage_markers(ax, [1, 2], ["a"])


@pytest.mark.parametrize("kwargs, match", [
    ({"success_threshold": 0.0}, "success_threshold"),
    ({"window": 0}, "window"),
    ({"replay_fraction": 1.0}, "replay_fraction"),
    ({"new_task_fraction": 1.5}, "new_task_fraction"),
    ({"spare_stages": -1}, "spare_stages"),
])
def test_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        C.CurriculumConfig(**kwargs)


def test_hook_eval_reset_draws_only_the_current_stage(task1):
    # replay_fraction 0.9: a training draw past stage 1 replays an earlier stage with p 0.9 (all
    # 16 draws staying on the current stage has p 0.1**16); the evaluation draw must ignore
    # replay and use the current stage's vector for every env.
    cfg = C.CurriculumConfig(window=10, replay_fraction=0.9)
    hook = C.CurriculumHook(task1, cfg, num_envs=4)
    extra = jax.jit(hook.init)(jax.random.PRNGKey(0))
    extra = extra.replace(state=extra.state.replace(stage=jnp.asarray(3, extra.state.stage.dtype)))
    states = hook.eval_reset(_FakeEnv(), extra, jax.random.split(jax.random.PRNGKey(2), 16))
    # task1 has one top task (the ramp), so each row is stage 4's vector exactly
    expected = np.broadcast_to(np.asarray(extra.tables.vectors[3, 0]), states.vec.shape)
    np.testing.assert_array_equal(states.vec, expected)
    training = hook.reset(_FakeEnv(), extra.replace(vectors=C.sample(
        extra.tables, extra.state, jax.random.PRNGKey(3), 16)), jax.random.split(jax.random.PRNGKey(2), 16))
    assert not np.array_equal(np.asarray(training.vec), expected)  # replay moved them elsewhere
