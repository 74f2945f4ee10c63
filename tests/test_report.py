"""Logging sinks, training plots and the train.py CLI."""

import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
from pathlib import Path

import jax
import pytest
from script_modules import load

from mjxassembly import report

train_script = load("train.py")

ROOT = Path(__file__).resolve().parent.parent


def test_csv_sink_widens_its_header_and_survives_a_resume(tmp_path):
    path = tmp_path / "m.csv"
    sink = report.CSVSink(path)
    sink(100, {"training/critic_loss": 2.0, "training/episodes": 3})
    sink(200, {"training/critic_loss": 1.0, "training/episodes": 7, "eval/episode_reward": -150.0})
    report.CSVSink(path)(300, {"training/critic_loss": 0.5, "training/episodes": 9})
    data = report.read_csv(path)
    assert data["step"] == [100.0, 200.0, 300.0]
    assert data["training/critic_loss"] == [2.0, 1.0, 0.5]
    assert math.isnan(data["eval/episode_reward"][0]) and data["eval/episode_reward"][1] == -150.0


def test_a_resume_from_an_older_checkpoint_drops_the_rows_it_trains_again(tmp_path):
    path = tmp_path / "m.csv"
    sink = report.CSVSink(path)
    for step in (100, 200, 300):
        sink(step, {"training/episodes": step / 10})
    report.CSVSink(path, keep_until=200)(300, {"training/episodes": 31.0})  # checkpoint at 200
    data = report.read_csv(path)
    assert data["step"] == [100.0, 200.0, 300.0] and data["training/episodes"] == [10.0, 20.0, 31.0]


def test_train_cli_merges_the_curriculum_events_of_a_resumed_run(tmp_path):
    path = tmp_path / "curriculum_events.json"
    first = [{"event": "start", "env_steps": 100, "stage": 0},
             {"event": "advance", "env_steps": 300, "stage": 1},
             {"event": "advance", "env_steps": 500, "stage": 2}]  # after the checkpoint at 400
    train_script._write_events(path, first, None)
    second = [{"event": "start", "env_steps": 450, "stage": 1},
              {"event": "advance", "env_steps": 550, "stage": 2}]
    train_script._write_events(path, second, 400)
    events = json.loads(path.read_text())
    assert [(e["event"], e["env_steps"]) for e in events] == [
        ("start", 100), ("advance", 300), ("resume", 450), ("advance", 550)]


def test_plots_like_the_thesis_figures(tmp_path):
    sink = report.CSVSink(tmp_path / "m.csv")
    for i in range(1, 6):
        sink(1000 * i, {
            "training/episodes": 100 * i, "training/success_rate": 0.2 * i,
            "training/episode_reward": -10.0 / i, "training/actor_loss": 1.0 / i,
            "training/critic_loss": 2.0 / i,
        })
    paths = report.plot_sac_training(tmp_path / "m.csv", tmp_path, title="test")
    assert sorted(p.name for p in paths) == ["loss.png", "mean_reward.png", "success_rate.png"]
    assert all(p.stat().st_size > 5000 for p in paths)


def test_figures_show_single_evaluations_and_mark_stage_changes(tmp_path):
    # Five chunks; one evaluation at the fourth; the curriculum moves from stage 1 to stage 2
    # at the third chunk (episodes 300) and to the inserted stage 2.5 at the fifth (500).
    sink = report.CSVSink(tmp_path / "m.csv")
    stages = [1.0, 1.0, 2.0, 2.0, 2.5]
    for i in range(1, 6):
        row = {
            "training/episodes": 100 * i, "training/success_rate": 0.1 * i,
            "training/episode_reward": float(i), "training/actor_loss": 1.0,
            "training/critic_loss": 2.0, "curriculum/stage_number": stages[i - 1],
        }
        if i == 4:
            row.update({"eval/episode_reward": 7.0, "eval/success_rate": 0.5})
        sink(1000 * i, row)
    xlabel, figures = report.sac_training_figures(report.read_csv(tmp_path / "m.csv"))
    assert xlabel == "episodes"
    by_name = {f.name: f for f in figures}
    for name, key_value in (("success_rate.png", 0.5), ("mean_reward.png", 7.0)):
        fig = by_name[name]
        (ev,) = [s for s in fig.series if s.label.startswith("evaluation")]
        points = [(x, y) for x, y in zip(ev.x, ev.y) if not math.isnan(y)]
        assert points == [(400.0, key_value)]
        assert "o" in ev.style  # a single evaluation point is drawn as a marker
        assert fig.stages == ((300.0, 500.0), ("stage 2", "stage 2.5"))
    paths = report.plot_sac_training(tmp_path / "m.csv", tmp_path)
    assert sorted(p.name for p in paths) == ["loss.png", "mean_reward.png", "success_rate.png"]


