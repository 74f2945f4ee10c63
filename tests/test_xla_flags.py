"""The XLA:CPU flags follow the installed jaxlib: jaxlib 0.11 aborts on the removed
``--xla_cpu_use_fusion_emitters`` flag ("Unknown flag in XLA_FLAGS"), 0.10 needs it."""

from mjxassembly.xla_flags import cpu_flags, set_cpu_flags


def test_fusion_emitter_flag_only_below_jaxlib_0_11():
    assert "--xla_cpu_use_fusion_emitters=false" in cpu_flags((0, 10))
    assert "--xla_cpu_use_fusion_emitters=false" not in cpu_flags((0, 11))
    assert "--xla_cpu_use_fusion_emitters=false" not in cpu_flags((1, 0))
    assert cpu_flags((0, 11)) == ("--xla_cpu_multi_thread_eigen=false",)


def test_set_cpu_flags_keeps_a_user_setting_and_adds_each_flag_once():
    env = {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=true --foo=1"}
    first = set_cpu_flags(env)
    assert first.startswith("--xla_cpu_multi_thread_eigen=true --foo=1")
    assert first.count("xla_cpu_multi_thread_eigen") == 1
    assert set_cpu_flags(env) == first
    assert set_cpu_flags({}).split() == list(cpu_flags())
    # extra flags (tests/conftest.py's opt level) follow the same rule
    extra = ("--xla_backend_optimization_level=0",)
    assert set_cpu_flags({}, extra).split() == list(cpu_flags()) + list(extra)
    kept = {"XLA_FLAGS": "--xla_backend_optimization_level=2"}
    assert set_cpu_flags(kept, extra).count("xla_backend_optimization_level") == 1
    assert "--xla_backend_optimization_level=2" in kept["XLA_FLAGS"]
