"""Tests of the score-based genetic path learning (paper Sec. II-III): `mjxassembly.ga`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxassembly import ga
from mjxassembly.ga import score as score_mod
from mjxassembly.ga.evolve import GA, GAConfig, mutate
from mjxassembly.ga.memory import Memory, list_memory, plot_memory
from mjxassembly.ga.path import Path, Workspace, load_path
from mjxassembly.ga.toy import ToyExecutor, toy_path

# ----------------------------------------------------------------------------------------------
# score.py: API contracts with hand-computed values


def test_mutation_probabilities_hand_computed():
    # n = 3 waypoints -> n_T = 5; n_k = 20 -> B = 20 // 5 = 4, O = 20 // 10 = 2.
    # Windows (0-based, inclusive): i=1: 4-2..4+2 = 2..6; i=2: 6..10; i=3: 10..14.
    # Steps 0, 1 (start point) and 15..19 (end point) belong to no waypoint; 6 and 10 are shared.
    f = -jnp.arange(1.0, 21.0)  # f(k) = -(k + 1)
    # w_1 = 3+4+5+6+7 = 25; w_2 = 7+8+9+10+11 = 45; w_3 = 11+12+13+14+15 = 65.
    w = score_mod.window_weights(f, 3)
    np.testing.assert_allclose(w, [25.0, 45.0, 65.0])
    # All mutable: p = [25, 45, 65] / 135.
    p = ga.mutation_probabilities(f, 3, jnp.array([True, True, True]))
    np.testing.assert_allclose(p, np.array([25.0, 45.0, 65.0]) / 135.0, rtol=1e-6)
    # Waypoint 2 non-mutable: p = [25, 0, 65] / 90.
    p = ga.mutation_probabilities(f, 3, jnp.array([True, False, True]))
    np.testing.assert_allclose(p, np.array([25.0, 0.0, 65.0]) / 90.0, rtol=1e-6)


def test_mutation_probabilities_window_ends_and_floor():
    # n = 2 -> n_T = 4; n_k = 11 -> B = 11 // 4 = 2, O = 11 // 8 = 1.
    # Windows: i=1: 1..3; i=2: 3..5. The first step (0) and the last five (6..10) are outside:
    # for 1 <= i <= n the windows never need clipping (B >= O and nB + O < n_k).
    f = (-jnp.ones(11)).at[0].set(-1000.0).at[6:].set(-1000.0)
    # Only 1s inside the windows: w = [3, 3] -> p = [0.5, 0.5]; the -1000s at the ends are ignored.
    np.testing.assert_allclose(score_mod.window_weights(f, 2), [3.0, 3.0])
    np.testing.assert_allclose(ga.mutation_probabilities(f, 2, jnp.array([True, True])), [0.5, 0.5])
    # A spike in the shared step 3 counts for both: w = [2 + 10, 10 + 2] = [12, 12].
    g = (-jnp.ones(11)).at[3].set(-10.0)
    np.testing.assert_allclose(score_mod.window_weights(g, 2), [12.0, 12.0])
    # Spike at step 5 (only window 2): w = [3, 2 + 10] = [3, 12] -> p = [0.2, 0.8].
    h = (-jnp.ones(11)).at[5].set(-10.0)
    np.testing.assert_allclose(ga.mutation_probabilities(h, 2, jnp.array([True, True])),
                               [0.2, 0.8], rtol=1e-6)


def test_mutation_probabilities_zero_weights_fall_back_to_uniform():
    # A constant force series has f(k) = 0 under the DLO decomposition: every window weighs 0,
    # so p is uniform over the mutable waypoints (1/2 each for waypoints 1 and 3 of 3).
    p = ga.mutation_probabilities(jnp.zeros(20), 3, jnp.array([True, False, True]))
    np.testing.assert_allclose(p, [0.5, 0.0, 0.5])


def test_mutation_probabilities_jit_vmap():
    f = -jax.random.uniform(jax.random.PRNGKey(0), (4, 30), minval=0.1, maxval=2.0)
    mutable = jnp.array([True, False, True, True, False])
    fn = jax.jit(jax.vmap(lambda x: ga.mutation_probabilities(x, 5, mutable)))
    p = fn(f)
    assert p.shape == (4, 5)
    np.testing.assert_allclose(p.sum(-1), 1.0, rtol=1e-6)
    assert np.all(np.asarray(p)[:, ~np.asarray(mutable)] == 0)
    np.testing.assert_allclose(p[2], ga.mutation_probabilities(f[2], 5, mutable), rtol=1e-6)


def test_mutation_probabilities_bad_shapes():
    with pytest.raises(ValueError, match="one flag per waypoint"):
        ga.mutation_probabilities(-jnp.ones(20), 3, jnp.array([True, True]))
    with pytest.raises(ValueError, match="fewer than the n_T"):
        ga.mutation_probabilities(-jnp.ones(4), 3, jnp.array([True, True, True]))


def test_dlo_score_hand_computed():
    # Rows chosen so the norms |F|_k are 5, 0, 3, 4.
    forces = jnp.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0], [0.0, 3.0, 0.0], [0.0, 0.0, -4.0]])
    # norms 5, 0, 3, 4: mean 3; var = ((2)^2 + 3^2 + 0 + 1^2) / 4 = 14 / 4 = 3.5; max 5.
    # R = -3.5 * 3 * 5 = -52.5
    np.testing.assert_allclose(ga.dlo_score(forces), -52.5, rtol=1e-6)
    stats = ga.force_stats(forces)
    np.testing.assert_allclose([stats["max"], stats["mean"], stats["var"]], [5.0, 3.0, 3.5])
    # f(k) = -mu max (|F|_k - mu)^2 / n_k = -15/4 * [4, 9, 0, 1] = [-15, -33.75, 0, -3.75],
    # summing to -52.5 = R (Eq. 1 holds exactly).
    f = ga.dlo_step_contributions(forces)
    np.testing.assert_allclose(f, [-15.0, -33.75, 0.0, -3.75], rtol=1e-6)
    np.testing.assert_allclose(f.sum(), ga.dlo_score(forces), rtol=1e-6)
    # Batched: [2, n_k, 3] -> [2]; doubling the forces scales R by 2^4 = 16.
    np.testing.assert_allclose(ga.dlo_score(jnp.stack([forces, 2 * forces])), [-52.5, -840.0],
                               rtol=1e-6)
    with pytest.raises(ValueError, match=r"\[\.\.\., n_k, 3\]"):
        ga.dlo_score(jnp.ones((5, 2)))


def test_improvement_hand_computed():
    # R_initial = -100, R_last = -25: 100 (1/25 - 1/100) / (1/100) = 100 (4 - 1) = 300 %.
    np.testing.assert_allclose(ga.improvement(-100.0, -25.0), 300.0, rtol=1e-6)
    # Worse last path: R_last = -200 -> 100 (1/200 - 1/100) / (1/100) = -50 %.
    np.testing.assert_allclose(ga.improvement(-100.0, -200.0), -50.0, rtol=1e-6)


# Table I rows: (|F|max, mu, sigma^2) of the initial and last path and the printed I_abs. With
# R = -sigma^2 mu |F|max, I_abs = 100 (R_I / R_L - 1); e.g. SPC T1: R_I = -4.06*4.33*9.70 =
# -170.52, R_L = -1.81*3.83*6.95 = -48.18, 100 (170.52/48.18 - 1) = 253.9 %. The printed values
# are rounded, so the check is that I_abs lies inside the interval spanned by every table entry
# moved by half a unit of its last digit. EPC T1 is left out: its printed +9.13 % lies outside
# that interval [9.22 %, 11.40 %] (the paper's own numbers disagree by 0.09 points).
TABLE_I = {
    "SPC T1": ((9.70, 4.33, 4.06), (6.95, 3.83, 1.81), 254.52),
    "SPC T2": ((21.25, 4.65, 11.75), (9.38, 4.42, 4.3), 555.38),
    "TPC T1": ((10.32, 7.31, 3.57), (4.77, 3.20, 0.58), 2934.17),
    "TPC T2": ((28.47, 6.76, 45.94), (18.93, 5.24, 20.43), 335.92),
    "EPC T2": ((8.69, 3.57, 4.98), (6.72, 3.40, 2.49), 172.75),
}


def _half_unit(v: float) -> float:
    return 0.5 * 10.0 ** -len(repr(v).split(".")[1])


@pytest.mark.parametrize("row", sorted(TABLE_I))
def test_improvement_reproduces_table_i(row):
    initial, last, printed = TABLE_I[row]
    r = [-np.prod([v + s * _half_unit(v) for v in initial]) for s in (-1, 1)]
    q = [-np.prod([v + s * _half_unit(v) for v in last]) for s in (-1, 1)]
    # I_abs grows with |R_I| and shrinks with |R_L|: the extremes pair (small R_I, large R_L).
    low = float(ga.improvement(r[0], q[1]))
    high = float(ga.improvement(r[1], q[0]))
    assert low <= printed <= high


def test_improvement_curve_eq2():
    # R = [-100, -50, -50, -25]:
    # I[1] = 0 + 100 (1/50 - 1/100) / (1/100) = 100; I[2] = 100 + 0 = 100;
    # I[3] = 100 + 100 (1/25 - 1/50) / (1/50) = 200. (I_abs would be 300: Eq. 2 is relative.)
    curve = ga.improvement_curve(jnp.array([-100.0, -50.0, -50.0, -25.0]))
    np.testing.assert_allclose(curve, [0.0, 100.0, 100.0, 200.0], rtol=1e-6)
    np.testing.assert_allclose(ga.improvement_curve(jnp.array([-3.0])), [0.0])
    # Batched over runs.
    assert ga.improvement_curve(jnp.full((2, 5), -1.0)).shape == (2, 5)


def test_user_score_shape_validation():
    forces = jnp.ones((10, 3))
    bad_shape = ga.Score(step_fn=lambda F: jnp.linalg.norm(F), name="scalar")
    with pytest.raises(ValueError, match="scalar.*f \\[n_k=10\\]"):
        bad_shape.step_contributions(forces)
    good = ga.Score(step_fn=lambda F: -jnp.linalg.norm(F, axis=-1) - 0.1, name="neg")
    f = good.step_contributions(forces)
    # R = sum f (Eq. 1) = 10 * (-(sqrt(3) + 0.1)).
    np.testing.assert_allclose(good.total(forces, f), -10 * (np.sqrt(3) + 0.1), rtol=1e-6)


# ----------------------------------------------------------------------------------------------
# path.py

WS = Workspace(low=(-1.0, -1.0, 0.0), high=(1.0, 1.0, 1.0))


def test_path_interpolates_left_out_waypoints():
    # n = 4 waypoints; start (0,0,0) at index 0, end (1,0,0.5) at index 5, waypoint 2 given at
    # (0.4, 0.6, 0.2) (index 2), waypoints 1, 3, 4 left out (Fig. 2: linear over the index).
    # Index 1 lies halfway between indices 0 and 2: (0.2, 0.3, 0.1).
    # Indices 3, 4 lie 1/3 and 2/3 of the way from index 2 to index 5:
    # (0.4 + 0.6/3, 0.6 - 0.6/3, 0.2 + 0.3/3) = (0.6, 0.4, 0.3) and (0.8, 0.2, 0.4).
    path = Path.create((0, 0, 0), (1, 0, 0.5), {2: (0.4, 0.6, 0.2)}, WS, n_waypoints=4,
                       mutable={2: False})
    np.testing.assert_allclose(path.points, [[0, 0, 0], [0.2, 0.3, 0.1], [0.4, 0.6, 0.2],
                                             [0.6, 0.4, 0.3], [0.8, 0.2, 0.4], [1, 0, 0.5]])
    # Left-out waypoints are mutable (Sec. II-A); the given one is fixed as asked.
    np.testing.assert_array_equal(path.mutable, [True, False, True, True])
    np.testing.assert_array_equal(path.given, [False, True, False, False])
    assert path.n_points == 6


def test_path_json_csv_round_trip(tmp_path):
    path = toy_path()
    json_file, csv_file = path.save(tmp_path / "taught")
    for f in (json_file, csv_file):
        back = load_path(f)
        np.testing.assert_allclose(back.points, path.points, atol=1e-9)
        np.testing.assert_array_equal(back.mutable, path.mutable)
        assert back.workspace == path.workspace and back.name == "toy"
    # A user CSV with left-out waypoints (empty x,y,z) and no workspace line.
    user = tmp_path / "user.csv"
    user.write_text("index,role,x,y,z,mutable\n0,start,0,0,0,0\n1,waypoint,,,,1\n"
                    "2,waypoint,0.5,0.5,0.5,0\n3,end,1,0,0,0\n")
    with pytest.raises(ValueError, match="no '# workspace_low"):
        load_path(user)
    p = load_path(user, workspace=WS)
    # Waypoint 1 halfway between start and waypoint 2: (0.25, 0.25, 0.25).
    np.testing.assert_allclose(p.points[1], [0.25, 0.25, 0.25])
    np.testing.assert_array_equal(p.mutable, [True, False])


def test_path_bad_inputs(tmp_path):
    with pytest.raises(ValueError, match="waypoint 1 outside the workspace"):
        Path.create((0, 0, 0), (1, 0, 0), [(0.5, 2.0, 0.5)], WS)
    with pytest.raises(ValueError, match="end outside the workspace"):
        Path.create((0, 0, 0), (1, 0, -0.1), [(0.5, 0.5, 0.5)], WS)
    with pytest.raises(ValueError, match="no mutable waypoint"):
        Path.create((0, 0, 0), (1, 0, 0), [(0.5, 0.5, 0.5)], WS, mutable=[False])
    with pytest.raises(ValueError, match="three finite numbers"):
        Path.create((0, 0), (1, 0, 0), [None], WS)
    with pytest.raises(ValueError, match="at least one waypoint"):
        Path.create((0, 0, 0), (1, 0, 0), [], WS)
    with pytest.raises(ValueError, match="must exceed low"):
        Workspace(low=(0, 0, 0), high=(1, 0, 1))
    with pytest.raises(ValueError, match="shape \\[n_T >= 3, 3\\]"):
        Path(points=np.zeros((4, 2)), mutable=[True, True], given=[True, True], workspace=WS)
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "mjxassembly.path/1", "start": [0,0,0], "end": [1,0,0]}')
    with pytest.raises(ValueError, match="missing 'waypoints'"):
        load_path(bad)
    with pytest.raises(ValueError, match=".json or .csv"):
        (tmp_path / "p.txt").write_text("")
        load_path(tmp_path / "p.txt")


# ----------------------------------------------------------------------------------------------
# evolve.py: mutation


def test_mutation_stays_in_workspace_and_respects_displacement_bounds():
    # A path whose waypoint 1 sits 1 mm inside the +x, +y, +z faces: a drawn step outwards must
    # flip to inwards, so every move still has |d| in [d_L, d_M] = [0.01, 0.03] m.
    low, high = jnp.array([0.0, 0.0, 0.0]), jnp.array([0.2, 0.2, 0.2])
    points = jnp.array([[0.1, 0.1, 0.1], [0.199, 0.199, 0.199], [0.1, 0.1, 0.15], [0.1, 0.1, 0.1]])
    p = jnp.array([0.5, 0.5])
    keys = jax.random.split(jax.random.PRNGKey(1), 4000)
    children = jax.jit(jax.vmap(lambda k: mutate(points, p, low, high, 0.01, 0.03, k)))(keys)
    delta = np.asarray(children - points)
    moved = np.abs(delta) > 0
    assert np.all(moved.reshape(4000, -1).sum(-1) == 1)  # one coordinate of one waypoint
    assert not moved[:, [0, 3]].any()  # start and end never move
    step = np.abs(delta).max(axis=(1, 2))
    assert step.min() >= 0.01 - 1e-6 and step.max() <= 0.03 + 1e-6
    assert np.all((np.asarray(children) >= 0) & (np.asarray(children) <= 0.2))
    # Both waypoints, all three axes, both signs occur (waypoint 1 can only move inwards).
    wp, ax = np.nonzero(moved.any(0))
    assert set(wp) == {1, 2} and set(ax) == {0, 1, 2}
    assert (delta[:, 1] < 0).any() and not (delta[:, 1] > 0).any()
    assert (delta[:, 2] > 0).any() and (delta[:, 2] < 0).any()
    # Only where neither direction fits (a 4 mm thick workspace axis, d >= 10 mm) is it clipped.
    thin_high = jnp.array([0.2, 0.2, 0.104])
    pts = points.at[1].set(jnp.array([0.1, 0.1, 0.102]))
    c = jax.vmap(lambda k: mutate(pts, jnp.array([1.0, 0.0]), low.at[2].set(0.1), thin_high,
                                  0.01, 0.03, k))(keys[:500])
    assert np.all((np.asarray(c[:, 1, 2]) >= 0.1) & (np.asarray(c[:, 1, 2]) <= 0.104))


def test_mutation_draws_waypoints_by_p():
    # p = [0.25, 0, 0.75]: waypoint 2 (non-mutable) never moves; waypoint 3 about 3x as often as
    # waypoint 1. Over 4000 draws, count(1) ~ Binomial(4000, 0.25): mean 1000, sd 27.4.
    low, high = -jnp.ones(3), jnp.ones(3)
    points = jnp.zeros((5, 3))
    keys = jax.random.split(jax.random.PRNGKey(2), 4000)
    children = jax.vmap(lambda k: mutate(points, jnp.array([0.25, 0.0, 0.75]), low, high,
                                         0.1, 0.2, k))(keys)
    which = np.argmax(np.abs(np.asarray(children)).sum(-1), axis=1)
    counts = np.bincount(which, minlength=5)
    assert counts[2] == 0 and counts[0] == 0 and counts[4] == 0
    assert abs(counts[1] - 1000) < 4 * 27.4


# ----------------------------------------------------------------------------------------------
# evolve.py: stages on the toy executor


@pytest.fixture(scope="module")
def toy():
    return ToyExecutor(n_k=100)


@pytest.fixture(scope="module")
def det_ga(toy):
    """Deterministic GA (nominal physics) shared by the stage-logic tests (compiled once)."""
    return GA(toy, GAConfig(n_paths=8, repeats=1, randomise_physics=False))


@pytest.fixture(scope="module")
def rand_ga(toy):
    """GA with randomised physics and 2 repeats, shared by the run-level tests."""
    return GA(toy, GAConfig(n_paths=4, repeats=2))


def test_stage_one_is_father_plus_random_children(det_ga):
    path = toy_path()
    state = det_ga.init(jax.random.PRNGKey(0), path)
    pop = np.asarray(state.population[0])
    assert pop.shape == (8, 11, 3)
    np.testing.assert_array_equal(pop[0], path.points.astype(np.float32))  # F first
    for child in pop[1:]:
        diff = np.abs(child - pop[0]) > 0
        assert diff.sum() == 1  # one mutation of F
        assert np.asarray(path.mutable)[np.nonzero(diff)[0][0] - 1]  # of a mutable waypoint


def test_stage_selects_best_half_and_keeps_fathers_unless_beaten(det_ga):
    state = det_ga.init(jax.random.PRNGKey(3), toy_path())
    prev = None
    for _ in range(6):
        executed = np.asarray(state.population[0])
        state, rec = det_ga.stage(state)
        scores = np.asarray(rec.scores[0])
        fathers = np.asarray(rec.fathers[0])
        # The fathers are the best half, best first.
        np.testing.assert_array_equal(scores[fathers], np.sort(scores)[::-1][:4])
        np.testing.assert_array_equal(np.asarray(state.population[0, :4]), executed[fathers])
        if prev is not None:
            # Nominal physics: re-executed fathers score exactly as before, and the new winner
            # is never worse than the old one (only a better path replaces an older one).
            np.testing.assert_array_equal(scores[:4], prev)
            assert scores[fathers[0]] >= prev[0]
            # A father leaves only when beaten: the fathers' worst score never drops.
            assert scores[fathers].min() >= prev.min()
        prev = scores[fathers]
        # Each child is one mutation of its father.
        kids = np.asarray(state.population[0, 4:])
        assert np.all((np.abs(kids - np.asarray(state.population[0, :4])) > 0).sum((1, 2)) == 1)


class _Blocked:
    """Toy executor where every path whose waypoint 5 has y < 0 is unreachable."""

    def __init__(self, toy):
        self.toy, self.n_k = toy, toy.n_k

    def sample_params(self, key, batch):
        return self.toy.sample_params(key, batch)

    def execute(self, waypoints, key, physics_params=None):
        forces, reached = self.toy.execute(waypoints, key, physics_params)
        return forces, reached & (waypoints[:, 5, 1] >= 0)


def _shift_waypoint5(path, dy):
    return path.with_points(path.points + np.array([0, dy, 0]) * (np.arange(11) == 5)[:, None])


def test_unreached_paths_score_minus_inf_and_never_become_fathers(toy):
    gax = GA(_Blocked(toy), GAConfig(n_paths=8, randomise_physics=False))
    # Waypoint 5 of F at y = +0.01 m: F is reached; children stepping y below 0 are not.
    path = _shift_waypoint5(toy_path(), 0.01)
    state = gax.init(jax.random.PRNGKey(4), path)
    seen_unreached = 0
    for _ in range(8):
        state, rec = gax.stage(state)
        reached = np.asarray(rec.reached[0])
        scores = np.asarray(rec.scores[0])
        assert np.all(np.isneginf(scores[~reached])) and np.all(np.isfinite(scores[reached]))
        assert reached[np.asarray(rec.fathers[0])].all()
        seen_unreached += int((~reached).sum())
    assert seen_unreached > 0  # the test exercised the rule
    # Waypoint 5 of F at y = -0.12 m: one mutation moves it by at most d_M = 0.03 m, so no path
    # of S_1 is reached; every father is then the taught path and -inf stays the winner score.
    blocked = _shift_waypoint5(toy_path(), -0.12)
    state, rec = gax.stage(gax.init(jax.random.PRNGKey(5), blocked))
    assert not np.asarray(rec.reached).any()
    np.testing.assert_array_equal(np.asarray(state.population[0, :4]),
                                  np.broadcast_to(blocked.points.astype(np.float32), (4, 11, 3)))
    assert np.isneginf(float(state.winner_score[0]))


def test_ga_improves_the_toy_score(rand_ga):
    # Randomised physics (+-20 %), 2 repeats, 2 seeds in one program, 30 stages. The straight
    # taught path crosses the 20 N hotspot; moving the middle waypoints out of it cuts the peak
    # and the variance, so I_abs must exceed +100 % (score halved) in every run.
    state = rand_ga.init(jax.random.PRNGKey(6), [toy_path(), toy_path()])
    state = rand_ga.run(state, max_stages=30)
    assert np.all(np.asarray(state.stage) == 30)
    assert np.all(np.asarray(state.paths_performed) == 120)  # 30 stages x n_p = 4
    gain = np.asarray(ga.improvement(state.initial_score, state.winner_score))
    assert np.all(gain > 100.0), gain
    assert np.all(np.asarray(state.winner_stats[:, 0]) < np.asarray(state.initial_stats[:, 0]))


def test_runs_in_a_batch_are_independent(rand_ga):
    gar = rand_ga
    keys = jax.random.split(jax.random.PRNGKey(7), 2)
    both = gar.run(gar.init(keys, [toy_path(), toy_path()]), max_stages=3)
    alone = gar.run(gar.init(keys[:1], [toy_path()]), max_stages=3)
    # Same keys, counters and paths; scores agree to float32 rounding (reductions over a
    # different batch shape may round differently).
    for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(both)):
        a, b = np.asarray(a)[0], np.asarray(b)[0]
        if np.issubdtype(a.dtype, np.floating):
            np.testing.assert_allclose(a, b, rtol=1e-5)
        else:
            np.testing.assert_array_equal(a, b)


def test_saturation_stops_the_run(toy):
    # d_L = d_M = 1e-9 m is below float32 resolution at 0.1 m, so children equal their fathers
    # and the winner score never changes. Stage 1: no previous best -> stall 0; stages 2, 3, 4:
    # relative improvement 0 < eps -> stall 1, 2, 3 = K -> inactive after stage 4.
    gas = GA(toy, GAConfig(n_paths=2, d_min=1e-9, d_max=1e-9, randomise_physics=False,
                           saturation_stages=3))
    state = gas.run(gas.init(jax.random.PRNGKey(8), toy_path()), max_stages=None)
    assert int(state.stage[0]) == 4 and not bool(state.active[0])


def test_exact_resume_from_memory(rand_ga, toy, tmp_path):
    gar = rand_ga
    paths = [toy_path(), toy_path()]
    start = gar.init(jax.random.PRNGKey(9), paths)
    straight = gar.run(start, max_stages=6)
    mem = Memory.create(tmp_path / "mem", config=gar.config, paths=paths, n_k=toy.n_k,
                        score="dlo", executor={"name": "toy"})
    gar.run(start, max_stages=3, memory=mem)
    mem.close()
    mem = Memory.open(tmp_path / "mem")
    assert mem.stages() == [1, 2, 3]
    resumed = gar.run(mem.restore(like=start), max_stages=6, memory=mem)
    for a, b in zip(jax.tree.leaves(straight), jax.tree.leaves(resumed)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    h = mem.history()
    assert h["stage"].tolist() == [1, 2, 3, 4, 5, 6] and h["paths"].shape == (6, 2, 4, 11, 3)
    np.testing.assert_allclose(h["winner_score"][-1], np.asarray(straight.winner_score),
                               rtol=1e-6)
    listing = list_memory(tmp_path / "mem").splitlines()
    assert len(listing) == 2 + 6  # title, header, one row per stage
    assert [int(line.split()[0]) for line in listing[2:]] == [1, 2, 3, 4, 5, 6]
    files = plot_memory(tmp_path / "mem")
    assert [f.name for f in files] == ["improvement.png", "best_score.png"]
    assert all(f.stat().st_size > 0 for f in files)
    mem.close()
    with pytest.raises(ValueError, match="already holds a GA memory"):
        Memory.create(tmp_path / "mem", config=gar.config, paths=paths, n_k=toy.n_k,
                      score="dlo", executor={"name": "toy"})


def test_ga_bad_inputs(toy):
    with pytest.raises(ValueError, match="even"):
        GAConfig(n_paths=7)
    with pytest.raises(ValueError, match="d_min"):
        GAConfig(d_min=0.05, d_max=0.01)
    with pytest.raises(ValueError, match="repeats"):
        GAConfig(repeats=0)
    with pytest.raises(ValueError, match="Executor"):
        GA(object())
    # A user score that is not negative: caught after the first stage.
    positive = ga.Score(step_fn=lambda F: jnp.linalg.norm(F, axis=-1), name="positive")
    gap = GA(toy, GAConfig(n_paths=2, randomise_physics=False), score=positive)
    with pytest.raises(ValueError, match="'positive'.*finite and < 0"):
        gap.run(gap.init(jax.random.PRNGKey(0), toy_path()), max_stages=1)
    # A user score with the wrong output shape: caught when the stage is traced.
    wrong = ga.Score(step_fn=lambda F: -jnp.ones(F.shape[0] + 1), name="wrong")
    gaw = GA(toy, GAConfig(n_paths=2, randomise_physics=False), score=wrong)
    with pytest.raises(ValueError, match="'wrong'.*f \\[n_k=100\\]"):
        gaw.stage(gaw.init(jax.random.PRNGKey(0), toy_path()))
    with pytest.raises(ValueError, match="one PRNG key"):
        GA(toy).init(jnp.zeros((3, 2), jnp.uint32), [toy_path(), toy_path()])


# ----------------------------------------------------------------------------------------------
# trajectories and the CLI


def test_table_i_taught_paths_match_the_cable_scene():
    from mjxassembly.ga.trajectories import TABLE_I_NAMES, trajectory_path

    from mjxassembly.envs import cable
    for name in TABLE_I_NAMES:
        path = trajectory_path(name)
        points, mutable = cable.taught_path(*name.split("_"))
        assert path.n_points == 11  # n_T = 11 (Sec. III-A)
        np.testing.assert_allclose(path.points, points, atol=1e-12)
        np.testing.assert_array_equal(path.mutable, mutable)
        # P_w8, P_w9 fixed; P_w5 given and mutable; the others interpolated (Sec. III-A).
        np.testing.assert_array_equal(np.flatnonzero(path.given) + 1, [5, 8, 9])
        low, high = cable.workspace()
        assert path.workspace == Workspace(low=tuple(low), high=tuple(high))


def test_evolve_cli_runs_resumes_and_writes_outputs(tmp_path):
    from script_modules import load

    evolve = load("evolve.py")

    mem = tmp_path / "run"
    common = ["--no-progress", "--n-paths", "2"]
    assert evolve.main(["--trajectory", "toy", "--stages", "2", "--memory", str(mem)] + common) == 0
    assert evolve.main(["--resume", str(mem), "--stages", "3"] + common) == 0
    for f in ("summary.md", "summary.csv", "improvement.png", "forces.png", "paths3d.png",
              "best_toy.json", "best_toy.csv", "memory.json"):
        assert (mem / f).exists(), f
    assert Memory.open(mem).stages() == [1, 2, 3]
    best = load_path(mem / "best_toy.json")
    assert best.metadata["stage"] == 3 and best.n_points == 11
    with pytest.raises(SystemExit):
        evolve.parse_args(["--help"])