def test_fan_out_calls_every_sink_in_order():
    calls = []
    sink = report.fan_out(lambda s, m: calls.append(("a", s)), None, lambda s, m: calls.append(("b", s)))
    sink(5, {})
    assert calls == [("a", 5), ("b", 5)]


def test_train_cli_help():
    out = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), "--help"], capture_output=True, text=True,
        timeout=120,
    )
    assert out.returncode == 0
    for flag in ("--task", "--env", "--steps", "--run-dir", "--resume", "--engine", "--num-envs"):
        assert flag in out.stdout


def test_train_cli_stop_request_handles_sigint_and_sigterm():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    stop = train_script.StopRequest()
    with stop.installed():
        assert not stop()
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop() and stop.signal == signal.SIGTERM
    # a first Ctrl-C asks for a stop (no KeyboardInterrupt, unlike Python's default handler);
    # a second one stops at once
    stop = train_script.StopRequest()
    with stop.installed():
        os.kill(os.getpid(), signal.SIGINT)
        assert stop() and stop.signal == signal.SIGINT
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert {s: signal.getsignal(s) for s in before} == before


def test_train_cli_target_entropy_reaches_the_sac_config():
    parser = train_script._parser()
    default = train_script._sac_config(parser.parse_args([]), "installation", "cpu")
    assert default.target_entropy is None  # the trainer then uses -|A| = -6
    set_ = train_script._sac_config(parser.parse_args(["--target-entropy", "-3"]), "installation", "cpu")
    assert set_.target_entropy == -3.0


def test_train_cli_and_benchmarks_build_the_same_sac_config():
    # train.py and benchmarks/sac_run.py both build from mjxassembly.sac.presets.sac_config:
    # the same flags give the same SAC, apart from the benchmark's whole-chunk rounding and
    # its 10 evaluations.
    from mjxassembly.sac import presets

    sac_run = load("benchmarks/sac_run.py")

    args = train_script._parser().parse_args(["--steps", "4000", "--num-envs", "4", "--hidden", "64", "64"])
    cli = train_script._sac_config(args, "installation", "cpu")
    bench = sac_run.installation_sac_config(4000, 4, gpu=False, hidden=(64, 64))
    assert (cli.num_envs, cli.grad_updates_per_step, cli.epochs_per_chunk) == (4, 4, 50)
    assert cli.learning_starts == 2000 and cli.eval_interval == 200 and bench.eval_interval == 400
    # every other field equal (the chunking differs: 20 reports vs 100, rounded to whole
    # chunks; the benchmarks write no checkpoints)
    differ = {"num_timesteps", "epochs_per_chunk", "eval_interval", "checkpoint_interval"}
    cli_fields = {k: v for k, v in dataclasses.asdict(cli).items() if k not in differ}
    bench_fields = {k: v for k, v in dataclasses.asdict(bench).items() if k not in differ}
    assert cli_fields == bench_fields
    assert cli_fields["hidden_sizes"] == (64, 64)
    lr = train_script._sac_config(train_script._parser().parse_args(["--lr", "1e-3"]), "installation", "cpu")
    assert (lr.learning_rate, lr.alpha_learning_rate) == (1e-3, 1e-3)
    with pytest.raises(TypeError, match="unknown SACConfig fields"):
        presets.sac_config(presets.INSTALLATION, "cpu", 4000, hiden_sizes=(64,))
    with pytest.raises(ValueError, match="'gpu' or 'cpu'"):
        presets.sac_config(presets.INSTALLATION, "tpu", 4000)


def test_train_cli_approach_flags_reach_the_env(tmp_path, capsys, monkeypatch):
    # --approach-penalty W (InstallationConfig.approach_penalty): a reward flag a --fork may
    # change; it, the speed caps and --singularity-penalty refuse a negative or NaN value at
    # parsing, before a fork copies anything; runs.installation_env hands the approach settings
    # to the config, and an older run's args without them build them off.
    from mjxassembly import runs
    from mjxassembly.envs import installation

    assert "approach_penalty" in train_script.FORK_FLAGS
    assert vars(train_script._parser().parse_args([]))["approach_penalty"] == 0.0
    given = train_script._given_flags(["--fork", "a", "--run-dir", "b", "--approach-penalty", "0.5"])
    assert given - train_script._FORK_OWN == {"approach_penalty"}
    for flag in ("--approach-penalty", "--approach-speed-limit", "--approach-angular-limit",
                 "--singularity-penalty"):
        for bad in ("-1", "nan"):
            with pytest.raises(SystemExit):
                train_script.main(["--fork", str(tmp_path / "src"), "--run-dir", str(tmp_path / "new"),
                                   flag, bad])
            assert f"argument {flag}: must be a finite number >= 0" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()
    monkeypatch.setattr(installation, "InstallationEnv", lambda config: config)  # no scene build
    old = {"engine": "c", "connector_order": "shuffle", "shaping_target": "best"}
    assert runs.installation_env(old).approach_penalty == 0.0
    assert runs.installation_env(old).approach_speed_limit == 0.0
    assert runs.installation_env({**old, "approach_penalty": 1.5}).approach_penalty == 1.5
    assert runs.installation_env({**old, "approach_speed_limit": 0.04}).approach_speed_limit == 0.04
    assert runs.installation_env({**old, "approach_angular_limit": 0.3}).approach_angular_limit == 0.3
    with pytest.raises(ValueError, match="approach_penalty must be a number >= 0"):
        runs.installation_env({**old, "approach_penalty": -1.0})


