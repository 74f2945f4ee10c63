"""Loading and evaluating trained runs (mjxassembly.runs, evaluate.py)."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from script_modules import load

from mjxassembly import curriculum as cgrls
from mjxassembly import runs
from mjxassembly.memory import CheckpointError, SACCheckpointer
from mjxassembly.sac import SACConfig, get_trainer, make_networks, presets

evaluate_script = load("evaluate.py")
train_script = load("train.py")
select_script = load("benchmarks/select_policy.py")


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("pendulum")
    assert train_script.main(["--env", "pendulum", "--steps", "400", "--hidden", "16", "16",
                              "--learning-starts", "100", "--run-dir", str(run_dir),
                              "--no-plots"]) == 0
    return run_dir


def test_compile_cache_keeps_programs_for_a_later_compile_and_train_py_sets_it_first(tmp_path,
                                                                                      monkeypatch):
    import jax.monitoring
    from jax.experimental.compilation_cache import compilation_cache

    hits = []
    jax.monitoring.register_event_listener(
        lambda name, **_: hits.append(name) if name == "/jax/compilation_cache/cache_hits" else None)
    jax.jit(lambda x: x + 1)(jnp.ones(3)).block_until_ready()  # the process compiled before
    threshold = jax.config.jax_persistent_cache_min_compile_time_secs
    try:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)  # tiny programs too
        runs.use_compile_cache(tmp_path / "earlier")  # a cache in use before: the new dir wins
        jax.jit(lambda x: x * 3)(jnp.ones(3)).block_until_ready()
        assert any((tmp_path / "earlier").iterdir())
        assert runs.use_compile_cache(None) is None and jax.config.jax_compilation_cache_dir  # CPU
        assert runs.use_compile_cache("off") is None and jax.config.jax_compilation_cache_dir is None
        cache = tmp_path / "nested" / "cache"
        assert runs.use_compile_cache(cache) == str(cache) and cache.is_dir()

        def f(x):
            return jnp.cos(x) @ x.T + 2.0

        x = jnp.arange(12.0).reshape(3, 4)
        first = np.asarray(jax.jit(f)(x))
        assert any(cache.iterdir()), "nothing was written to the cache"
        before = len(hits)
        jax.clear_caches()  # as a new process: the program must come from the dir
        np.testing.assert_array_equal(np.asarray(jax.jit(f)(x)), first)
        assert len(hits) > before, "the second compile did not read the cache"
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", threshold)
        jax.config.update("jax_compilation_cache_dir", None)
        compilation_cache.reset_cache()
    assert runs._default_compile_cache() is None  # on the CPU (the GPU default: ~/.cache)
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    # a default dir that cannot be created (a read-only home) leaves the cache off, no stop
    monkeypatch.setattr(runs, "_default_compile_cache", lambda: str(blocked / "c"))
    assert runs.use_compile_cache(None) is None
    assert jax.config.jax_compilation_cache_dir is None
    monkeypatch.undo()
    # train.py points the cache first, before it builds or compiles anything
    with pytest.raises(SystemExit, match=f"--compile-cache {blocked}/c: cannot create it"):
        train_script.main(["--env", "pendulum", "--compile-cache", str(blocked / "c"),
                           "--run-dir", str(tmp_path / "run")])
    assert not (tmp_path / "run").exists()


def test_upgrade_args_reads_flags_of_older_runs_as_they_trained():
    old = {"reward": "r3", "shuffle_connectors": "off"}
    assert runs.upgrade_args(old) == {"reward": "r3", "shaping_target": "nearest",
                                      "connector_order": "fixed"}
    assert runs.upgrade_args({})["connector_order"] == "shuffle"
    new = {"shaping_target": "best", "connector_order": "sorted"}
    assert runs.upgrade_args(new) == new and old == {"reward": "r3", "shuffle_connectors": "off"}


def test_upgrade_sac_drops_retired_fields_at_the_value_runs_trained_with(pendulum_run, tmp_path):
    saved = {"num_envs": 8, "cond_free_epochs": False}
    assert runs.upgrade_sac(saved) == {"num_envs": 8} and "cond_free_epochs" in saved
    with pytest.raises(ValueError, match=r"runs/x: trained with SACConfig.cond_free_epochs=True"):
        runs.upgrade_sac({"cond_free_epochs": True}, "runs/x")
    # batched_critics (f15df7b-19a7bd1 saved it), merged_passes (eb8ba8c-27504d4): either form
    # reads the same parameters
    for name in ("batched_critics", "merged_passes"):
        for value in (False, True):
            assert runs.upgrade_sac({"num_envs": 8, name: value}) == {"num_envs": 8}
    # grad_scan_unroll (b681630 saved it): the same updates at any value, a resume goes on rolled
    for value in (1, 4, 32):
        assert runs.upgrade_sac({"num_envs": 8, "grad_scan_unroll": value}) == {"num_envs": 8}
    # a resume of a run saved with the retired setting on stops with that message, nothing trained
    import shutil
    run_dir = tmp_path / "old"
    shutil.copytree(pendulum_run, run_dir)
    config = json.loads((run_dir / "config.json").read_text())
    config["sac"]["cond_free_epochs"] = True
    (run_dir / "config.json").write_text(json.dumps(config))
    with pytest.raises(SystemExit, match=f"--resume {run_dir}: trained with SACConfig.cond_free"):
        train_script.main(["--resume", str(run_dir), "--steps", "800", "--no-plots"])
    # a field this version lacks: the same clear stop (it was SACConfig's TypeError)
    config["sac"].update(cond_free_epochs=False, critic_width_scale=2)
    (run_dir / "config.json").write_text(json.dumps(config))
    with pytest.raises(SystemExit, match=f"--resume {run_dir}: saved with SACConfig fields this "
                                         "version does not have: critic_width_scale"):
        train_script.main(["--resume", str(run_dir), "--steps", "800", "--no-plots"])


def test_load_run_drops_retired_sac_fields_and_refuses_unknown_ones(pendulum_run, tmp_path):
    import shutil
    run_dir = tmp_path / "copy"
    shutil.copytree(pendulum_run, run_dir)
    config = json.loads((run_dir / "config.json").read_text())
    # evaluation does not train: a retired field loads at any value, even one resume refuses
    config["sac"].update(cond_free_epochs=True, batched_critics=False)
    (run_dir / "config.json").write_text(json.dumps(config))
    assert runs.load_run(run_dir).sac == runs.load_run(pendulum_run).sac
    # a field this version lacks would build its networks with defaults: an error, not a guess
    config["sac"]["critic_width_scale"] = 2
    (run_dir / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match=f"{run_dir}: saved with SACConfig fields this version "
                                         "does not have: critic_width_scale"):
        runs.load_run(run_dir)


def test_load_run_restores_the_checkpointed_actor(pendulum_run):
    run = runs.load_run(pendulum_run)
    assert run.step == 400 and run.curriculum is None and run.sac.hidden_sizes == (16, 16)
    # the whole training state, restored the way a resume does it
    trainer = get_trainer(run.env, run.sac)
    ckpt = SACCheckpointer(pendulum_run / "checkpoints")
    state, _ = ckpt.restore(trainer.init(jax.random.PRNGKey(1)))
    ckpt.close()
    for a, b in zip(jax.tree.leaves(state.actor_params), jax.tree.leaves(run.actor_params)):
        np.testing.assert_array_equal(np.asarray(a), b)
    obs = jax.random.normal(jax.random.PRNGKey(2), (5, run.env.observation_size))
    mean, _ = trainer.networks.actor_apply(state.actor_params, obs)
    np.testing.assert_allclose(run.policy(obs), jnp.tanh(mean), rtol=1e-6)
    result = runs.evaluate(run, episodes=3, num_envs=2)  # two rounds of two envs
    assert result["episodes"] == 4 and np.isfinite(result["return"]["mean"])
    assert "return" in evaluate_script.format_result(result)


def test_set_network_needs_the_installation_env_and_fills_the_connector_rows():
    with pytest.raises(SystemExit, match="--network set needs the installation env"):
        train_script.main(["--env", "pendulum", "--network", "set", "--steps", "400"])
    args = train_script._parser().parse_args(["--network", "set", "--steps", "400"])
    sac = train_script._sac_config(args, "installation", "cpu")
    assert sac.set_slice == (60, 29, 6) and sac.hidden_sizes == (400, 300)
    assert train_script._sac_config(train_script._parser().parse_args([]), "installation",
                                    "cpu").set_slice == ()


def test_scripted_explore_flag_needs_the_installation_env():
    with pytest.raises(SystemExit, match="--scripted-explore needs the installation env"):
        train_script.main(["--env", "pendulum", "--scripted-explore", "0.5", "--steps", "400"])
    args = train_script._parser().parse_args(["--scripted-explore", "0.5", "--steps", "400"])
    assert train_script._sac_config(args, "installation", "cpu").scripted_fraction == 0.5
    assert train_script._sac_config(train_script._parser().parse_args([]), "installation",
                                    "cpu").scripted_fraction == 0.0
    with pytest.raises(SystemExit, match="scripted_fraction must be in"):
        train_script.main(["--scripted-explore", "1.5", "--steps", "400"])


def test_ur1_setback_flag_reaches_the_scene_and_is_checked():
    with pytest.raises(SystemExit, match="--ur1-setback needs the installation env"):
        train_script.main(["--env", "pendulum", "--ur1-setback", "0.1", "--steps", "400"])
    with pytest.raises(SystemExit, match="ur1_setback must lie in 0-0.2 m"):
        train_script.main(["--ur1-setback", "0.4", "--steps", "400", "--engine", "c"])
    # a run's saved flags rebuild its scene; runs from before the flag get the thesis's spacing
    env = runs.installation_env({"ur1_setback": 0.15, "engine": "c"})
    base = env.mj_model.body("ur1_base").id
    assert env.config.ur1_setback == 0.15 and env.mj_model.body_pos[base][0] == pytest.approx(-0.65)
    assert runs.installation_env({"engine": "c"}).config.ur1_setback == 0.0


def test_load_run_names_what_is_missing(pendulum_run, tmp_path):
    with pytest.raises(CheckpointError, match="no config.json"):
        runs.load_run(tmp_path)
    with pytest.raises(CheckpointError, match=r"no checkpoint at env step 123 \(there are: \[400\]\)"):
        runs.load_run(pendulum_run, step=123)
    with pytest.raises(SystemExit, match="no config.json"):
        evaluate_script.main([str(tmp_path)])


def test_script_result_records_the_env_changes_and_names_the_script(tmp_path, capsys):
    # the shared end of evaluate.py, crash_steps.py and select_policy.py
    import argparse

    out = tmp_path / "r.json"
    args = argparse.Namespace(approach_speed_limit=0.04, approach_angular_limit=None, out=str(out))
    seen = []
    assert runs.script_result("x.py", args, lambda changes: seen.append(changes) or {"a": 1},
                              lambda r: f"table {sorted(r)}") == 0
    assert seen == [{"approach_speed_limit": 0.04}]
    assert capsys.readouterr().out == "table ['a', 'approach_speed_limit']\n"
    assert json.loads(out.read_text()) == {"a": 1, "approach_speed_limit": 0.04}

    def fails(changes):
        raise ValueError("bad stage")

    with pytest.raises(SystemExit, match="^x.py: bad stage$"):
        runs.script_result("x.py", args, fails, str)


@pytest.fixture(scope="module")
def task2_run(tmp_path_factory):
    """A Task 2 run dir as train.py writes it, with a random actor and the curriculum in stage
    index 3 after one stall insertion at index 2 (no training: only what load_run reads)."""
    run_dir = tmp_path_factory.mktemp("task2")
    # episode_length as train.py's installation preset (the env's own 100-step limit):
    # evaluate scans that many steps per round
    sac = SACConfig(num_envs=2, num_timesteps=1000, batch_size=8, buffer_size=100,
                    hidden_sizes=(8,), learning_starts=10,
                    episode_length=presets.PRESETS["installation"]["episode_length"])
    args = {**vars(train_script._parser().parse_args([])), "task": "task2", "engine": "c"}
    record = {"args": args, "sac": json.loads(json.dumps(dataclasses.asdict(sac))),
              "env": "installation", "task": "task2"}
    (run_dir / "config.json").write_text(json.dumps(record))
    curriculum = cgrls.load("task2")
    config = cgrls.CurriculumConfig()
    tables = cgrls.compile_tables(curriculum, config, len(curriculum.stages) + config.spare_stages)
    cstate = cgrls.init_state(tables, config, sac.num_envs)
    cstate = cstate.replace(stage=jnp.int32(3), insertions=cstate.insertions.at[0].set(2))
    actor, _ = make_networks(234, 6, sac.hidden_sizes).init(jax.random.PRNGKey(0))
    ckpt = SACCheckpointer(run_dir / "checkpoints")
    ckpt.save(500, {"actor_params": actor, "extra": {"state": cstate}, "epoch": jnp.int32(250)},
              {"env_steps": 500})
    ckpt.wait()
    ckpt.close()
    return run_dir, actor


@pytest.fixture(scope="module")
def task2_loaded(task2_run):
    return runs.load_run(task2_run[0])


def test_load_run_rebuilds_the_curriculum_of_the_checkpoint(task2_run, task2_loaded):
    run = task2_loaded
    original = cgrls.load("task2")
    assert run.step == 500 and run.stage == 3 and run.env.physics.engine == "c"
    assert len(run.curriculum.stages) == len(original.stages) + 1  # the stall insertion
    assert run.stage_name(2) == "2.5" and run.stage_name(3) == "3"  # inserted before stage 3
    assert runs.resolve_stage(run, "current") == 3 and runs.resolve_stage(run, "final") == 11
    assert runs.resolve_stage(run, "11") == 11
    with pytest.raises(ValueError, match="unknown stage '99'"):
        runs.resolve_stage(run, "99")
    for a, b in zip(jax.tree.leaves(task2_run[1]), jax.tree.leaves(run.actor_params)):
        np.testing.assert_array_equal(np.asarray(a), b)


def test_a_policy_dir_loads_as_its_run_did(task2_loaded, tmp_path):
    # curriculum_task1.py keeps no checkpoint; it writes the actor alone, which load_run (and
    # so evaluate.py) reads like a run dir
    run = task2_loaded
    d = runs.save_policy(tmp_path / "policy", sac=run.sac, args=run.record["args"], task="task2",
                         step=run.step, stage=run.stage, insertions=[2], actor_params=run.actor_params)
    assert (d / "actor.msgpack").stat().st_size < 100_000
    back = runs.load_run(d)
    assert (back.step, back.stage, back.sac) == (run.step, run.stage, run.sac)
    assert [s.name for s in back.curriculum.stages] == [s.name for s in run.curriculum.stages]
    assert back.env.physics.engine == "c" and back.env.config == run.env.config
    assert jax.tree.structure(back.actor_params) == jax.tree.structure(run.actor_params)
    for a, b in zip(jax.tree.leaves(run.actor_params), jax.tree.leaves(back.actor_params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    obs = jnp.linspace(-1.0, 1.0, 234)
    np.testing.assert_array_equal(np.asarray(back.policy(obs)), np.asarray(run.policy(obs)))
    with pytest.raises(CheckpointError, match="holds env step 500 only"):
        runs.load_run(d, step=600)


def test_train_keep_best_writes_the_best_final_stage_actor(task2_loaded, tmp_path):
    # train.py --keep-best: a policy dir rewritten only when a chunk's worst hardware window
    # beats the kept one; a resumed run starts from the kept score
    run = task2_loaded
    hook = cgrls.CurriculumHook(cgrls.load("task2"), cgrls.CurriculumConfig(), num_envs=2)
    hook.curriculum, hook.insertions = run.curriculum, [2]  # as after_chunk left them
    args = train_script._parser().parse_args(["--task", "task2", "--engine", "c", "--keep-best"])
    directory = tmp_path / "best_policy"
    keep = train_script.best_policy_keeper(directory, hook, run.sac, args)
    final = len(run.curriculum.stages) - 1
    m = {"curriculum/stage": float(final), "curriculum/window_episodes": 1000.0,
         "curriculum/success_rate/hinge_track": 0.95, "curriculum/success_rate/operator": 0.97,
         "curriculum/success_rate/ramp": 0.99}
    other = jax.tree.map(lambda a: a + 1.0, run.actor_params)
    keep(100, {**m, "curriculum/stage": final - 1.0}, other)  # not the final stage yet
    assert not directory.exists()
    keep(200, m, run.actor_params)
    keep(300, {**m, "curriculum/success_rate/ramp": 0.94}, other)  # worst 0.94 < 0.95: kept
    record = json.loads((directory / "policy.json").read_text())
    assert (record["step"], record["score"], record["stage"], record["insertions"]) == (200, 0.95, final, [2])
    back = runs.load_run(directory)  # evaluate.py reads it as a policy dir
    assert back.step == 200 and back.stage_name(back.stage) == "11"
    for a, b in zip(jax.tree.leaves(run.actor_params), jax.tree.leaves(back.actor_params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    resumed = train_script.best_policy_keeper(directory, hook, run.sac, args)
    resumed(400, {**m, "curriculum/success_rate/hinge_track": 0.951}, other)  # 0.95 -> 0.951 beats it
    assert json.loads((directory / "policy.json").read_text())["step"] == 400
    resumed(500, m, run.actor_params)  # 0.95 no longer does
    assert json.loads((directory / "policy.json").read_text())["step"] == 400
    # curriculum_task1.py keeps no checkpoint: a new run there starts afresh (resume=False)
    fresh = runs.best_policy_keeper(directory, hook.final_stage_score, sac=run.sac, args=vars(args),
                                    task="task2", where=lambda: (final, []), resume=False)
    fresh(600, m, run.actor_params)
    record = json.loads((directory / "policy.json").read_text())
    assert (record["step"], record["score"], record["insertions"]) == (600, 0.95, [])
    assert fresh.best.step == 600
    # --keep-top 2: the two best chunks' actors in their own dirs, the worse one dropped
    top_dir = tmp_path / "top_policies"
    top = runs.best_policy_keeper(tmp_path / "b", hook.final_stage_score, sac=run.sac, args=vars(args),
                                  task="task2", where=lambda: (final, [2]), resume=False, top=2,
                                  top_dir=top_dir)
    for step, rate in ((100, 0.97), (200, 0.99), (300, 0.98), (400, 0.90), (500, float("nan"))):
        top(step, {**m, **{f"curriculum/success_rate/{hw}": rate
                           for hw in ("hinge_track", "operator", "ramp")}}, run.actor_params)
    assert sorted(d.name for d in top_dir.iterdir()) == ["step_200", "step_300"]
    assert [(round(v, 2), k) for v, k in top.top] == [(0.98, 300), (0.99, 200)]
    assert json.loads((top_dir / "step_300" / "policy.json").read_text())["score"] == pytest.approx(0.98)
    resumed = runs.best_policy_keeper(tmp_path / "b", hook.final_stage_score, sac=run.sac, args=vars(args),
                                      task="task2", where=lambda: (final, [2]), top=2, top_dir=top_dir)
    assert sorted(resumed.top) == sorted(top.top)  # a resumed train.py run reads them back
    with pytest.raises(ValueError, match="needs a top_dir"):
        runs.best_policy_keeper(tmp_path / "b", hook.final_stage_score, sac=run.sac, args={},
                                task="task2", where=lambda: (final, []), top=1)
    with pytest.raises(SystemExit, match="--keep-best and --keep-top need the installation env"):
        train_script.main(["--env", "pendulum", "--keep-best", "--run-dir", str(tmp_path / "p")])


@pytest.fixture(scope="module")
def final_evaluation(task2_loaded):
    """Two episodes per hardware of the final stage (one round of two envs), with the still-arm
    replay."""
    return runs.evaluate(task2_loaded, "final", episodes=2, num_envs=2, still_baseline=True)


def test_select_policy_evaluates_each_kept_actor_on_the_same_starts(task2_loaded, final_evaluation,
                                                                   tmp_path):
    # benchmarks/select_policy.py over a --keep-top dir: the run's env and compiled evaluation
    # reused (runs.with_policy); the run's own actor reproduces evaluate's rates on those starts
    run = task2_loaded
    top = tmp_path / "top"
    still = jax.tree.map(jnp.zeros_like, run.actor_params)  # tanh(0): UR5e-1 never moves
    for step, params in ((900, run.actor_params), (700, still)):
        runs.save_policy(top / f"step_{step}", sac=run.sac, args=run.record["args"], task="task2",
                         step=step, stage=11, insertions=[2], actor_params=params,
                         extra={"score": step / 1000})
    dirs = select_script.candidates([top])
    assert [d.name for d in dirs] == ["step_700", "step_900"]  # by env step
    result = select_script.select(dirs, episodes=2, num_envs=2, seed=0, base=run)
    rows = result["candidates"]
    assert [r["step"] for r in rows] == [700, 900] and rows[0]["score"] == 0.7
    assert rows[1]["success"] == {hw: r["success_rate"] for hw, r in final_evaluation["hardware"].items()}
    assert rows[0]["success"] == {"hinge_track": 0.0, "operator": 0.0, "ramp": 0.0}  # still: no success
    assert result["pick"] == max((0, 1), key=lambda i: (rows[i]["worst"], rows[i]["mean"]))
    assert "measure it on other starts" in select_script.format_selection(result)
    # --soup: the mean of the candidates' actors as one more candidate, on the same starts
    souped = select_script.select(dirs, episodes=2, num_envs=2, seed=0, base=run,
                                  soup=tmp_path / "soup")
    assert souped["candidates"][:2] == rows and souped["candidates"][2]["soup_of"] == [700, 900]
    soup = runs.with_policy(run, tmp_path / "soup")
    assert soup.step == 900 and soup.stage == 11
    for s, a in zip(jax.tree.leaves(soup.actor_params), jax.tree.leaves(run.actor_params)):
        np.testing.assert_allclose(s, a / 2, rtol=1e-6)  # the mean of the actor and zeros
    assert "     soup " in select_script.format_selection(souped)
    with pytest.raises(ValueError, match="a soup needs at least 2 policy dirs, got 1"):
        select_script.select(dirs[:1], base=run, soup=tmp_path / "soup1")
    other = dict(run.record["args"], approach_speed_limit=0.04)  # trained under a cap
    runs.save_policy(tmp_path / "other", sac=run.sac, args=other, task="task2", step=1, stage=11,
                     insertions=[2], actor_params=run.actor_params)
    with pytest.raises(ValueError, match="another run .*env flags differ"):
        runs.with_policy(run, tmp_path / "other")
    with pytest.raises(ValueError, match="neither a policy dir nor a dir of them"):
        select_script.candidates([tmp_path / "nothing"])


def test_evaluate_reports_every_hardware_of_the_stage(task2_loaded, final_evaluation):
    run = task2_loaded
    vectors = runs.stage_vectors(run, "final")
    assert list(vectors) == ["hinge_track", "operator", "ramp"]  # Task 2's final stage
    assert list(runs.stage_vectors(run, "1")) == ["hinge_track", "operator"]  # no ramp yet
    result = final_evaluation
    assert result["stage"] == "11" and result["episodes"] == 2
    for name, h in result["hardware"].items():
        assert h["episodes"] + h["invalid_starts"] == 2
        assert h["success_rate"] + sum(h["causes"].values()) == pytest.approx(1.0)
        # every collision names at least one pair; pairs only with collisions
        assert (sum(h["collisions"].values()) >= h["causes"].get("collision", 0.0) - 1e-9
                and (not h["collisions"] or "collision" in h["causes"]))
        # IK failures name the arm(s): each at most, together at least the no_ik share
        no_ik = h["causes"].get("no_ik", 0.0)
        assert all(0 < v <= no_ik + 1e-9 for v in h["ik_failures"].values())
        assert sum(h["ik_failures"].values()) >= no_ik - 1e-9
        assert 1 <= h["mean_length"] <= run.sac.episode_length
        lo, hi = h["success_ci95"]
        assert 0 <= lo <= h["success_rate"] <= hi <= 1
        # the splits by start partition the episodes and their successes
        for groups in h["by_start"].values():
            assert sum(g["episodes"] for g in groups.values()) == h["episodes"]
            assert sum(g["episodes"] * g["success_rate"] for g in groups.values()) == pytest.approx(
                h["episodes"] * h["success_rate"])
        assert set(h["by_start"]["ur2_moves"]) <= {"yes", "no"}
        # distance quartiles exactly where episodes ended so
        assert (h["collision_distance_mm"] is None) == ("collision" not in h["causes"])
        assert (h["cup_crash_distance_mm"] is None) == ("cup_crash" not in h["causes"])
    # same seed, same episodes; the still-arm replay leaves the policy's numbers alone
    again = runs.evaluate(run, "final", episodes=2, num_envs=2)
    assert again == {**result, "hardware": {name: {k: v for k, v in h.items() if k != "still_arm"}
                                            for name, h in result["hardware"].items()}}
    table = evaluate_script.format_result(result)
    assert "stage 11" in table and all(name in table for name in vectors)


def test_load_run_builds_the_env_with_changes(task2_run, task2_loaded, pendulum_run):
    run = runs.load_run(task2_run[0], env_changes={"approach_speed_limit": 0.03})
    assert run.env.config == dataclasses.replace(task2_loaded.env.config, approach_speed_limit=0.03)
    assert task2_loaded.env.config.approach_speed_limit == 0.0  # as the run trained
    assert run.step == task2_loaded.step and run.stage == task2_loaded.stage
    for a, b in zip(jax.tree.leaves(run.actor_params), jax.tree.leaves(task2_loaded.actor_params)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="not InstallationConfig fields"):
        runs.load_run(task2_run[0], env_changes={"speed_limit": 0.03})
    with pytest.raises(ValueError, match="approach_speed_limit must be"):
        runs.load_run(task2_run[0], env_changes={"approach_speed_limit": -1.0})
    with pytest.raises(ValueError, match="installation runs only"):
        runs.load_run(pendulum_run, env_changes={"approach_speed_limit": 0.03})
    # evaluate.py's flags for it: parsed as caps >= 0, absent ones left as the run trained
    args = evaluate_script._parser().parse_args(["d", "--approach-speed-limit", "0.04"])
    assert (args.approach_speed_limit, args.approach_angular_limit) == (0.04, None)
    with pytest.raises(SystemExit):
        evaluate_script._parser().parse_args(["d", "--approach-angular-limit", "-0.3"])


def test_crash_steps_reads_each_cup_crash(task2_run):
    # benchmarks/crash_steps.py replays final-stage starts and reads the step of every cup
    # crash. The env's scripted approach at 0.6 m/s (max_linear_speed; it slows to a quarter of
    # that, 0.15 m/s, near the connector) drives the cup into the hinge track faster than
    # crash_speed (0.05 m/s): each crash row's tool speed, recomputed there from a second physics
    # step, must exceed it, as the env's crash test requires, and the rows are the crash ends.
    crash_script = load("benchmarks/crash_steps.py")
    fast = runs.load_run(task2_run[0], env_changes={"max_linear_speed": 0.6})
    scripted = lambda params, state, key: fast.env.scripted_action(state, key, noise=0.0)  # noqa: E731
    result = crash_script.crash_steps(fast, "hinge_track", 2, 0, action_fn=scripted)
    rows = result["crashes"]
    assert len(rows) == result["ends"]["cup_crash"] >= 1, result["ends"]
    assert sum(result["ends"].values()) == 2
    for r in rows:
        assert r["speed"] > fast.env.config.crash_speed and 1 <= r["step"] <= fast.sac.episode_length
        assert r["distance_mm"] < 50 and len(r["speeds_before"]) == min(crash_script.HISTORY, r["step"] - 1)
        assert r["asked_speed"] > 0.1  # the scripted approach's floor, 0.15 m/s, before noise
    assert 0 <= result["into_face_faster"] <= len(rows)
    with pytest.raises(ValueError, match="not trained in the final stage"):
        crash_script.crash_steps(fast, "window", 2)
    assert "cup crashes in 2 episodes" in crash_script.format_crashes(result)


def test_still_baseline_replays_the_same_starts_with_a_still_arm(task2_loaded, final_evaluation):
    run = task2_loaded
    vector = runs.stage_vectors(run, "final")["hinge_track"]
    fn = runs._episode_fn(run.env, run.sac, True, 2, True)  # evaluate's cached compile
    key = jax.random.PRNGKey(3)
    moving = runs._rollouts(fn, run.actor_params, vector, 2, key)  # two rounds of two envs
    still = runs._rollouts(fn, run.actor_params, vector, 2, key, still=True)
    np.testing.assert_array_equal(moving["start_distance"], still["start_distance"])  # same starts
    assert len(set(np.round(moving["start_distance"], 6))) == 4  # four different starts
    # a still UR5e-1 keeps the tool where it started (up to the physics' settling)
    np.testing.assert_allclose(still["end_distance"], still["start_distance"], atol=2e-3)
    assert np.all(still["return"] != moving["return"])  # the policy did act in the other run

    # evaluate's numbers are those of the same rollouts replayed here (seed 0 with the
    # hardware's index folded in; the first hardware, hinge_track, the others take the same
    # code path): the policy's success and the still arm's collisions on the same valid starts
    from mjxassembly.envs.installation_task import FailureCause

    result = final_evaluation
    key_hw = jax.random.fold_in(jax.random.PRNGKey(0), 0)
    policy_run = runs._rollouts(fn, run.actor_params, vector, 1, key_hw)
    still_run = runs._rollouts(fn, run.actor_params, vector, 1, key_hw, still=True)
    valid = ~policy_run["reset_failed"]
    h = result["hardware"]["hinge_track"]
    assert h["invalid_starts"] == int((~valid).sum()) and h["episodes"] == int(valid.sum())
    assert h["success_rate"] == pytest.approx(float(policy_run["success"][valid].mean()))
    assert h["still_arm"]["collision_rate"] == pytest.approx(
        float(np.mean(still_run["cause"][valid] == FailureCause.COLLISION)))
    for name, h in result["hardware"].items():
        st = h["still_arm"]
        hit = st["collision_rate"] * h["episodes"]
        assert hit == pytest.approx(round(hit))
        # the policy's successes split over the starts where the still arm collides and the rest
        wins = sum(rate * n for rate, n in ((st["success_if_hit"], hit),
                                            (st["success_otherwise"], h["episodes"] - hit))
                   if rate is not None)
        assert wins == pytest.approx(h["success_rate"] * h["episodes"])
        assert (st["median_collision_step"] is None) == (hit == 0)
        q = h["collision_distance_mm"]
        assert (q is None) == ("collision" not in h["causes"])
        assert q is None or 0 <= q[0] <= q[1] <= q[2]
    assert "still UR5e-1 collides in" in evaluate_script.format_result(result)


def test_format_result_names_what_ended_the_episodes():
    h = {"episodes": 10, "invalid_starts": 1, "success_rate": 0.6, "success_ci95": (0.31, 0.83),
         "causes": {"collision": 0.2, "no_ik": 0.2}, "collisions": {"ur1-ur2": 0.2},
         "ik_failures": {"ur1": 0.1, "ur2": 0.1}, "mean_length": 40.0, "mean_return": 1.0,
         "collision_distance_mm": [20.0, 30.0, 40.0]}
    table = evaluate_script.format_result({"run_dir": "R", "step": 8, "deterministic": True,
                                           "stage": "8", "success_distance_mm": 15.0, "hardware": {"ramp": h}})
    line = next(l for l in table.splitlines() if l.startswith("ramp"))
    assert "60.0%" in line and "0.31-0.83" in line
    for part in ("collision 20.0%", "(ur1-ur2 20.0%)", "[no IK: ur1 10.0%, ur2 10.0%]",
                 "1 resets without a valid start", "20/30/40 mm"):
        assert part in line, (part, line)


def test_wilson_interval():
    # hand-computed: 8 of 10, z = 1.96 -> centre 0.7167, half-width 0.2265
    lo, hi = runs.wilson_interval(8, 10)
    assert lo == pytest.approx(0.4902, abs=1e-4) and hi == pytest.approx(0.9433, abs=1e-4)
    assert runs.wilson_interval(0, 5)[0] == 0.0 and runs.wilson_interval(5, 5)[1] == 1.0


def test_by_start_splits_the_outcomes_by_what_the_start_asked():
    res = {"success": np.array([True, False, True, True]),
           "target_screw": np.array([0, 1, 1, 0]),
           "ur2_travel": np.array([0.0, 0.2, 0.0005, 0.3])}  # 0.5 mm: UR5e-2 stays
    assert runs._by_start(res) == {
        "target_screw": {"0": {"episodes": 2, "success_rate": 1.0},
                         "1": {"episodes": 2, "success_rate": 0.5}},
        "ur2_moves": {"no": {"episodes": 2, "success_rate": 1.0},
                      "yes": {"episodes": 2, "success_rate": 0.5}},
    }
    table = runs.format_evaluation({
        "run_dir": "r", "step": 1, "deterministic": True, "stage": "11", "success_distance_mm": 15.0,
        "hardware": {"hinge_track": {"episodes": 4, "success_rate": 0.75, "success_ci95": (0.3, 0.95),
                                     "causes": {}, "mean_length": 30.0, "by_start": runs._by_start(res)}}})
    assert "by target screw: 0 100.0% of 2, 1 50.0% of 2" in table
    assert "by UR5e-2 moves: no 100.0% of 2, yes 50.0% of 2" in table


def test_the_shipped_task2_policy_fits_todays_env():
    # policies/task2 (README there): a policy dir trained on a GPU and committed. If the env's
    # observation or action changes, or the policy format does, this load is what breaks.
    from script_modules import ROOT

    run = runs.load_run(ROOT / "policies" / "task2", engine="c")
    assert run.record["task"] == "task2" and run.stage_name(run.stage) == "11"
    assert run.record["args"]["ur1_setback"] == 0.15 and len(run.record["soup_of"]) == 5
    assert (run.env.observation_size, run.env.action_size) == (234, 6)
    assert run.sac.hidden_sizes == (400, 300)
    a = np.asarray(run.policy(jnp.linspace(-1.0, 1.0, 2 * 234).reshape(2, 234)))
    assert a.shape == (2, 6) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
    assert runs.resolve_stage(run, "final") == run.stage  # evaluate.py's default is its stage
