"""Full-state checkpoints with orbax: parameters, optimiser states, alpha, replay, environment
states, keys, counters, and the metrics so far (as JSON), written atomically.

Orbax writes each checkpoint into a temporary folder and renames it when complete, so a run
killed at any moment leaves either the previous checkpoints or a finished new one; unfinished
temporaries are never listed as checkpoints (and are cleaned up on the next start).
"""
from __future__ import annotations

import logging
import os
from typing import Any, Optional

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp


class CheckpointError(Exception):
    """A checkpoint that is missing, corrupt or does not match the run. str() is one line."""


def _quiet():
    # orbax logs every save at INFO through absl; keep the run's output readable.
    logging.getLogger("absl").setLevel(logging.ERROR)


def manager(directory: str, keep: int) -> Optional[ocp.CheckpointManager]:
    """The run's checkpoint manager keeping the `keep` latest; None for keep 0 (no checkpoints: a
    machine whose disk goes with it, where saving the replay buffers costs seconds per save), which
    `save` and `close` take as nothing to do."""
    if keep == 0:
        return None
    _quiet()
    options = ocp.CheckpointManagerOptions(
        max_to_keep=keep, create=True, enable_async_checkpointing=False, cleanup_tmp_directories=True)
    return ocp.CheckpointManager(os.path.abspath(directory), options=options)


def _payload(tree: Any) -> dict:
    """The non-empty leaves of `tree` by position. Orbax refuses zero-size arrays (MJX data has
    some, e.g. `act` for models without activation states); they are rebuilt from the template."""
    leaves = jax.tree_util.tree_leaves(tree)
    return {f"leaf{i:05d}": leaf for i, leaf in enumerate(leaves) if int(np.prod(np.shape(leaf))) > 0}


def _rebuild(template: Any, payload: dict) -> Any:
    leaves, treedef = jax.tree_util.tree_flatten(template)
    out = []
    for i, t in enumerate(leaves):
        name = f"leaf{i:05d}"
        out.append(payload[name] if name in payload else jnp.zeros(t.shape, t.dtype))
    return jax.tree_util.tree_unflatten(treedef, out)


def save(mngr: Optional[ocp.CheckpointManager], step: int, state: Any, meta: dict) -> bool:
    """Write the checkpoint of `step`; whether one was written (False without a manager: keep 0)."""
    if mngr is None:
        return False
    mngr.save(int(step), args=ocp.args.Composite(state=ocp.args.StandardSave(_payload(state)),
                                                 meta=ocp.args.JsonSave(meta)))
    mngr.wait_until_finished()
    return True


def close(mngr: Optional[ocp.CheckpointManager]) -> None:
    if mngr is not None:
        mngr.close()


def latest_step(directory: str) -> Optional[int]:
    if not os.path.isdir(directory):
        return None
    _quiet()
    mngr = ocp.CheckpointManager(os.path.abspath(directory),
                                 options=ocp.CheckpointManagerOptions(read_only=True, create=False))
    step = mngr.latest_step()
    mngr.close()
    return step


def restore_meta(directory: str, step: Optional[int] = None) -> tuple[int, dict]:
    """(step, metadata) of the latest (or given) checkpoint, without reading the arrays."""
    step = latest_step(directory) if step is None else step
    if step is None:
        raise CheckpointError(f"checkpoint: no finished checkpoint in {directory}")
    mngr = ocp.CheckpointManager(os.path.abspath(directory),
                                 options=ocp.CheckpointManagerOptions(read_only=True, create=False))
    try:
        meta = mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
    except Exception as err:  # orbax raises many kinds of errors for damaged files
        raise CheckpointError(f"checkpoint: {directory} step {step} is corrupt or unreadable ({type(err).__name__})") from None
    finally:
        mngr.close()
    if not isinstance(meta, dict) or "config" not in meta:
        raise CheckpointError(f"checkpoint: {directory} step {step} has no run metadata (corrupt)")
    return step, meta


def restore(directory: str, template: Any, step: Optional[int] = None) -> tuple[Any, dict]:
    """(state, metadata); `template` is a pytree of jax.ShapeDtypeStruct (jax.eval_shape of init)."""
    step, meta = restore_meta(directory, step)
    mngr = ocp.CheckpointManager(os.path.abspath(directory),
                                 options=ocp.CheckpointManagerOptions(read_only=True, create=False))
    try:
        payload = mngr.restore(step, args=ocp.args.Composite(
            state=ocp.args.StandardRestore(_payload(template))))["state"]
        state = _rebuild(template, payload)
    except Exception as err:
        raise CheckpointError(
            f"checkpoint: {directory} step {step} is corrupt or does not match this config ({type(err).__name__})") from None
    finally:
        mngr.close()
    return state, meta
