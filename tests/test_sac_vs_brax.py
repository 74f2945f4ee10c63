"""benchmarks/sac_vs_brax.py --merge: result files of one-side calls pooled into one comparison
(no training here; the runs are written by hand), and its zero-action baseline."""

import dataclasses
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sac_fixtures import ScriptedEnv
from script_modules import load

from mjxassembly.sac import SACConfig

svb = load("benchmarks/sac_vs_brax.py")

SETTINGS = {"env": "installation", "steps": 32768, "num_envs": 256, "grad_updates": 32,
            "hidden": [400, 300], "seed": 0, "only": None, "repeats": 1, "out": None,
            "trace": None, "merge": None}


def _run(sps, cpu, final, all_chunks=None):
    run = {"steps_per_second": sps, "cpu_seconds_per_1k_steps": cpu, "final_eval_return": final,
           "curve": [[0, 0.0], [32768, final]]}
    if all_chunks is not None:  # ours also reports its rate with the prefill epochs
        run["steps_per_second_all_chunks"] = all_chunks
    return run


def _write(path, only, runs, device="gpu: NVIDIA H200", xla_flags=None, **changes):
    result = {"benchmark": "sac_vs_brax", "env": "installation", "device": device,
              "settings": {**SETTINGS, "only": only, "repeats": len(runs), **changes},
              only: {"runs": runs}}
    if xla_flags is not None:  # files before the thirty-eighth session have no such key
        result["xla_flags"] = xla_flags
    path.write_text(json.dumps(result))
    return str(path)


def test_merge_pools_one_side_calls_into_one_comparison(tmp_path, capsys):
    ours = _write(tmp_path / "ours.json", "ours", [_run(10_000.0, 0.20, -50.0, 12_000.0),
                                                   _run(11_000.0, 0.22, -40.0, 12_500.0)])
    brax = _write(tmp_path / "brax.json", "brax", [_run(9_000.0, 0.30, -70.0), _run(8_000.0, 0.32, -60.0)],
                  out="brax.json")  # where a call wrote its file does not matter
    out = tmp_path / "merged.json"
    result = svb.main(["--merge", ours, brax, "--out", str(out)])
    assert result["ours"]["steps_per_second_best"] == 11_000.0
    assert result["brax"]["steps_per_second_median"] == 8_500.0
    assert result["speedup_best_steps_per_second"] == pytest.approx(11_000 / 9_000)
    assert result["speedup_median_steps_per_second"] == pytest.approx(10_500 / 8_500)
    assert result["speedup_cpu_time"] == pytest.approx(0.30 / 0.20)
    assert result["ours"]["final_eval_return"] == [-50.0, -40.0]
    assert result["ours"]["steps_per_second_all_chunks_best"] == 12_500.0
    assert json.loads(out.read_text())["merged"] == [ours, brax]
    assert "1.22x by best steps/s, 1.24x by medians, 1.50x by CPU time" in capsys.readouterr().out


def test_merge_takes_the_finished_runs_of_a_file_cut_short(tmp_path):
    # a --repeats 2 job killed during Brax's first run: its file holds only partial_runs
    cut = tmp_path / "cut.json"
    cut.write_text(json.dumps({"benchmark": "sac_vs_brax", "env": "installation",
                               "device": "gpu: NVIDIA H200",
                               "settings": {**SETTINGS, "repeats": 2},
                               "partial_runs": {"ours": [_run(10_493.0, 0.22, -61.9, 10_326.0)],
                                                "brax": []}}))
    brax = _write(tmp_path / "brax.json", "brax", [_run(9_000.0, 0.3, -70.0)])
    result = svb.merge([str(cut), brax])
    assert result["ours"]["steps_per_second_best"] == 10_493.0
    assert result["speedup_best_steps_per_second"] == pytest.approx(10_493 / 9_000)
    alone = svb.merge([str(cut)])  # the cut file alone: ours summarised, no speed-up
    assert alone["ours"]["steps_per_second_best"] == 10_493.0
    assert "brax" not in alone and "speedup_best_steps_per_second" not in alone


