"""Pure helpers of the issue-5 training benchmarks (benchmarks/sac_run.py, curriculum_task1.py,
network_sizes.py, reward_versions.py): run-length rounding, threshold crossings, seed
statistics, stage entries, log discovery."""

import math

import numpy as np
import pytest
from script_modules import load

sac_run = load("benchmarks/sac_run.py")
curriculum_task1 = load("benchmarks/curriculum_task1.py")
network_sizes = load("benchmarks/network_sizes.py")
reward_versions = load("benchmarks/reward_versions.py")


def test_sac_config_rounds_the_run_up_to_whole_chunks():
    # 1,000,000 steps / 256 envs = 3906.25 -> 3907 epochs; chunk = 3907 // 100 = 39 epochs;
    # ceil(3907 / 39) = 101 chunks -> 3939 epochs = 1,008,384 env steps.
    c = sac_run.installation_sac_config(1_000_000, 256, gpu=True)
    assert c.epochs_per_chunk == 39
    assert c.num_timesteps == 3939 * 256 == 1_008_384
    assert c.num_epochs % c.epochs_per_chunk == 0
    # train.py's defaults (mjxassembly.sac.presets): one gradient step per env step
    assert (c.hidden_sizes, c.grad_updates_per_step, c.learning_starts) == ((400, 300), 256, 10_000)
    assert sac_run.installation_sac_config(4096, 32, gpu=True, grad_updates=8).grad_updates_per_step == 8
    # 400 steps / 4 envs = 100 epochs, chunk 1: no rounding; learning_starts = 400 // 2.
    q = sac_run.installation_sac_config(400, 4, gpu=False, hidden=(64, 64))
    assert (q.num_timesteps, q.epochs_per_chunk, q.learning_starts, q.grad_updates_per_step) == (400, 1, 200, 4)
    # no env count given: the preset's (mjxassembly.sac.presets: 8 on a CPU, 64 on a GPU)
    assert sac_run.installation_sac_config(400, None, gpu=False).num_envs == 8
    # evaluations by default; network_sizes.py's runs have none, so none is compiled
    assert (q.num_eval_envs, q.eval_interval > 0) == (16, True)
    assert sac_run.installation_sac_config(400, 4, gpu=False, evaluations=0).num_eval_envs == 0
    g = sac_run.installation_sac_config(4096, None, gpu=True)
    assert (g.num_envs, g.grad_updates_per_step) == (64, 64)
    with pytest.raises(ValueError, match="steps >= 2"):
        sac_run.installation_sac_config(1, 4, gpu=False)
    # --network set: the connector rows 60-233 through the order-invariant encoder
    assert q.set_slice == ()
    assert sac_run.installation_sac_config(400, 4, gpu=False, network="set").set_slice == (60, 29, 6)
    with pytest.raises(ValueError, match="network must be one of"):
        sac_run.installation_sac_config(400, 4, gpu=False, network="gnn")
    # --scripted-explore: the share of envs exploring with the env's scripted approach
    assert q.scripted_fraction == 0.0
    assert sac_run.installation_sac_config(400, 4, gpu=False, scripted_fraction=0.5).scripted_fraction == 0.5


def test_first_reaching_needs_a_full_window_and_skips_nan():
    rows = [
        {"r": 0.5, "n": 40.0},   # above threshold but the window holds only 40 episodes
        {"r": math.nan, "n": 100.0},
        {"r": 0.2, "n": 100.0},
        {"r": 0.31, "n": 100.0, "id": 3},
        {"r": 0.9, "n": 100.0},
    ]
    assert sac_run.first_reaching(rows, "r", 0.3, "n", 100)["id"] == 3
    assert sac_run.first_reaching(rows, "r", 0.95, "n", 100) is None
    assert sac_run.last_value([{"e": 0.1}, {"e": math.nan}, {}], "e") == 0.1


