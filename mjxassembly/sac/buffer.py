"""Device-resident ring replay buffer with uniform sampling.

The buffer is a pytree of preallocated arrays plus a write index and a size. `insert` writes a
batch of transitions with one scatter at ``(write + rank) % capacity``; inside a jitted function
that donates the buffer (the compiled training epoch does) XLA updates the arrays in place, so an
insert costs the written rows, never a copy of the whole buffer. Transitions flagged invalid
(non-finite values) are dropped by the scatter and never enter the buffer.

Observations may be stored in a compact float dtype (``bfloat16`` or ``float16``); they are cast
back to float32 when sampled. The replay buffer of the thesis holds 10^6 transitions
(Sec. 3.5.2).

Over several devices the rows are split into D contiguous blocks, one per device (row r on
device ``r // (capacity / D)``), and `insert` and `sample` run inside ``jax.shard_map`` with the
mesh axis as ``axis_name``. They keep the one-device semantics exactly: the ring position of a
transition and the sampled row indices are global, so D devices store and draw the same rows as
one. `insert` all-gathers the new transitions (``num_envs`` rows) and each device writes those
that land in its block; `sample` draws the global indices on every device (same key), each
device reads the rows it holds (zeros elsewhere) and a reduce-scatter (``psum_scatter``) hands
each device its 1/D slice of the minibatch. Communication per epoch is ``num_envs`` plus
``grad_updates x batch_size`` rows, never the buffer.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

OBS_DTYPES = ("float32", "bfloat16", "float16")
"""Storage dtypes accepted for observations."""


@flax.struct.dataclass
class Transition:
    """One transition per leading index (shapes for a batch of B).

    Attributes:
        obs: observation s, ``[B, O]``.
        action: action a in [-1, 1], ``[B, A]``.
        reward: reward r(s, a), ``[B]``.
        discount: 0.0 if s' is terminal, else 1.0, ``[B]`` (the factor gamma is applied in the
            loss).
        weight: critic-loss weight, ``[B]``: 0.0 when ``next_obs`` is not the true successor
            (a time-limit end in an env that resets itself), else 1.0.
        next_obs: observation s', ``[B, O]``.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    discount: jax.Array
    weight: jax.Array
    next_obs: jax.Array


@flax.struct.dataclass
class ReplayBuffer:
    """Ring buffer state.

    Attributes:
        data: `Transition` of arrays with leading dimension ``capacity``.
        write: next row to write, int32 ``[]``.
        size: number of valid rows, int32 ``[]`` (at most ``capacity``).
    """

    data: Transition
    write: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]


