"""Test-session setup shared by every test module: the XLA:CPU flags of
:mod:`mjxassembly.xla_flags` (a batched-Cholesky deadlock on 2 cores, MJX compile time growing
with chain depth), set before JAX initialises its backend, so here rather than in each test.
"""

from mjxassembly.xla_flags import set_cpu_flags  # never imports JAX

set_cpu_flags()
