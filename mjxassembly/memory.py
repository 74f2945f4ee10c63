"""Checkpoints of SAC training: the whole `TrainingState` plus a JSON sidecar, with Orbax.

A checkpoint holds everything `mjxassembly.sac.train` needs to continue exactly: actor, critics,
targets, optimiser states, log alpha, the replay buffer, env states, the hook's (curriculum)
state, the RNG key and the counters. Beside the arrays, each step directory holds a JSON sidecar
(``meta``): the config, the step, package versions and the device.

Checkpoints are unsharded: a state split over several devices is gathered to host numpy
arrays, and `SACCheckpointer.restore` lays it out with the shardings of its template, so a run
saved on D devices resumes on any other count (tests/test_multidevice.py: 4 -> 2).

Saving is asynchronous: `SACCheckpointer.save` copies the state to host memory (so the caller
may donate its device buffers straight away) and Orbax writes it in a background thread.
Orbax writes each step into a temporary directory and renames it when complete, so a process
killed during a save leaves the previous checkpoint intact and loadable; leftover temporary
directories are removed when the run dir is opened again.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import platform
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any, Collection, Mapping

import jax
import numpy as np
import orbax.checkpoint as ocp

_PACKAGES = (
    "mjxassembly", "jax", "jaxlib", "flax", "optax", "orbax-checkpoint", "brax", "mujoco",
    "mujoco-mjx", "numpy",
)


class CheckpointError(ValueError):
    """A checkpoint is missing, corrupt, or does not match the run that loads it."""


def versions() -> dict[str, str]:
    """Installed versions of the packages that shape a checkpoint."""
    out = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def device_info() -> dict[str, Any]:
    """The JAX backend and devices of this process."""
    devices = jax.devices()
    return {
        "backend": jax.default_backend(),
        "device_kind": devices[0].device_kind,
        "device_count": len(devices),
        "host": platform.node(),
    }


def _key_name(key: Any) -> str:
    for attr in ("name", "key", "idx"):
        if hasattr(key, attr):
            return str(getattr(key, attr))
    return str(key)


def _nested(tree: Any, leaf_fn) -> dict:
    """The non-empty leaves of ``tree`` as nested dicts keyed by their path names.

    Orbax refuses zero-size arrays (e.g. a model without sensors has ``sensordata [N, 0]``);
    they carry no data and are rebuilt from the template on restore.
    """
    out: dict = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        if np.size(leaf) == 0:
            continue
        names = [_key_name(k) for k in path] or ["value"]
        node = out
        for name in names[:-1]:
            node = node.setdefault(name, {})
        node[names[-1]] = leaf_fn(leaf)
    return out


def _from_nested(template: Any, nested: dict) -> Any:
    """Inverse of `_nested` on the structure of ``template``."""
    paths, treedef = jax.tree_util.tree_flatten_with_path(template)
    leaves = []
    for path, leaf in paths:
        if np.size(leaf) == 0:
            leaves.append(leaf)
            continue
        node = nested
        for name in [_key_name(k) for k in path] or ["value"]:
            node = node[name]
        leaves.append(node)
    return jax.tree_util.tree_unflatten(treedef, leaves)


def _host_copy(leaf: Any) -> np.ndarray:
    """The whole array on the host, whatever its sharding: a checkpoint is unsharded, so it
    restores on any device count (the template's shardings lay it out again)."""
    if isinstance(leaf, jax.Array) and not leaf.is_fully_addressable:
        # Several processes (jax.distributed): gather the other hosts' shards too.
        from jax.experimental import multihost_utils

        return np.array(multihost_utils.process_allgather(leaf, tiled=True))
    # np.array copies (np.asarray of a CPU jax.Array may alias the device buffer, which a later
    # donation would overwrite while the background write still reads it).
    return np.array(leaf)


class SACCheckpointer:
    """Orbax `CheckpointManager` over ``run_dir`` for SAC training states.

    Args:
        run_dir: directory holding one sub-directory per saved step (env steps).
        max_to_keep: newest checkpoints kept; older ones are deleted after a successful save.
        async_save: write in a background thread (the call returns after the host copy).
    """

    def __init__(self, run_dir: str | Path, max_to_keep: int = 3, async_save: bool = True):
        self.directory = Path(run_dir).absolute()
        options = ocp.CheckpointManagerOptions(
            max_to_keep=max_to_keep,
            enable_async_checkpointing=async_save,
            cleanup_tmp_directories=True,
        )
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    def save(self, step: int, state: Any, metadata: Mapping[str, Any]) -> None:
        """Save ``state`` (any pytree of arrays) as ``step`` with the JSON ``metadata``."""
        meta = {
            **metadata,
            "step": int(step),
            "versions": versions(),
            "device": device_info(),
            "saved_at": datetime.datetime.now(datetime.timezone.utc).isoformat(),
        }
        json.dumps(meta)  # fail here, not in the background thread, on unserialisable metadata
        self._manager.save(
            int(step),
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(_nested(state, _host_copy)),
                meta=ocp.args.JsonSave(meta),
            ),
            force=True,
        )

    def latest_step(self) -> int | None:
        """Newest complete checkpoint, or None."""
        return self._manager.latest_step()

    def all_steps(self) -> list[int]:
        return list(self._manager.all_steps())

    def _step_or_latest(self, step: int | None) -> int:
        if step is None:
            step = self.latest_step()
            if step is None:
                raise CheckpointError(f"no checkpoint to resume from in run dir {self.directory}")
        return int(step)

    def read_metadata(self, step: int | None = None) -> dict:
        """The JSON sidecar of ``step`` (default: the newest) without loading the arrays."""
        step = self._step_or_latest(step)
        try:
            out = self._manager.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))
        except Exception as err:
            raise CheckpointError(
                f"cannot read the sidecar of checkpoint {step} in run dir {self.directory} "
                f"({type(err).__name__}: {err})"
            ) from err
        return out["meta"]

    def restore(self, template: Any, step: int | None = None) -> tuple[Any, dict]:
        """Load ``step`` (default: the newest) into the structure, shapes and dtypes of
        ``template``.

        Returns:
            ``(state, metadata)``.

        Raises:
            CheckpointError: no checkpoint, or one that is corrupt or was written for a
                different structure; the message names the run dir.
        """
        step = self._step_or_latest(step)
        abstract = _nested(template, ocp.utils.to_shape_dtype_struct)
        try:
            out = self._manager.restore(
                step,
                args=ocp.args.Composite(
                    state=ocp.args.StandardRestore(abstract), meta=ocp.args.JsonRestore()
                ),
            )
        except Exception as err:  # orbax raises many types (ValueError, KeyError, OSError...)
            raise CheckpointError(
                f"cannot restore checkpoint {step} from run dir {self.directory}: it is corrupt "
                f"or was written by a different configuration ({type(err).__name__}: {err})"
            ) from err
        meta = out["meta"]
        try:
            state = _from_nested(template, out["state"])
        except (KeyError, TypeError) as err:
            raise CheckpointError(
                f"checkpoint {step} in run dir {self.directory} has a different state structure "
                f"than this run (missing {err})"
            ) from err
        _check_matches(template, state, self.directory, step)
        return state, meta

    def restore_parts(self, parts: tuple[tuple[str, ...], ...],
                      step: int | None = None) -> tuple[int, dict]:
        """Only the sub-trees at ``parts`` (key paths of the saved state, e.g.
        ``("actor_params",)``) of ``step`` (default: the newest), as nested dicts of numpy
        arrays, without a template and without reading the rest (a policy does not need the
        replay buffer, most of a checkpoint). Returns ``(step, parts)``.

        Raises:
            CheckpointError: no checkpoint, or one without those parts; names the run dir.
        """
        step = self._step_or_latest(step)
        state_dir = self.directory / str(step) / "state"  # the Composite item saved by `save`
        checkpointer = ocp.PyTreeCheckpointer()
        try:
            meta = checkpointer.metadata(state_dir)
            tree = getattr(meta, "item_metadata", meta)
            tree = getattr(tree, "tree", tree)
            item: dict = {}
            for path in parts:
                node, out = tree, item
                for name in path[:-1]:
                    node, out = node[name], out.setdefault(name, {})
                out[path[-1]] = node[path[-1]]
            restore_args = jax.tree.map(lambda _: ocp.RestoreArgs(restore_type=np.ndarray), item)
            restored = checkpointer.restore(state_dir, args=ocp.args.PyTreeRestore(
                item=item, restore_args=restore_args, partial_restore=True))
        except Exception as err:  # orbax raises many types
            raise CheckpointError(f"cannot read {list(parts)} of checkpoint {step} in run dir "
                                  f"{self.directory} ({type(err).__name__}: {err})") from err
        return step, restored

    def wait(self) -> None:
        """Block until pending asynchronous saves are on disk."""
        self._manager.wait_until_finished()

    def close(self) -> None:
        self._manager.close()