def test_train_cli_fork_continues_a_checkpoint_in_a_new_run_dir(tmp_path):
    # train.py --fork SRC --fork-step S --run-dir NEW: NEW starts from SRC's checkpoint S. With
    # no flag changed, forking at 200 and training to 400 gives SRC's own 400-step actor
    # bitwise (the resume is exact); a flag that would change the training state is refused;
    # the reward flags of an installation run reach the fork's config.
    import numpy as np

    from mjxassembly.memory import SACCheckpointer

    src, new = tmp_path / "src", tmp_path / "new"
    common = ["--env", "pendulum", "--num-envs", "4", "--learning-starts", "100",
              "--eval-interval", "200", "--checkpoint-interval", "200", "--no-plots"]
    assert train_script.main(common + ["--steps", "400", "--run-dir", str(src)]) == 0
    with pytest.raises(SystemExit, match="--hidden cannot change in a fork"):
        train_script.main(["--fork", str(src), "--run-dir", str(tmp_path / "x"), "--hidden", "8"])
    with pytest.raises(SystemExit, match="need an installation run"):
        train_script.main(["--fork", str(src), "--run-dir", str(tmp_path / "x"),
                           "--singularity-penalty", "1"])
    with pytest.raises(SystemExit, match="holds checkpoints at env steps 200, 400"):
        train_script.main(["--fork", str(src), "--fork-step", "300", "--run-dir", str(tmp_path / "x")])
    assert not (tmp_path / "x").exists()
    assert train_script.main(["--fork", str(src), "--fork-step", "200", "--run-dir", str(new),
                              "--steps", "400", "--no-plots"]) == 0
    record = json.loads((new / "config.json").read_text())
    assert record["forked_from"] == {"run_dir": str(src), "env_steps": 200, "changed": {}}
    assert report.read_csv(new / "metrics.csv")["step"] == report.read_csv(src / "metrics.csv")["step"]
    # the source's TensorBoard events came along (the resume's purge hides those after 200),
    # next to the fork's own
    src_events = {p.name for p in (src / "tb").iterdir()}
    assert src_events and src_events < {p.name for p in (new / "tb").iterdir()}
    actors = []
    for run in (src, new):
        ckpt = SACCheckpointer(run / "checkpoints")
        actors.append(ckpt.restore_parts((("actor_params",),), step=400)[1]["actor_params"])
        ckpt.close()
    leaves = [jax.tree.leaves(a) for a in actors]
    assert len(leaves[0]) > 0
    for a, b in zip(*leaves):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(SystemExit, match="already holds a run"):
        train_script.main(["--fork", str(src), "--run-dir", str(new)])

    # The reward flags of an installation run change in the fork's config.json, which is what
    # --resume rebuilds the env from (runs.installation_env); the source's stays as it was.
    # (src relabelled as an installation run: fork_run copies, it trains nothing.)
    inst = tmp_path / "inst"
    inst.mkdir()
    (inst / "checkpoints").symlink_to(src / "checkpoints")
    src_record = json.loads((src / "config.json").read_text())
    src_record["args"] = {**src_record["args"], "env": "installation"}
    (inst / "config.json").write_text(json.dumps(src_record))
    given = train_script._given_flags(["--fork", "a", "--run-dir", "b", "--singularity-penalty", "0.5",
                                       "--reward", "r2", "--steps", "10", "--approach-penalty", "1"])
    assert given - train_script._FORK_OWN == {"singularity_penalty", "reward", "approach_penalty"}
    changed = {"singularity_penalty": 0.5, "reward": "r2", "approach_penalty": 1.0}
    assert train_script.fork_run(inst, tmp_path / "inst_fork", None, changed) == 400
    forked = json.loads((tmp_path / "inst_fork" / "config.json").read_text())
    assert forked["forked_from"] == {"run_dir": str(inst), "env_steps": 400, "changed": changed}
    assert forked["args"] == {**src_record["args"], **changed}
    assert json.loads((inst / "config.json").read_text()) == src_record
    assert (tmp_path / "inst_fork" / "checkpoints" / "400").is_dir()