def test_merge_refuses_files_run_with_other_settings_devices_or_xla_flags(tmp_path):
    ours = _write(tmp_path / "ours.json", "ours", [_run(10_000.0, 0.2, -50.0, 12_000.0)])
    other = _write(tmp_path / "brax.json", "brax", [_run(9_000.0, 0.3, -70.0)], num_envs=128)
    with pytest.raises(SystemExit):  # argparse's error: exit 2 with the message below
        svb.main(["--merge", ours, other])
    with pytest.raises(ValueError, match=r"brax.json was not run like .*ours.json: settings \['num_envs'\]"):
        svb.merge([ours, other])
    h100 = _write(tmp_path / "h100.json", "brax", [_run(9_000.0, 0.3, -70.0)], device="gpu: NVIDIA H100")
    with pytest.raises(ValueError, match="device 'gpu: NVIDIA H100' vs 'gpu: NVIDIA H200'"):
        svb.merge([ours, h100])
    # other XLA flags compiled other programs; a file without the key ran without any
    flags = "--xla_gpu_enable_command_buffer=FUSION,WHILE"
    graphs = _write(tmp_path / "graphs.json", "brax", [_run(9_000.0, 0.3, -70.0)], xla_flags=flags)
    with pytest.raises(ValueError, match=f"XLA_FLAGS '{flags}' vs ''"):
        svb.merge([ours, graphs])
    plain = _write(tmp_path / "plain.json", "brax", [_run(9_000.0, 0.3, -70.0)], xla_flags="")
    assert svb.merge([ours, plain])["xla_flags"] == ""


def test_merge_pools_other_seeds_older_files_and_retired_options_at_their_old_value(tmp_path):
    # each run keeps its seed; a file without an option added later (here --std-param) ran at
    # its default; --merged-passes and --grad-scan-unroll are gone: off / 1 pools, others do not
    # (they timed another step)
    ours = _write(tmp_path / "ours.json", "ours", [_run(10_000.0, 0.2, -50.0, 12_000.0)],
                  seed=[0, 1], std_param="log", merged_passes=False, grad_scan_unroll=1)
    brax = _write(tmp_path / "brax.json", "brax", [_run(9_000.0, 0.3, -70.0)], seed=[4])
    assert svb.merge([ours, brax])["speedup_best_steps_per_second"] == pytest.approx(10 / 9)
    merged = _write(tmp_path / "merged.json", "ours", [_run(9_500.0, 0.2, -50.0, 11_000.0)],
                    merged_passes=True)
    with pytest.raises(ValueError, match=r"settings \['merged_passes'\] differ"):
        svb.merge([brax, merged])
    unrolled = _write(tmp_path / "unrolled.json", "ours", [_run(9_500.0, 0.2, -50.0, 11_000.0)],
                      grad_scan_unroll=4)
    with pytest.raises(ValueError, match=r"settings \['grad_scan_unroll'\] differ"):
        svb.merge([brax, unrolled])
    softplus = _write(tmp_path / "softplus.json", "ours", [_run(9_500.0, 0.2, -50.0, 11_000.0)],
                      std_param="softplus")
    with pytest.raises(ValueError, match=r"settings \['std_param'\] differ"):
        svb.merge([brax, softplus])


def test_training_rate_counts_only_chunks_whose_epochs_all_update():
    # 4 chunks of 8,192 env steps at 256 envs, learning from 10,000 transitions (the GPU
    # installation A/B): an epoch updates once its insert brings the buffer to 10,000, so the
    # chunk starting at 8,192 (8,448 after its first insert) has prefill epochs and only the
    # last two count. Run seconds so far: a cheap prefill chunk, then 1 s per full chunk.
    chunks = [(8192, 0.1), (16384, 0.9), (24576, 1.9), (32768, 2.9)]
    assert svb.training_rate(chunks, 10_000, 256) == pytest.approx(16384 / 2.0)
    # the chunk starting at 9,744 fills the buffer to 10,000 with its first insert: it counts
    assert svb.training_rate([(9744, 0.1), (20000, 1.1)], 10_000, 256) == pytest.approx(10256 / 1.0)
    assert math.isnan(svb.training_rate([(9743, 0.1), (20000, 1.1)], 10_000, 256))
    # learning from the first transition: every chunk counts; none past the prefill: NaN
    assert svb.training_rate(chunks, 0, 256) == pytest.approx(32768 / 2.9)
    assert math.isnan(svb.training_rate([(8192, 0.1)], 10_000, 256))


