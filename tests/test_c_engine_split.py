"""benchmarks/c_engine_split.py: the c engine's call split into its serial and parallel parts."""

import pytest
from script_modules import load

from mjxassembly import physics

split_script = load("benchmarks/c_engine_split.py")


def test_split_times_each_part_and_restores_the_engine(tmp_path):
    scene = split_script.load_scene("installation")
    model = physics.make_model(scene.xml, engine="c", contact_groups=scene.contact_groups, nthread=2)
    eng = model._impl
    r = split_script.split(model, batch=8, calls=2, substeps=2, repeats=1)
    assert r["batch"] == 8 and r["threads"] == 2
    for k in ("call_s", "jax_side_s", "host_s", "host_serial_s", "rollout_s"):
        assert r[k] > 0, k
    # the cached pool call leaves only numpy work: cheaper than _host with the physics
    assert r["host_serial_s"] < r["host_s"]
    assert r["serial_s"] == pytest.approx(r["jax_side_s"] + r["host_serial_s"])
    assert r["serial_us_per_env"] == pytest.approx(1e6 * r["serial_s"] / 8)
    # the engine steps for real again afterwards
    assert "_host" not in vars(eng) and "rollout" not in vars(eng._batch)
    with pytest.raises(ValueError, match="not 'c'"):
        split_script.split(physics.make_model(scene.xml, engine="mjx"), 8, 2, 2, 1)


def test_cli_writes_its_rows(tmp_path, capsys):
    out = tmp_path / "split.json"
    split_script.main(["--batches", "4", "--calls", "2", "--substeps", "2", "--repeats", "1",
                       "--nthread", "1", "--out", str(out)])
    assert "pool at 16 thr" in capsys.readouterr().out and out.is_file()
    with pytest.raises(SystemExit):
        split_script.main(["--calls", "0"])