def _check_matches(template: Any, state: Any, directory: Path, step: int) -> None:
    t_leaves, t_def = jax.tree.flatten(template)
    s_leaves, s_def = jax.tree.flatten(state)
    if t_def != s_def:
        raise CheckpointError(
            f"checkpoint {step} in run dir {directory} has a different state structure than "
            "this run"
        )
    for (path, t), s in zip(jax.tree_util.tree_flatten_with_path(template)[0], s_leaves):
        t_dtype, s_dtype = np.dtype(t.dtype), np.dtype(s.dtype)
        if np.shape(t) != np.shape(s) or t_dtype != s_dtype:
            raise CheckpointError(
                f"checkpoint {step} in run dir {directory}: {jax.tree_util.keystr(path)} is "
                f"{s_dtype}{list(np.shape(s))}, this run expects {t_dtype}{list(np.shape(t))}"
            )


def check_config_compatible(
    meta: Mapping[str, Any], config: Any, run_dir: str | Path, free_fields: Collection[str] = ()
) -> None:
    """Raise `CheckpointError` if ``config`` (a dataclass) differs from the checkpoint's
    config in any field except ``free_fields``. A field the saved config lacks (added to the
    dataclass after the checkpoint was written) counts as its default, the behaviour the run
    had."""
    saved = meta.get("config")
    if not isinstance(saved, dict):
        raise CheckpointError(f"checkpoint in run dir {run_dir} has no config in its sidecar")
    defaults = {f.name: f.default for f in dataclasses.fields(config)
                if f.default is not dataclasses.MISSING}
    saved = {**json.loads(json.dumps({k: v for k, v in defaults.items() if k not in saved})), **saved}
    current = json.loads(json.dumps(dataclasses.asdict(config)))
    diff = sorted(
        k for k in set(saved) | set(current)
        if k not in free_fields and saved.get(k) != current.get(k)
    )
    if diff:
        details = ", ".join(f"{k}: saved {saved.get(k)!r}, now {current.get(k)!r}" for k in diff)
        raise CheckpointError(
            f"checkpoint in run dir {run_dir} was written with a different config ({details})"
        )