def test_merge_refuses_ours_timed_with_its_prefill_epochs(tmp_path):
    # ours timed the old way (all chunks, prefill epochs included): not comparable
    old = _write(tmp_path / "old.json", "ours", [_run(10_945.0, 0.2, -53.0)])
    brax = _write(tmp_path / "brax9.json", "brax", [_run(9_071.0, 0.3, -69.0)])
    with pytest.raises(ValueError, match="old.json: ours was timed over all chunks"):
        svb.merge([old, brax])


def test_both_sides_report_the_evaluation_success_rate_of_an_env_with_a_success_flag(capsys):
    """Where the env has a ``success`` metric (1 at a successful last step), ours logs
    ``eval/success_rate`` and Brax's evaluator the sum of the flag over each episode's steps;
    both are read as the share of evaluation episodes that succeeded. Every 3-step episode of
    this env succeeds and an evaluation rollout lasts 6 steps, so both must read exactly 1:
    not 0 (a key misread) and not 2 (the second episode of a rollout counted too)."""
    import argparse

    from sac_fixtures import ScriptedEnv

    args = argparse.Namespace(
        steps=256, num_envs=4, grad_updates=1, batch_size=16, hidden=[8, 8], lr=1e-3,
        discount=0.99, tau=0.005, buffer_size=1024, learning_starts=32, obs_dtype="float32",
        num_evals=2, eval_envs=4, seed=0, outcomes=True, outcomes_fixed_order=False,
        **{name: getattr(SACConfig(), name) for name in svb.OUR_OPTIONS})  # ours: the defaults

    class KeepsMetrics(ScriptedEnv):  # as the installation env: the metrics' keys stay those
        def reset(self, rng):  # of its input (Brax's evaluator adds "reward"), and it has
            state = super().reset(rng)  # a failure cause (none here: every episode succeeds)
            return state.replace(metrics={**state.metrics, "failure_cause": jnp.zeros(())})

        def step(self, state, action):
            nxt = super().step(state, action)
            return nxt.replace(metrics={**state.metrics, **nxt.metrics})

    env = KeepsMetrics(episode_steps=3, success_prob=1.0)
    for run in (svb.run_ours, svb.run_brax):
        result = run(env, 6, args)
        steps, rates = zip(*result["success_curve"])
        assert steps[-1] == 256 and len(rates) >= 2, run.__name__
        assert all(r == 1.0 for r in rates), (run.__name__, rates)
        # --outcomes: each side's final policy played on fresh episodes, which all succeed
        outcomes = result["outcomes"]
        assert outcomes["episodes"] == 4 and outcomes["length_mean"] == 3.0, run.__name__
        assert outcomes["ends"]["success"] == 1.0, (run.__name__, outcomes)
        # and each progress line on stderr carries it, for a run cut off before its summary
        side = run.__name__.split("_")[1]
        lines = [l for l in capsys.readouterr().err.splitlines() if l.startswith(f"  [{side}] env step 256 ")]
        assert lines and lines[-1].endswith("success 1.00"), lines
        assert 0 < outcomes["abs_action_mean"] <= 1


