"""On-device ring buffer, one per seed: one array per field, O(batch) writes, uniform sampling.

Inserting n transitions scatters them at (ptr + arange(n)) % capacity: it never shifts the
buffer, and with the training state donated XLA writes in place.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    obs: jax.Array        # [..., obs_size]
    action: jax.Array     # [..., act_size]
    reward: jax.Array     # [...]
    next_obs: jax.Array   # [..., obs_size]  the true next observation (before any auto-reset)
    terminal: jax.Array   # [...] 1.0 at true terminations only (time-limit ends bootstrap)


@struct.dataclass
class Replay:
    data: Transition      # every field with a leading axis of `capacity`
    ptr: jax.Array        # int32 [], next write position
    size: jax.Array       # int32 [], number of valid rows (<= capacity)

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]


def init(capacity: int, obs_size: int, act_size: int) -> Replay:
    if capacity < 1:
        raise ValueError(f"buffer_size: must be >= 1, got {capacity}")
    z = lambda *shape: jnp.zeros((capacity, *shape), jnp.float32)
    data = Transition(z(obs_size), z(act_size), z(), z(obs_size), z())
    return Replay(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def insert(replay: Replay, batch: Transition) -> Replay:
    """Write the n rows of `batch` (leading axis n <= capacity) after the last written row."""
    n = batch.reward.shape[0]
    cap = replay.capacity
    if n > cap:
        raise ValueError(f"insert: batch of {n} rows is larger than the buffer ({cap})")
    idx = (replay.ptr + jnp.arange(n, dtype=jnp.int32)) % cap
    data = jax.tree_util.tree_map(lambda buf, x: buf.at[idx].set(x.astype(buf.dtype)), replay.data, batch)
    return Replay(data, (replay.ptr + n) % cap, jnp.minimum(replay.size + n, cap))


def sample(replay: Replay, key: jax.Array, batch_size: int) -> Transition:
    """`batch_size` rows drawn uniformly, with replacement, from the valid rows."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(replay.size, 1))
    return jax.tree_util.tree_map(lambda buf: buf[idx], replay.data)
