"""Shared parts of the MJX task families: the time limit, float32 and settled states, quaternions,
the action-to-control map, and the observation-shape cache of the custom tasks."""
from __future__ import annotations

from typing import Optional, Sequence

import jax
import jax.numpy as jnp
from brax.envs.base import State

EPISODE_LENGTH = 1000


def _f32(x) -> jax.Array:
    return jnp.asarray(x, dtype=jnp.float32)


def _settle(state: State) -> State:
    """Strong float32 reward, done and metrics (Brax mixes weakly typed Python floats in)."""
    return state.replace(
        reward=_f32(state.reward),
        done=_f32(state.done),
        metrics={k: _f32(v) for k, v in state.metrics.items()},
    )


def _raw_key(key: jax.Array) -> jax.Array:
    """Keys kept in info are raw uint32 arrays, so wrappers can jnp.where over them."""
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        return jax.random.key_data(key)
    return key


def _quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product of (w, x, y, z) quaternions."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return jnp.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def _quat_rotate(q: jax.Array, v: jax.Array) -> jax.Array:
    """Rotate vector v by unit quaternion q = (w, x, y, z)."""
    w, u = q[0], q[1:]
    return v + 2.0 * jnp.cross(u, jnp.cross(u, v) + w * v)


def _axis_quat(axis: Sequence[float], angle) -> jax.Array:
    half = 0.5 * jnp.asarray(angle, jnp.float32)
    axis = jnp.asarray(axis, jnp.float32)
    return jnp.concatenate([jnp.cos(half)[None], jnp.sin(half) * axis])


def _to_ctrl(sys, action: jax.Array) -> jax.Array:
    """[-1, 1] -> actuator control range (Brax's mapping)."""
    lo = sys.actuator.ctrl_range[:, 0]
    hi = sys.actuator.ctrl_range[:, 1]
    return (action + 1.0) * (hi - lo) * 0.5 + lo


class _ShapeCache:
    """observation_size by tracing reset once (Brax's property runs reset eagerly, which is slow)."""

    _obs_size: Optional[int] = None

    @property
    def observation_size(self) -> int:
        if self._obs_size is None:
            shape = jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs.shape
            self._obs_size = int(shape[-1])
        return self._obs_size