def test_each_seed_runs_both_sides_and_the_learning_is_summarised_over_seeds(tmp_path, monkeypatch, capsys):
    """``--seed 0 1 2``: every seed trains each side once (with that seed), the runs carry
    their seed, each run is in ``--out`` before the next starts (a job cut short keeps it), and
    each side's learning is summarised over them (mean and population std of the final return;
    the final success's mean, the runs with any successful evaluation and where each first
    learned)."""
    calls, saved = [], []
    out = tmp_path / "r.json"

    def fake(side, returns, successes):
        def run(env, episode_length, args, window):
            calls.append((side, args.seed))
            partial = json.loads(out.read_text())["partial_runs"] if out.exists() else {}
            saved.append(sum(len(r) for r in partial.values()))
            success = successes[args.seed]
            got = {"steps_per_second": 1000.0, "steps_per_second_all_chunks": 900.0,
                   "cpu_seconds_per_1k_steps": 0.2, "final_eval_return": returns[args.seed],
                   "curve": [[0, 0.0], [64, returns[args.seed]]],
                   "success_curve": [[0, success[2] if len(success) > 2 else 0.0],
                                     [32, success[0]], [64, success[1]]]}
            if side == "ours":  # as with --outcomes: the final policy's episodes
                got["outcomes"] = {"episodes": 4, "return_mean": returns[args.seed], "length_mean": 10.0,
                                   "abs_action_mean": 0.1,
                                   "ends": {"success": success[1], "timeout": 1.0 - success[1]}}
                got["outcomes_fixed_order"] = {**got["outcomes"], "return_mean": returns[args.seed] - 1.0}
            return got
        return run

    monkeypatch.setattr(svb, "_env", lambda name, success_scale, connector_order: (None, 100))
    monkeypatch.setattr(svb, "run_ours", fake("ours", [1.0, 3.0, 5.0], [(0, 0), (0.5, 0), (0, 1)]))
    # Brax's seed 0: its untrained policy's evaluation at env step 0 succeeds, which is not learning
    monkeypatch.setattr(svb, "run_brax", fake("brax", [0.0, 0.0, 6.0], [(0, 0, 1.0), (0, 0), (0, 0.25)]))
    result = svb.main(["--seed", "0", "1", "2", "--steps", "64", "--out", str(out)])
    assert calls == [("ours", 0), ("brax", 0), ("ours", 1), ("brax", 1), ("ours", 2), ("brax", 2)]
    assert saved == [0, 1, 2, 3, 4, 5]
    assert [r["seed"] for r in result["ours"]["runs"]] == [0, 1, 2]
    ours, brax = result["ours"]["learning"], result["brax"]["learning"]
    assert ours["final_return_mean"] == 3.0 and math.isclose(ours["final_return_std"], math.sqrt(8 / 3))
    assert (ours["final_success_mean"], ours["runs_with_success"]) == (pytest.approx(1 / 3), 2)
    assert (brax["final_success_mean"], brax["runs_with_success"]) == (pytest.approx(0.25 / 3), 1)
    # learned: an evaluation at >= half success (ours' seed 1 at exactly 0.5 counts, Brax's 0.25 not)
    assert (ours["runs_learned"], brax["runs_learned"]) == (2, 0)
    assert (ours["learned_at"], brax["learned_at"]) == ([None, 32, 64], [None, None, None])
    assert result["learned_fisher_p"] == pytest.approx(0.4)  # 2 of 3 against 0 of 3
    # the final policies' outcomes pooled over the side's runs (seed 2's ended in success)
    assert result["ours"]["outcomes"]["ends"] == {"success": pytest.approx(1 / 3), "timeout": pytest.approx(2 / 3)}
    assert result["ours"]["outcomes"]["return_mean"] == 3.0 and "outcomes" not in result["brax"]
    printed = capsys.readouterr().out
    assert "final policies (3 runs), 12 episodes: return 3.0, length 10.0, mean |a| 0.10; ends success 0.33" in printed
    assert "the same, connector rows in a fixed order (3 runs), 12 episodes: return 2.0" in printed
    assert result["ours"]["outcomes_fixed_order"]["return_mean"] == 2.0
    assert "runs with a successful eval episode 2, runs that learned 2 (first at env step -, 32, 64)" in printed
    assert "ours 2 of 3, brax 0 of 3, Fisher's exact test two-sided p = 0.40" in printed


def test_fisher_p_is_the_two_sided_exact_test():
    # hand values: 0 of 36 against 2 of 13 (the hypergeometric tail, both sides) and equal rates
    assert svb.fisher_p(0, 36, 2, 13) == pytest.approx(0.06633, abs=1e-5)
    assert svb.fisher_p(1, 4, 1, 4) == pytest.approx(1.0)


