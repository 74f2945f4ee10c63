"""XLA:CPU flags for MJX, set before JAX starts its backend (this module never imports JAX).

* ``--xla_cpu_multi_thread_eigen=false``: jaxlib 0.10's batched Cholesky (vmapped MJX on the
  CPU) was seen to deadlock with both XLA worker threads inside ``lapack_spotrf_ffi`` on a
  2-core machine; the single-threaded Eigen path avoids it and halves MJX compile time there.
* ``--xla_cpu_use_fusion_emitters=false``: XLA:CPU's fusion emitters made MJX compile and run
  time grow steeply with the kinematic-chain depth (the Panda's forward kinematics took 17 s a
  call with them, 9 ms without). jaxlib 0.11 removed the flag, and its XLA aborts on flags it
  does not know ("Unknown flag in XLA_FLAGS"), so it is only added for jaxlib < 0.11.

The GPU backend ignores both.
"""

from __future__ import annotations

import os
from importlib import metadata

__all__ = ["cpu_flags", "set_cpu_flags"]


def _jaxlib_version() -> tuple[int, ...]:
    try:
        text = metadata.version("jaxlib")
    except metadata.PackageNotFoundError:
        return ()
    parts = []
    for piece in text.split(".")[:2]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


def cpu_flags(jaxlib_version: tuple[int, ...] | None = None) -> tuple[str, ...]:
    """The flags above that the installed jaxlib (or ``jaxlib_version``) knows."""
    version = _jaxlib_version() if jaxlib_version is None else tuple(jaxlib_version)
    flags = ["--xla_cpu_multi_thread_eigen=false"]
    if version and version < (0, 11):
        flags.append("--xla_cpu_use_fusion_emitters=false")
    return tuple(flags)


def set_cpu_flags(environ=None, extra: tuple[str, ...] = ()) -> str:
    """Append :func:`cpu_flags` and ``extra`` flags to ``XLA_FLAGS`` in ``environ`` (default
    ``os.environ``), each once (a flag already named there keeps its value); returns the new
    value. Call it before the first JAX computation."""
    env = os.environ if environ is None else environ
    value = env.get("XLA_FLAGS", "")
    for flag in cpu_flags() + tuple(extra):
        name = flag.split("=")[0]
        if name not in value:
            value = (value + " " + flag).strip()
    env["XLA_FLAGS"] = value
    return value
