"""The environment protocol every task follows (Brax's, so Brax environments satisfy it as they are).

An environment has
    reset(key) -> State                 key: a single PRNG key (vmap for many environments)
    step(state, action) -> State        action: [action_size] in [-1, 1]
    observation_size: int
    action_size: int
    episode_length: int                 the time limit `envs.make` applies (TimeLimit wrapper)

`State` has the same fields as `brax.envs.base.State`, so code written for one works on the other:
    obs: [obs_dim], reward: [], done: [] (float 0/1), metrics: dict, info: dict, pipeline_state.
After `envs.make`, `info["truncation"]` is 1 where the episode ended by the time limit only
(bootstrap there) and `done` is 1 at true terminations and at truncations.
"""
from __future__ import annotations

from typing import Any, Dict, Optional

import jax
from flax import struct


@struct.dataclass
class State:
    pipeline_state: Optional[Any]
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: Dict[str, jax.Array] = struct.field(default_factory=dict)
    info: Dict[str, Any] = struct.field(default_factory=dict)


class Env:
    """Base class for the pure-JAX tasks. Subclasses set the sizes and implement reset/step."""

    observation_size: int
    action_size: int
    episode_length: int

    def reset(self, key: jax.Array) -> State:  # pragma: no cover - interface
        raise NotImplementedError

    def step(self, state: State, action: jax.Array) -> State:  # pragma: no cover - interface
        raise NotImplementedError

    @property
    def unwrapped(self) -> "Env":
        return self