def test_zero_action_baseline_scores_a_policy_that_never_acts(monkeypatch, capsys):
    # ScriptedEnv: 2-step episodes, reward -|a - u| with u ~ U(0, 1) drawn at reset, success
    # where u < 0.5. Zero actions over a 5-step limit: the episode ends at its first done, so
    # return -2u and success u < 0.5 (the env's steps after its end do not count)
    env = ScriptedEnv(episode_steps=2, success_prob=0.5)
    args = svb._with_seed(svb._parser().parse_args(["--eval-envs", "64", "--hidden", "8"]), 7)
    got = svb.zero_action_baseline(env, 5, args)
    u = np.asarray(jax.vmap(env.reset)(jax.random.split(svb._outcome_key(args), 64)).pipeline_state[:, 0])
    assert got["episodes"] == 64
    assert got["return_mean"] == pytest.approx(-2 * u.mean(), rel=1e-5)
    assert got["return_std"] == pytest.approx(2 * u.std(), rel=1e-4)
    assert got["success"] == pytest.approx((u < 0.5).mean()) and 0 < got["success"] < 1
    # main reports it next to the runs (here a stand-in for ours on Pendulum, no success flag)
    monkeypatch.setattr(svb, "run_ours", lambda env, episode_length, args, window: {
        "steps_per_second": 1.0, "steps_per_second_all_chunks": 1.0, "cpu_seconds_per_1k_steps": 1.0,
        "final_eval_return": 0.0, "curve": [[64, 0.0]], "success_curve": None})
    result = svb.main(["--only", "ours", "--steps", "64", "--learning-starts", "8", "--eval-envs", "3",
                       "--seed", "7", "--hidden", "8", "--zero-action-baseline"])
    base = result["zero_action_baseline"]
    assert base["episodes"] == 3 and "success" not in base
    assert base["return_mean"] < 0  # Pendulum's costs
    assert "zero-action policy (never acts), 3 episodes: return" in capsys.readouterr().out


class _EndingEnv(ScriptedEnv):
    """ScriptedEnv with the installation env's end metrics: an episode that does not succeed
    ends in a collision (`FailureCause.COLLISION`), and the tool is ``u`` m from a connector."""

    def reset(self, rng):
        state = super().reset(rng)
        return state.replace(metrics={**state.metrics, "failure_cause": jnp.zeros(())})

    def step(self, state, action):
        nxt = super().step(state, action)
        failed = nxt.done * (1.0 - nxt.metrics["success"])
        return nxt.replace(metrics={**nxt.metrics, "failure_cause": 2.0 * failed})

    def connector_distance(self, state):
        return state.pipeline_state[0]


