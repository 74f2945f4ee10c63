"""Test-session setup shared by every test module: the XLA:CPU flags of
:mod:`mjxassembly.xla_flags` (a batched-Cholesky deadlock on 2 cores, MJX compile time growing
with chain depth), set before JAX initialises its backend, so here rather than in each test.

The tests also compile without LLVM's optimisation passes (``--xla_backend_optimization_level=0``,
tests only: the library and ``train.py`` keep XLA's default). The suite is mostly compile time
(every env config, engine and batch is a new program). On the 2-core CPU, O0 cut the
installation env's reset compile from 16.8 s to 6.4 s, its step from 11.0 s to 5.3 s and the
3-segment MJX cable rollout from 22.5 s to 13.5 s. Run time got longer where it dominates: the
two reach-learning tests took 33 s and 15 s instead of 28 s and 12 s. Subprocesses the tests
start inherit the flag through ``XLA_FLAGS``.
"""

import gc

import pytest

from mjxassembly.xla_flags import set_cpu_flags  # never imports JAX

set_cpu_flags(extra=("--xla_backend_optimization_level=0",))


@pytest.fixture(scope="module", autouse=True)
def _free_compiled_programs():
    """After each test file (its module-scoped fixtures torn down first), drop JAX's compiled
    programs and trace caches: no later file reuses them (each builds its own envs), and kept
    they made a test process grow by about 0.2 GB per file, to 6.3 GB across the two workers.
    The library's own caches of compiled trainers and evaluation rollouts hold envs of the
    file that made them (their keys), so they go too."""
    yield
    import jax

    from mjxassembly import runs
    from mjxassembly.sac.train import _cached_trainer

    runs._episode_fn.cache_clear()
    _cached_trainer.cache_clear()
    jax.clear_caches()
    gc.collect()
