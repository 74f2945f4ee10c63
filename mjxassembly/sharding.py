"""Data parallelism over the devices of one host (or of several, after `jax.distributed`).

SAC and the GA run as **one** program for any device count: their batched arrays (SAC's env
batch, replay buffer and minibatches; the GA's executions of a stage) are laid out over a 1-D
mesh whose axis is `DATA_AXIS`, and ``jax.jit`` partitions the program (XLA's SPMD partitioner
inserts the collectives, e.g. the all-reduce that averages SAC's gradients). With one device the
mesh has one device and the same code runs.

Randomness is drawn for the *global* batch and then laid out over the devices, never per device:
with JAX's partitionable Threefry (``jax_threefry_partitionable``, the default since JAX 0.5)
``jax.random`` gives the same numbers whatever the sharding of its output, so a run on D devices
computes the same thing as on one device; only the order of floating-point sums in reductions
over the batch (losses, gradients) differs.
"""

from __future__ import annotations

from typing import Any, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

DATA_AXIS = "data"
"""Name of the mesh axis that batches are split along."""


def data_mesh(devices: int | None = None) -> Mesh:
    """A 1-D mesh over the first ``devices`` of ``jax.devices()`` (all of them if None).

    Raises:
        ValueError: ``devices`` is not a positive integer or exceeds the devices present.
    """
    available = jax.devices()
    if devices is None:
        devices = len(available)
    if not isinstance(devices, (int, np.integer)) or isinstance(devices, bool) or devices < 1:
        raise ValueError(f"devices must be a positive integer or None, got {devices!r}")
    if devices > len(available):
        raise ValueError(
            f"devices={devices} but JAX sees only {len(available)} "
            f"{jax.default_backend()} device(s)"
        )
    return Mesh(np.asarray(available[:devices]), (DATA_AXIS,))


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Leading axis split over the mesh; the other axes whole on every device."""
    return NamedSharding(mesh, PartitionSpec(DATA_AXIS))


def replicated(mesh: Mesh) -> NamedSharding:
    """A whole copy on every device of the mesh."""
    return NamedSharding(mesh, PartitionSpec())


def check_divisible(what: str, value: int, mesh: Mesh, hint: str = "") -> None:
    """Raise ValueError unless ``value`` (named ``what``) splits evenly over the mesh."""
    n = mesh.size
    if value % n:
        raise ValueError(
            f"{what} ({value}) must be divisible by the number of devices ({n}) to be split "
            f"evenly over them{'; ' + hint if hint else ''}"
        )


def max_devices(sizes: Sequence[int], available: int | None = None) -> int:
    """The most devices, at most ``available`` (default: all of ``jax.devices()``), that split
    every one of ``sizes`` evenly (the rule `check_divisible` enforces); 1 divides anything."""
    n = len(jax.devices()) if available is None else available
    while n > 1 and any(size % n for size in sizes):
        n -= 1
    return n


def constrain_batch(tree: Any, mesh: Mesh) -> Any:
    """``with_sharding_constraint`` of every leaf of ``tree`` to `batch_sharding` (inside jit)."""
    return jax.lax.with_sharding_constraint(tree, batch_sharding(mesh))