def test_episode_outcomes_tell_how_episodes_end_and_how_close_they_come():
    from mjxassembly.envs.installation_task import FailureCause

    # END_NAMES[1:6] are the failure causes' codes 1-5
    assert svb.END_NAMES[1:6] == tuple(c.name.lower() for c in FailureCause if c != FailureCause.NONE)
    env, key = _EndingEnv(episode_steps=3, success_prob=0.5), jax.random.PRNGKey(3)
    u = np.asarray(jax.vmap(env.reset)(jax.random.split(key, 32)).pipeline_state[:, 0])
    got = svb.episode_outcomes(env, 10, lambda p, s: jnp.full(s.obs.shape[:-1] + (1,), p), 0.25, key, 32)
    assert got["episodes"] == 32 and got["length_mean"] == 3.0  # the first done ends an episode
    assert got["return_mean"] == pytest.approx(-3 * np.abs(0.25 - u).mean(), rel=1e-5)
    assert got["abs_action_mean"] == pytest.approx(0.25)
    assert got["abs_action_by_entry"] == got["action_by_entry"] == [pytest.approx(0.25)]
    assert got["saturated_by_entry"] == got["change_by_entry"] == [0.0]  # a constant action
    assert got["ends"]["success"] == pytest.approx((u < 0.5).mean()) and 0 < got["ends"]["success"] < 1
    assert got["ends"]["collision"] == pytest.approx((u >= 0.5).mean())
    assert sum(got["ends"].values()) == pytest.approx(1.0)
    assert got["closest_mm"] == pytest.approx(1e3 * u.mean(), rel=1e-5) == got["last_mm"]
    assert got["success"] == got["ends"]["success"]
    # an episode longer than the limit is still running at its end; an env with a success flag
    # but no failure cause or distance gives the return, length, |a| and success only
    # (and an action at the bound counts as saturated, its sign kept)
    cut = svb.episode_outcomes(env, 2, lambda p, s: jnp.full(s.obs.shape[:-1] + (1,), -1.0), (), key, 32)
    assert cut["ends"]["running"] == 1.0 and cut["length_mean"] == 2.0
    assert cut["action_by_entry"] == [-1.0] and cut["saturated_by_entry"] == [1.0]
    # a policy that flips its sign every step jumps by 2 between steps, never at an episode's first
    flip = lambda p, s: jnp.where(s.pipeline_state[:, 1:2] % 2 == 0, 0.5, -0.5)  # noqa: E731
    dither = svb.episode_outcomes(env, 10, flip, (), key, 32)
    assert dither["change_by_entry"] == [pytest.approx(1.0)]  # 3 steps: +0.5, -0.5, +0.5
    assert dither["action_by_entry"] == [pytest.approx(0.5 / 3)] and dither["abs_action_by_entry"] == [0.5]
    zero = lambda p, s: jnp.zeros(s.obs.shape[:-1] + (1,))  # noqa: E731
    plain = svb.episode_outcomes(ScriptedEnv(episode_steps=2), 5, zero, (), key, 4)
    assert set(plain) == {"episodes", "return_mean", "return_std", "length_mean", "abs_action_mean",
                          "success", *svb.ACTION_STATS}
    pooled = svb.pool_outcomes([got, cut])
    assert pooled["episodes"] == 64 and pooled["length_mean"] == 2.5
    assert pooled["ends"]["running"] == 0.5
    assert pooled["abs_action_by_entry"] == [pytest.approx(0.625)] and pooled["saturated_by_entry"] == [0.5]
    assert "ends success" in svb.describe_outcomes(got) and "closest" in svb.describe_outcomes(got)


def test_final_policy_outcomes_also_play_the_fixed_order_env_when_asked():
    class Reordered(_EndingEnv):  # stands in for the installation stage's with_connector_order
        def with_connector_order(self, order):
            assert order == "fixed"
            return _EndingEnv(episode_steps=2, success_prob=0.0)

    env = Reordered(episode_steps=3, success_prob=1.0)
    act = lambda p, s: jnp.zeros(s.obs.shape[:-1] + (1,))  # noqa: E731
    args = svb._with_seed(svb._parser().parse_args(["--eval-envs", "4", "--outcomes"]), 5)
    assert set(svb.final_policy_outcomes(env, 10, act, (), args)) == {"outcomes"}
    args.outcomes_fixed_order = True
    got = svb.final_policy_outcomes(env, 10, act, (), args)
    assert got["outcomes"]["ends"]["success"] == 1.0 and got["outcomes"]["length_mean"] == 3.0
    assert got["outcomes_fixed_order"]["ends"]["collision"] == 1.0  # the other env's episodes
    assert got["outcomes_fixed_order"]["length_mean"] == 2.0