def test_recorder_stops_before_a_chunk_would_pass_the_deadline(tmp_path, monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(sac_run.time, "perf_counter", lambda: clock[0])
    # built at t = 0; the first chunk ends at t = 10: another 10 s chunk ends at 20
    rec = sac_run.Recorder(tmp_path / "a.csv", 0.0, deadline=25.0)
    clock[0] = 10.0
    rec(10, {"x": 1.0})  # 20 <= 25: goes on
    assert not rec.budget_reached
    clock[0] = 20.0
    rec(20, {"x": 2.0})  # the next chunk would end at 30 > 25
    assert rec.budget_reached
    clock[0] = 0.0
    late = sac_run.Recorder(tmp_path / "b.csv", 0.0, deadline=15.0)
    clock[0] = 10.0
    late(10, {"x": 1.0})  # 10 + 10 > 15, although 10 < 15
    assert late.budget_reached
    assert [r["wall_seconds"] for r in rec.rows] == [10.0, 20.0]
    assert late.rows[0]["x"] == 1.0 and (tmp_path / "b.csv").read_text().startswith("step,x,wall_seconds")


def test_train_recorded_ends_where_stop_says(tmp_path):
    # network_sizes --stop-at-30: a run ends at the first chunk that reached what is measured
    import jax
    from sac_fixtures import ScriptedEnv

    from mjxassembly.sac import SACConfig

    config = SACConfig(num_envs=2, num_timesteps=400, batch_size=4, hidden_sizes=(4,),
                       buffer_size=400, learning_starts=20, epochs_per_chunk=20, num_eval_envs=2,
                       episode_length=1)
    rows, stopped, params = sac_run.train_recorded(ScriptedEnv(), config, None, jax.random.PRNGKey(0),
                                                   tmp_path / "r.csv", stop=lambda rows: len(rows) == 3)
    assert not stopped and [r["step"] for r in rows] == [40, 80, 120]  # of 400
    assert len((tmp_path / "r.csv").read_text().splitlines()) == 1 + 3
    assert jax.tree_util.tree_leaves(params)  # the actor at the stop, for an evaluation after
    # the wall budget ends a run the same way, after the first chunk that leaves no room
    rows, stopped, _ = sac_run.train_recorded(ScriptedEnv(), config, None, jax.random.PRNGKey(0),
                                              tmp_path / "r.csv", deadline=0.0)
    assert stopped and [r["step"] for r in rows] == [40]


def test_best_policy_keeps_a_copy_of_the_best_chunks_actor(tmp_path):
    # --keep-best: sac.train hands every chunk's live actor to BestPolicy, which copies the
    # one of the best score; the score here is scripted per chunk (the 2nd is best, the 4th
    # ties it and must not replace it, NaN and None never qualify)
    import jax
    from sac_fixtures import ScriptedEnv

    from mjxassembly.sac import BestPolicy, SACConfig

    config = SACConfig(num_envs=2, num_timesteps=200, batch_size=4, hidden_sizes=(4,),
                       buffer_size=200, learning_starts=20, epochs_per_chunk=20, num_eval_envs=2,
                       episode_length=1)
    scores = iter([0.2, 0.7, None, 0.7, math.nan])
    seen = []

    def score(m):
        seen.append(m["env_steps"])
        return next(scores)

    best = BestPolicy(score)
    copies = {}

    def both(step, metrics, params):  # what the live params were at each chunk, as a copy
        copies[step] = jax.tree.map(np.array, params)
        best(step, metrics, params)

    rows, _, final = sac_run.train_recorded(ScriptedEnv(), config, None, jax.random.PRNGKey(0),
                                            tmp_path / "r.csv", policy_params_fn=both)
    assert seen == [40.0, 80.0, 120.0, 160.0, 200.0] == [r["step"] for r in rows]
    assert (best.step, best.value) == (80, 0.7)
    kept, at80, last = (jax.tree_util.tree_leaves(t) for t in (best.params, copies[80], final))
    assert all(isinstance(k, np.ndarray) for k in kept)
    assert all(np.array_equal(k, a) for k, a in zip(kept, at80))
    # training went on after the copy: the final actor differs (the copy was not a view)
    assert not all(np.array_equal(k, x) for k, x in zip(kept, last))
    empty = BestPolicy(lambda m: None)
    empty(40, {}, final)
    assert (empty.step, empty.params, empty.value) == (None, None, -math.inf)


def test_lr_window_flag_sets_the_lr_rules_window(capsys):
    import argparse

    args = argparse.Namespace(steps=400, num_envs=4, seed=0, grad_updates=2, buffer_size=4096,
                              network="mlp", scripted_explore=0.0, lr_window=1000)
    assert curriculum_task1.sac_config(args, gpu=False).success_window == 1000
    for bad in ("0", "1001"):
        with pytest.raises(SystemExit):
            curriculum_task1.main(["--lr-window", bad, "--quick"])
        assert "--lr-window must be 1-1000 episodes" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        curriculum_task1.main(["--new-task-explore-episodes", "-1", "--quick"])
    assert "--new-task-explore-episodes: must be an integer >= 0, got -1" in capsys.readouterr().err


def test_keep_best_score_of_a_no_curriculum_run():
    last_100 = curriculum_task1.last_100_score()
    assert last_100({"training/window_episodes": 100.0, "training/success_rate": 0.9}) == 0.9
    assert last_100({"training/window_episodes": 99.0, "training/success_rate": 0.9}) is None
    assert last_100({"training/window_episodes": 100.0, "training/success_rate": math.nan}) is None


def test_network_size_parsing_reach_and_seed_statistics():
    assert network_sizes.parse_size("256x256x256") == (256, 256, 256)
    for bad in ("400-300", "0x64", ""):
        with pytest.raises(ValueError, match="400x300"):
            network_sizes.parse_size(bad)
    rows = [
        {"training/success_rate": 0.35, "training/window_episodes": 60.0, "training/episodes": 60.0,
         "wall_seconds": 30.0},
        {"training/success_rate": 0.30, "training/window_episodes": 100.0, "training/episodes": 2400.0,
         "wall_seconds": 150.0},
    ]
    assert network_sizes.reach(rows) == {"episodes_to_30": 2400.0, "minutes_to_30": 2.5}  # 150 s / 60
    # With scripted exploration the window must hold the policy's episodes only: rows count
    # from 100 episodes past the first row at the learning start (step 10,000).
    scripted = [
        {"step": 8000, "training/success_rate": 0.40, "training/window_episodes": 100.0,
         "training/episodes": 300.0, "wall_seconds": 10.0},  # the random phase's successes
        {"step": 10000, "training/success_rate": 0.35, "training/window_episodes": 100.0,
         "training/episodes": 380.0, "wall_seconds": 12.0},
        {"step": 12000, "training/success_rate": 0.31, "training/window_episodes": 100.0,
         "training/episodes": 450.0, "wall_seconds": 30.0},  # 70 policy episodes: too few
        {"step": 14000, "training/success_rate": 0.32, "training/window_episodes": 100.0,
         "training/episodes": 500.0, "wall_seconds": 60.0},
    ]
    assert network_sizes.reach(scripted)["episodes_to_30"] == 300.0
    assert network_sizes.reach(scripted, policy_from=10000) == {"episodes_to_30": 500.0, "minutes_to_30": 1.0}
    assert network_sizes.reach(scripted, policy_from=20000)["episodes_to_30"] is None
    runs = {"400x300": {"0": {"episodes_to_30": 2000.0, "minutes_to_30": 2.0},
                        "1": {"episodes_to_30": 3000.0, "minutes_to_30": 4.0},
                        "2": {"episodes_to_30": None, "minutes_to_30": None},
                        "3": {"episodes_to_30": None, "minutes_to_30": None,
                              "stopped_by_time_budget": True}}}
    t = network_sizes.summarise(runs)["400x300"]
    # Mean of 2000, 3000 = 2500; sample std = sqrt(((-500)^2 + 500^2) / 1) = 707.1.
    # Seed 3 was cut by the time budget: censored, not counted as a seed that failed to learn.
    assert (t["seeds"], t["reached"], t["not_reached"], t["cut"]) == (4, 2, 1, 1)
    assert t["episodes_to_30"] == pytest.approx((2500.0, 707.10678))
    assert t["minutes_to_30"] == pytest.approx((3.0, 1.41421356))


def test_stage_entries_take_wall_seconds_of_the_chunk_row():
    history = [
        {"event": "start", "env_steps": 256, "episodes": 0, "stage": 0, "stage_name": "1"},
        {"event": "advance", "env_steps": 51200, "episodes": 1013, "stage": 1, "stage_name": "2"},
        {"event": "stall_unresolved", "env_steps": 90000, "episodes": 9000, "stage": 1, "stage_name": "2"},
    ]
    rows = [{"step": 256, "wall_seconds": 0.5}, {"step": 51200, "wall_seconds": 40.0}]
    entries = curriculum_task1.stage_entries(history, rows)
    assert [(e["stage_name"], e["episodes"], e["wall_seconds"]) for e in entries] == [("1", 0, 0.5), ("2", 1013, 40.0)]


def test_final_stage_vector_is_the_last_row_of_the_compiled_tables():
    from mjxassembly import curriculum as cgrls

    task1 = cgrls.load("task1")
    vec = np.asarray(curriculum_task1.final_stage_vector(task1))
    tables = cgrls.compile_tables(task1, cgrls.CurriculumConfig())  # with spare slots
    np.testing.assert_array_equal(vec, np.asarray(tables.vectors[len(task1.stages) - 1, 0]))
    assert not np.array_equal(vec, np.asarray(tables.vectors[0, 0]))  # stage 8 differs from 1
    with pytest.raises(ValueError, match="top tasks"):
        curriculum_task1.final_stage_vector(cgrls.load("task2"))


def test_compare_plot_labels_runs_by_station_and_names_a_missing_dir(tmp_path):
    assert curriculum_task1.run_label({"ur1_setback": 0.0, "seed": 1, "num_envs": 64}) == \
        "thesis station, seed 1, 64 envs"
    assert curriculum_task1.run_label({"ur1_setback": 0.15, "seed": 0, "num_envs": 8}) == \
        "UR5e-1 setback 0.15 m, seed 0, 8 envs"
    run = tmp_path / "a"
    run.mkdir()
    (run / "curriculum.csv").write_text(
        "step,curriculum/success_rate,curriculum/stage_number\n8000,0.5,1\n16000,0.99,2\n")
    path = curriculum_task1.plot_compare([run], tmp_path / "cmp")
    assert path.name == "task1_compare.png" and path.stat().st_size > 0
    with pytest.raises(FileNotFoundError, match="nowhere/curriculum.csv"):
        curriculum_task1.plot_compare([tmp_path / "nowhere"], tmp_path / "cmp")
    # named by the runs' task; two tasks in one figure are refused
    task2 = tmp_path / "b"
    task2.mkdir()
    (task2 / "curriculum.csv").write_text((run / "curriculum.csv").read_text())
    (task2 / "curriculum.json").write_text('{"task": "task2", "seed": 0}')
    assert curriculum_task1.plot_compare([task2], tmp_path / "cmp").name == "task2_compare.png"
    with pytest.raises(ValueError, match="different tasks"):
        curriculum_task1.plot_compare([run, task2], tmp_path / "cmp")


def test_scripted_success_table_and_its_argument_errors(capsys):
    scripted_success = load("benchmarks/scripted_success.py")

    def row(stage, turn, setback, seed, episodes, successes, no_ik):
        return {"stage": stage, "hardware": "ramp", "turn": turn, "ur1_setback": setback,
                "seed": seed, "episodes": episodes, "successes": successes,
                "ended": {"no_ik": no_ik} if no_ik else {}}

    rows = [row("1", 0.0, 0.0, 0, 332, 276, 0), row("1", 0.35, 0.0, 0, 330, 281, 2),
            row("8", 0.35, 0.0, 0, 170, 110, 12), row("8", 0.35, 0.0, 2, 170, 107, 10),
            row("8", 0.35, 0.15, 0, 145, 113, 1)]
    share = scripted_success.table(rows, [(0.0, 0.0), (0.35, 0.0), (0.35, 0.15)],
                                   lambda s, f, n: f"{s / n:.0%} of {n}").splitlines()
    assert share[0] == "| stage | hardware | turn 0 rad | turn 0.35 rad | turn 0.35 rad, setback 0.15 m |"
    assert share[2] == "| 1 | ramp | 83% of 332 | 85% of 330 | - |"  # a setting without the row
    assert share[3] == "| 8 | ramp | - | 64% of 340 | 78% of 145 |"  # seeds summed: 217 / 340
    no_ik = scripted_success.table(rows, [(0.35, 0.0)], lambda s, f, n: f"{f} of {n}").splitlines()
    assert no_ik[2:] == ["| 1 | ramp | 2 of 330 |", "| 8 | ramp | 22 of 340 |"]
    for argv, message in ((["--turns", "4"], "--turns must lie in [0, pi]"),
                          (["--envs", "0"], "--envs and --steps must be positive"),
                          (["--ur1-setbacks", "0.3"], "--ur1-setbacks must lie in [0, 0.2] m"),
                          (["--stages", "0"], "--stages are 1-based")):
        with pytest.raises(SystemExit):
            scripted_success.main(argv)
        assert message in capsys.readouterr().err


def test_reward_versions_finds_each_seeds_log_and_plots_them(tmp_path):
    from mjxassembly import report

    for name in ("r1.csv", "r1_s1.csv", "r2_s0.csv", "r2_s2.csv", "r3_s0.csv", "r3_best.csv"):
        sink = report.CSVSink(tmp_path / name)
        for step in (1000, 2000):
            sink(step, {"training/episodes": step / 50, "training/success_rate": 0.5,
                        "eval/episode_length": 100.0})
    # the legacy r1.csv is seed 0; an unrelated r3_best.csv is no seed's log
    assert [s for s, _ in reward_versions.csv_paths(tmp_path, "r1")] == [0, 1]
    assert reward_versions.csv_paths(tmp_path, "r2") == [(0, tmp_path / "r2_s0.csv"),
                                                          (2, tmp_path / "r2_s2.csv")]
    assert [s for s, _ in reward_versions.csv_paths(tmp_path, "r3")] == [0]
    (tmp_path / "r1_s0.csv").write_bytes((tmp_path / "r1.csv").read_bytes())
    assert reward_versions.csv_paths(tmp_path, "r1")[0] == (0, tmp_path / "r1_s0.csv")
    # one line per log in each panel: r1 s0 (now the _s0 file), r1 s1, r2 s0, r2 s2, r3 s0
    import matplotlib.pyplot as plt

    fig = reward_versions.figure(tmp_path)
    success_ax, length_ax = fig.axes
    assert len(success_ax.lines) == len(length_ax.lines) == 5
    plt.close(fig)
    assert reward_versions.plot(tmp_path) == tmp_path / "reward_versions.png"
    assert (tmp_path / "reward_versions.png").stat().st_size > 0


def test_network_sizes_parallel_runs_each_size_and_seed_as_a_child_and_merges_them(tmp_path):
    import json
    import sys
    from pathlib import Path

    p = network_sizes.build_parser()
    args = p.parse_args(["--parallel", "2", "--sizes", "64x64", "256x256", "--seeds", "0", "1",
                         "--steps", "400", "--num-envs", "4", "--engine", "c", "--stop-at-30",
                         "--scripted-explore", "0.5", "--out", str(tmp_path)])
    argv = network_sizes.child_argv(p, args, "64x64", 1, tmp_path / "c", 90.0)
    assert argv[:2] == [sys.executable, str(Path(network_sizes.__file__).resolve())]
    flags = argv[2:]
    # the child's own size, seed, dir and budget; the parent's settings passed on, once each
    assert flags[:8] == ["--sizes", "64x64", "--seeds", "1", "--out", str(tmp_path / "c"),
                         "--time-budget", "90.000"]
    rest = " ".join(flags[8:])
    for opt in ("--steps 400", "--num-envs 4", "--engine c", "--stop-at-30", "--scripted-explore 0.5"):
        assert opt in rest
    assert "--parallel" not in flags and "--quick" not in flags and "--buffer-size" not in flags
    assert network_sizes.build_parser().parse_args(flags).steps == 400  # the child parses it

    started, alive = [], []

    def seeds_of(argv):
        i = argv.index("--seeds") + 1
        j = next(k for k in range(i, len(argv)) if argv[k].startswith("--"))
        return argv[i:j]

    class Child:  # ends on its second poll: both slots are taken before any ends
        def __init__(self, argv, fail):
            self.polls, self.code = 0, (1 if fail else 0)
            out = Path(argv[argv.index("--out") + 1])
            size = argv[argv.index("--sizes") + 1]
            runs = {}
            for seed in seeds_of(argv):
                if fail and seed == "1":  # dies at seed 1 (seed 0 of a per-size child is done)
                    break
                runs[seed] = {"episodes_to_30": 100.0 * (int(seed) + 1), "minutes_to_30": 1.0}
                (out / f"{size}_s{seed}.csv").write_text("step\n1\n")
            if runs:
                (out / "results.json").write_text(json.dumps({"runs": {size: runs}}))

        def poll(self):
            self.polls += 1
            if self.polls < 2:
                return None
            if self in alive:
                alive.remove(self)
            return self.code

    def launch(argv, env, log):
        assert env["XLA_PYTHON_CLIENT_PREALLOCATE"] == "false"
        assert len(alive) < 2  # never more than --parallel at once
        child = Child(argv, fail="256x256" in argv and "1" in seeds_of(argv))
        started.append(argv)
        alive.append(child)
        log.write("trained\nTraceback: boom\n")
        return child

    results_path = tmp_path / "results.json"
    results = network_sizes.run_parallel(p, args, {}, None, results_path, launch=launch)
    assert len(started) == 4
    assert set(results) == {"64x64", "256x256"}
    assert set(results["64x64"]) == {"0", "1"} and set(results["256x256"]) == {"0"}  # s1 failed
    assert results["64x64"]["1"] == {"episodes_to_30": 200.0, "minutes_to_30": 1.0, "parallel": 2}
    assert (tmp_path / "64x64_s1.csv").read_text() == "step\n1\n"
    saved = json.loads(results_path.read_text())
    assert saved["table"]["64x64"]["episodes_to_30"] == pytest.approx((150.0, 70.7106781))
    # a deadline already passed: nothing is started
    assert network_sizes.run_parallel(p, args, {}, -1.0, results_path, launch=launch) == {}
    assert len(started) == 4

    # --per-size: one child per size with both seeds; the failing child's finished seed 0 is kept
    per_size = p.parse_args(["--parallel", "2", "--per-size", "--sizes", "64x64", "256x256",
                             "--seeds", "0", "1", "--steps", "400", "--out", str(tmp_path / "ps")])
    (tmp_path / "ps").mkdir()
    started.clear()
    results = network_sizes.run_parallel(p, per_size, {}, None, tmp_path / "ps" / "r.json", launch=launch)
    assert [seeds_of(a) for a in started] == [["0", "1"], ["0", "1"]]
    assert "--per-size" not in started[0]
    assert set(results["64x64"]) == {"0", "1"} and set(results["256x256"]) == {"0"}
    assert (tmp_path / "ps" / "256x256_s0.csv").exists()
    with pytest.raises(SystemExit):  # --per-size without --parallel
        network_sizes.main(["--per-size", "--out", str(tmp_path / "x")])


def test_reward_versions_compiles_once_per_reward_and_keeps_to_its_time_budget(tmp_path, monkeypatch, capsys):
    """main's loop around `run` with the training faked: one compile and one env per reward
    for all its seeds, the result fields from the recorder's rows (the last evaluation, not
    the last row), the deadline handed to every run, and runs after a passed deadline reported as not run."""
    import json
    from pathlib import Path

    from mjxassembly import report

    calls = {"precompile": [], "train": [], "programs": []}

    def precompile(env, config, hook, key):
        calls["precompile"].append(env.config.reward)
        return 12.5

    def train_recorded(env, config, hook, key, csv_path, deadline=None, stop=None, policy_params_fn=None):
        calls["train"].append((env.config.reward, config.seed, deadline))
        calls["programs"].append((env, hook))
        rows = [{"step": 100, "training/episodes": 3.0, "training/success_rate": 0.0, "training/q": 1.0,
                 "steps_per_second": 50.0},
                {"step": 200, "training/episodes": 7.0, "training/success_rate": 0.25, "training/q": 2.0,
                 "steps_per_second": 55.0, "eval/success_rate": 0.75, "eval/episode_length": 40.0},
                {"step": 300, "training/episodes": 11.0, "training/success_rate": 0.5, "training/q": 3.0,
                 "steps_per_second": 60.0}]
        sink = report.CSVSink(Path(csv_path))
        for r in rows:
            sink(r["step"], {k: v for k, v in r.items() if k != "step"})
        return rows, deadline is not None, None

    monkeypatch.setattr(reward_versions.sac_run, "precompile", precompile)
    monkeypatch.setattr(reward_versions.sac_run, "train_recorded", train_recorded)
    common = ["--steps", "400", "--num-envs", "4", "--engine", "c", "--out", str(tmp_path)]
    assert reward_versions.main(["--rewards", "r3", "r2", "--seeds", "0", "1", *common]) == 0
    assert calls["precompile"] == ["r3", "r2"]
    assert [(r, s) for r, s, _ in calls["train"]] == [("r3", 0), ("r3", 1), ("r2", 0), ("r2", 1)]
    # the seeds of a reward train with the same env and hook objects, the trainer cache's key,
    # so they run the program compiled for the first
    (e0, h0), (e1, h1), (e2, h2), _ = calls["programs"]
    assert e0 is e1 and h0 is h1 and e2 is not e0 and h2 is not h0
    results = json.loads((tmp_path / "results.json").read_text())
    assert sorted(results) == ["r2_s0", "r2_s1", "r3_s0", "r3_s1"]
    r = results["r3_s1"]
    assert (r["env_steps"], r["episodes"], r["success_rate_last_100"], r["mean_q"]) == (300, 11.0, 0.5, 3.0)
    assert (r["eval_success_rate"], r["eval_episode_length"], r["eval_env_steps"]) == (0.75, 40.0, 200)
    assert (r["compile_seconds"], r["stopped_by_time_budget"], r["seed"]) == (12.5, False, 1)
    assert (tmp_path / "reward_versions.png").stat().st_size > 0
    # with a budget every run gets the same deadline; once it has passed, nothing more runs
    calls["train"].clear()
    assert reward_versions.main(["--rewards", "r1", "--seeds", "0", "--time-budget", "1000", *common]) == 0
    (_, _, deadline), = calls["train"]
    assert deadline is not None and json.loads((tmp_path / "results.json").read_text())["r1_s0"]["stopped_by_time_budget"]
    calls["train"].clear()
    capsys.readouterr()
    assert reward_versions.main(["--rewards", "r1", "--seeds", "0", "1", "--time-budget", "1e-9", *common]) == 0
    assert calls["train"] == []
    out = capsys.readouterr().out
    assert "r1 seed 0: not run (time budget)" in out and "r1 seed 1: not run (time budget)" in out
    with pytest.raises(SystemExit):
        reward_versions.main(["--time-budget", "0", *common])


@pytest.mark.parametrize("script", ["curriculum_task1", "network_sizes", "reward_versions", "sac_vs_brax"])
def test_benchmark_scripts_point_the_compile_cache_before_anything_runs(script, tmp_path):
    """Each training benchmark takes ``--compile-cache`` (on a GPU by default
    ~/.cache/mjxassembly/jax, as train.py) and sets it first: a dir that cannot be created
    stops the script with a clear error before an env is built or a program compiled."""
    module = load(f"benchmarks/{script}.py")
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    with pytest.raises(SystemExit, match=f"--compile-cache {blocked}/c: cannot create it"):
        module.main(["--compile-cache", str(blocked / "c"), "--out", str(tmp_path / "out")])
