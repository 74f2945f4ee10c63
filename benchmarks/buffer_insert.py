"""Replay insert cost, ours (`mjxassembly.sac.buffer`) against Brax's `UniformSamplingQueue`,
in a buffer that has room and in one that is full.

Our ring buffer writes the new rows at its write index whether it is full or not. Brax's queue
(brax 0.14.2, `replay_buffers.QueueBase.insert_internal`) appends after its insert position
and, once the rows no longer fit, first rolls the whole buffer (``jnp.roll``) to make room: every
insert into a full buffer copies all of it. With ``max_replay_size`` 10^6 (both benchmark sides)
that starts once 10^6 transitions have been inserted, so it matters for runs past 1M env steps.

Both sides insert ``--rows`` transitions (one epoch's ``num_envs``) of the installation env's
sizes (observation 234, action 6) into a buffer of ``--capacity`` rows, ``--inserts`` times in
one compiled ``lax.scan`` with the buffer donated (as in each side's training epoch), and the
time per insert is the best of ``--repeats`` calls after a warm-up call. "room": the buffer
half full; "full": at capacity. Ours' rows are `buffer.Transition`, Brax's its `Transition` with
the truncation extra its SAC stores; both hold 477 float32 per row.

Example::

    python benchmarks/buffer_insert.py                       # 10^6 rows, 8 per insert
    python benchmarks/buffer_insert.py --capacity 100000 --rows 256
"""

from __future__ import annotations

import argparse
import functools
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjxassembly.sac import buffer as replay

OBS, ACT = 234, 6
"""The installation env's observation and action sizes (`InstallationEnv`)."""


def _draw(key, n: int):
    """``n`` rows of random (observation, action, reward), the same for both sides; the next
    observation reuses the observation (what is written, not its values, is timed)."""
    o, a, r = jax.random.split(key, 3)
    return jax.random.normal(o, (n, OBS)), jax.random.uniform(a, (n, ACT)), jax.random.normal(r, (n,))


def _ours(capacity: int, full: bool):
    """(state, insert) of our ring buffer, half full or full."""
    state = replay.init(capacity, OBS, ACT)
    filled = capacity if full else capacity // 2
    state = state.replace(write=jnp.asarray(filled % capacity, jnp.int32),
                          size=jnp.asarray(filled, jnp.int32))

    def rows(key, n):
        obs, action, reward = _draw(key, n)
        return replay.Transition(obs=obs, action=action, reward=reward, discount=jnp.ones((n,)),
                                 weight=jnp.ones((n,)), next_obs=obs)

    return state, lambda s, key, n: replay.insert(s, rows(key, n))


def _brax(capacity: int, full: bool):
    """(state, insert) of Brax's SAC replay queue, half full or full."""
    from brax.training import replay_buffers
    from brax.training.types import Transition

    def rows(key, n):
        obs, action, reward = _draw(key, n)
        return Transition(observation=obs, action=action, reward=reward, discount=jnp.ones((n,)),
                          next_observation=obs,
                          extras={"state_extras": {"truncation": jnp.zeros((n,))}, "policy_extras": {}})

    dummy = jax.tree.map(lambda x: x[0], rows(jax.random.PRNGKey(0), 1))
    queue = replay_buffers.UniformSamplingQueue(max_replay_size=capacity, dummy_data_sample=dummy,
                                                sample_batch_size=256)
    state = queue.init(jax.random.PRNGKey(0))
    state = state.replace(insert_position=jnp.asarray(capacity if full else capacity // 2, jnp.int32))
    # insert_internal is what Brax's compiled epoch calls (insert() adds a host-side size check)
    return state, lambda s, key, n: queue.insert_internal(s, rows(key, n))


def row_floats(state, capacity: int) -> int:
    """Values per row of a buffer state: its leaves with ``capacity`` rows, summed per row."""
    return int(sum(x.size // capacity for x in jax.tree.leaves(state)
                   if x.ndim >= 1 and x.shape[0] == capacity))


def time_insert(make, capacity: int, full: bool, rows: int, inserts: int, repeats: int):
    """(best seconds per insert over ``repeats`` compiled calls of ``inserts`` inserts each,
    values per buffer row)."""
    state, insert = make(capacity, full)
    width = row_floats(state, capacity)

    @functools.partial(jax.jit, donate_argnums=0)
    def many(s, key):
        def body(s, k):
            return insert(s, k, rows), None

        return jax.lax.scan(body, s, jax.random.split(key, inserts))[0]

    state = jax.block_until_ready(many(state, jax.random.PRNGKey(1)))  # compile and warm up
    best = np.inf
    for i in range(repeats):
        t0 = time.perf_counter()
        state = jax.block_until_ready(many(state, jax.random.PRNGKey(2 + i)))
        best = min(best, time.perf_counter() - t0)
    if full:  # still full after the inserts: the case timed is the one meant
        size = state.size if hasattr(state, "size") else state.insert_position - state.sample_position
        assert int(size) == capacity, int(size)
    return best / inserts, width


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--capacity", type=int, default=1_000_000, help="buffer rows (both sides' default)")
    p.add_argument("--rows", type=int, default=8, help="transitions per insert (an epoch's num_envs)")
    p.add_argument("--inserts", type=int, default=16, help="inserts per compiled call")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", help="write the results as JSON here")
    args = p.parse_args(argv)
    for name in ("capacity", "rows", "inserts", "repeats"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be positive")
    if args.rows > args.capacity // 2:
        p.error("--rows must fit in half the buffer (the 'room' case)")
    results = {"benchmark": "buffer_insert", "device": str(jax.devices()[0].device_kind),
               "settings": vars(args), "ms_per_insert": {}}
    print(f"{args.capacity:,} rows, {args.rows} per insert, {jax.devices()[0].device_kind}")
    print(f"{'':6} {'floats/row':>10} {'room ms':>9} {'full ms':>9} {'full / room':>11}")
    for side, make in (("ours", _ours), ("brax", _brax)):
        ms = {}
        for case in ("room", "full"):
            seconds, width = time_insert(make, args.capacity, case == "full", args.rows, args.inserts,
                                         args.repeats)
            ms[case] = 1e3 * seconds
        results["ms_per_insert"][side] = ms
        print(f"{side:6} {width:10d} {ms['room']:9.4f} {ms['full']:9.4f} {ms['full'] / ms['room']:10.1f}x")
    ours, brax = results["ms_per_insert"]["ours"], results["ms_per_insert"]["brax"]
    print(f"brax / ours into a full buffer: {brax['full'] / ours['full']:.0f}x; "
          f"with room: {brax['room'] / ours['room']:.1f}x")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)
    return results


if __name__ == "__main__":
    main()