def init(
    capacity: int, observation_size: int, action_size: int, obs_dtype: str = "float32"
) -> ReplayBuffer:
    """An empty buffer of ``capacity`` rows (zeros; preallocated once)."""
    if capacity <= 0:
        raise ValueError(f"buffer capacity must be positive, got {capacity}")
    if obs_dtype not in OBS_DTYPES:
        raise ValueError(f"obs_dtype must be one of {OBS_DTYPES}, got {obs_dtype!r}")
    odt = jnp.dtype(obs_dtype)
    data = Transition(
        obs=jnp.zeros((capacity, observation_size), odt),
        action=jnp.zeros((capacity, action_size), jnp.float32),
        reward=jnp.zeros((capacity,), jnp.float32),
        discount=jnp.zeros((capacity,), jnp.float32),
        weight=jnp.zeros((capacity,), jnp.float32),
        next_obs=jnp.zeros((capacity, observation_size), odt),
    )
    return ReplayBuffer(data=data, write=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def nbytes(buffer: ReplayBuffer) -> int:
    """Memory held by the buffer's arrays, in bytes."""
    return int(sum(np.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(buffer)))


def finite_rows(batch: Transition) -> jax.Array:
    """``[B]`` bool: every value of the transition is finite."""
    flags = [
        jnp.all(jnp.isfinite(x.reshape(x.shape[0], -1)), axis=-1) for x in jax.tree.leaves(batch)
    ]
    return jnp.logical_and.reduce(jnp.stack(flags), axis=0)


def insert(
    buffer: ReplayBuffer,
    batch: Transition,
    valid: jax.Array | None = None,
    axis_name: str | None = None,
) -> ReplayBuffer:
    """Write the rows of ``batch`` with ``valid`` set at the ring's write position.

    Valid rows are packed in order (row k of the valid ones goes to ``(write + k) % capacity``);
    invalid rows are dropped. If more valid rows than ``capacity`` arrive at once, only the last
    ``capacity`` are kept, so every written index is unique and the result is deterministic.

    Args:
        buffer: the ring (inside ``shard_map``: this device's block of rows; ``write`` and
            ``size`` are global and the same on every device).
        batch: transitions with leading dimension B (observations in any float dtype); inside
            ``shard_map`` this device's B / D rows, in global row order over the devices.
        valid: ``[B]`` bool; default: `finite_rows` (non-finite transitions never enter).
        axis_name: the mesh axis the rows are split along when called inside ``shard_map``;
            None for an unsplit buffer.

    Returns:
        The updated buffer (this device's block inside ``shard_map``).
    """
    if valid is None:
        valid = finite_rows(batch)
    batch = jax.tree.map(lambda rows, store: rows.astype(store.dtype), batch, buffer.data)
    local_capacity = buffer.capacity
    offset = 0
    capacity = local_capacity
    if axis_name is not None:
        batch = jax.tree.map(lambda x: jax.lax.all_gather(x, axis_name, tiled=True), batch)
        valid = jax.lax.all_gather(valid, axis_name, tiled=True)
        offset = jax.lax.axis_index(axis_name) * local_capacity
        capacity = local_capacity * jax.lax.axis_size(axis_name)
    valid = valid.astype(jnp.int32)
    rank = jnp.cumsum(valid) - 1
    n_new = jnp.sum(valid)
    keep = (valid > 0) & (rank >= n_new - capacity)
    index = (buffer.write + rank) % capacity - offset
    keep = keep & (index >= 0) & (index < local_capacity)
    # Dropped rows (and those of other devices' blocks) get distinct out-of-range indices so
    # the scatter's indices stay unique.
    index = jnp.where(keep, index, local_capacity + jnp.arange(valid.shape[0]))

    def write(store: jax.Array, rows: jax.Array) -> jax.Array:
        return store.at[index].set(rows, mode="drop", unique_indices=True)

    data = jax.tree.map(write, buffer.data, batch)
    return ReplayBuffer(
        data=data,
        write=(buffer.write + n_new) % capacity,
        size=jnp.minimum(buffer.size + n_new, capacity),
    )


def sample(
    buffer: ReplayBuffer,
    key: jax.Array,
    batch_size: int | tuple[int, ...],
    axis_name: str | None = None,
) -> Transition:
    """Transitions drawn uniformly with replacement from the valid rows.

    Observations are returned as float32. Sampling an empty buffer returns row 0 (zeros); the
    trainer only samples once ``learning_starts`` transitions are in.

    Args:
        buffer: the ring (inside ``shard_map``: this device's block of rows).
        key: PRNG key (the same on every device inside ``shard_map``).
        batch_size: B, or a shape ``(..., B)``; the indices are drawn as one flat vector of
            ``prod(shape)`` and reshaped, so ``(G, B)`` holds the same rows as ``G * B``.
        axis_name: the mesh axis the rows are split along when called inside ``shard_map``;
            the result then is this device's slice ``[..., B / D]`` of the last axis.

    Returns:
        `Transition` with leading shape ``batch_size`` (``[..., B / D]`` per device inside
        ``shard_map``).
    """
    shape = (batch_size,) if isinstance(batch_size, (int, np.integer)) else tuple(batch_size)
    index = jax.random.randint(key, (int(np.prod(shape)),), 0, jnp.maximum(buffer.size, 1))
    index = index.reshape(shape)
    f32 = jnp.float32
    if axis_name is None:
        rows = jax.tree.map(lambda x: jnp.take(x, index, axis=0), buffer.data)
        return rows.replace(obs=rows.obs.astype(f32), next_obs=rows.next_obs.astype(f32))
    local = index - jax.lax.axis_index(axis_name) * buffer.capacity
    here = (local >= 0) & (local < buffer.capacity)
    local = jnp.where(here, local, 0)

    def read(x: jax.Array) -> jax.Array:
        rows = jnp.take(x, local, axis=0).astype(f32)
        rows = jnp.where(here.reshape(here.shape + (1,) * (rows.ndim - here.ndim)), rows, 0.0)
        # Exactly one device holds each row: the sum is that row (x + 0 is exact).
        return jax.lax.psum_scatter(rows, axis_name, scatter_dimension=len(shape) - 1,
                                    tiled=True)

    return jax.tree.map(read, buffer.data)