def test_trace_keeps_a_sides_split_when_the_other_side_never_ends(tmp_path, monkeypatch):
    """``--trace``: ours' op table and chunk HLO are written as soon as its traced run ends, and
    its report is in the partial ``--out`` file, so a job cut off during Brax's run (as on the
    device in the thirty-ninth session) keeps them."""
    trace_split = load("benchmarks/trace_split.py")

    def cut(env, episode_length, args, window):
        window.at(48)  # the profiler is running when the device time runs out
        raise RuntimeError("device time ran out")

    monkeypatch.setattr(svb, "run_brax", cut)
    out = tmp_path / "r.json"
    with pytest.raises(RuntimeError, match="device time"):
        svb.main(["--env", "pendulum", "--steps", "64", "--num-envs", "2", "--grad-updates", "1",
                  "--learning-starts", "16", "--num-evals", "2", "--eval-envs", "2", "--hidden", "8",
                  "--trace", str(tmp_path / "trace"), "--out", str(out)])
    report = json.loads(out.read_text())["trace"]["ours"]
    assert report["window"] == [32, 64]  # the second chunk: its epochs all run gradient steps
    assert report["total"]["launches_per_1k"] > 0 and report["chunk_scopes"]
    split = trace_split.saved_split(str(tmp_path / "trace" / "ours"), svb.EPOCH_SCOPES)
    (module, table), = split.items()  # the training chunk, split again from the saved files
    assert {"env_step", "critic_update", "actor_update"} <= set(table["scopes"]), table["scopes"].keys()
    assert set(report["chunk_scopes"][module]) == set(table["scopes"])


def test_success_scale_and_connector_order_reach_the_env_of_both_sides_and_bad_values_are_refused(monkeypatch, capsys):
    seen, build = [], svb._env

    def env(name, success_scale, connector_order):
        seen.append((name, success_scale, connector_order))
        raise SystemExit(0)  # nothing to train here

    monkeypatch.setattr(svb, "_env", env)
    for argv in (["--env", "installation", "--success-scale", "2"],
                 ["--env", "installation", "--connector-order", "sorted"]):
        with pytest.raises(SystemExit):
            svb.main(argv)
    assert seen == [("installation", 2.0, "shuffle"), ("installation", 1.0, "sorted")]
    for bad in (["--env", "pendulum", "--success-scale", "2"], ["--env", "installation", "--success-scale", "0"],
                ["--env", "pendulum", "--connector-order", "sorted"],
                ["--env", "installation", "--connector-order", "fixed", "--outcomes", "--outcomes-fixed-order"]):
        with pytest.raises(SystemExit) as e:
            svb.main(bad)
        assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--success-scale is the installation env's" in err and "must be positive, got 0.0" in err
    assert "--connector-order is the installation env's" in err
    assert "already train with --connector-order fixed" in err
    # the env itself: the success term scaled in its config, nothing else changed
    from mjxassembly.envs.installation_task import RewardConfig

    built, _ = build("installation", 2.0)
    assert built.env.config.reward_config == RewardConfig(success_scale=2.0)
    assert build("installation", 1.0, "sorted")[0].env.config.connector_order == "sorted"
    # --outcomes-fixed-order's env: the same stage, only the connector rows' order changed
    fixed = built.with_connector_order("fixed")
    assert fixed.env.config == dataclasses.replace(built.env.config, connector_order="fixed")
    assert built.env.config.connector_order == "shuffle" and fixed.vector is built.vector
    for bad in (["--env", "installation", "--outcomes-fixed-order"],
                ["--env", "pendulum", "--outcomes", "--outcomes-fixed-order"]):
        with pytest.raises(SystemExit) as e:
            svb.main(bad)
        assert e.value.code == 2
    assert "--outcomes-fixed-order goes with --outcomes on the installation env" in capsys.readouterr().err


@pytest.mark.parametrize("steps, num_envs, evals", [(4000, 4, 4), (1_000_000, 8, 16), (1000, 3, 7)])
def test_ours_evaluates_at_every_report(steps, num_envs, evals):
    """The interval is one chunk's env steps, so each of the --num-evals reports evaluates, also
    where the steps do not divide (1M over 8 envs and 16 evaluations: chunks of 62,496 env steps,
    where an interval of 62,500 skipped every other report)."""
    args = svb._parser().parse_args(["--steps", str(steps), "--num-envs", str(num_envs),
                                     "--num-evals", str(evals)])
    args.seed = 0  # main hands each run one seed of the list
    config = svb._our_config(ScriptedEnv(), 100, args)
    chunk_steps = config.epochs_per_chunk * num_envs
    assert config.eval_interval == chunk_steps
    assert steps // chunk_steps >= evals  # --num-evals reports (or more) before the end
