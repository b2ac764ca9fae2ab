"""Wrappers: time limit with truncation info, and auto-reset for training.

Evaluation uses the time-limited environment without auto-reset; training uses
`AutoReset(TimeLimit(task))`, which keeps the true last observation of a finished episode in
`info["final_obs"]` so the replay stores the real next state (never the reset one).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


class Wrapper:
    def __init__(self, env):
        self.env = env

    def __getattr__(self, name):
        # Everything not overridden (sizes, episode_length, task constants) comes from the inner env.
        # `env` itself and dunders must fail normally, or copy/pickle would recurse forever.
        if name == "env" or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.env, name)

    @property
    def unwrapped(self):
        return self.env.unwrapped

    def reset(self, key):
        return self.env.reset(key)

    def step(self, state, action):
        return self.env.step(state, action)


class TimeLimit(Wrapper):
    """Ends episodes after `episode_length` steps. `info["truncation"]` marks time-limit-only ends."""

    def __init__(self, env, episode_length: int):
        super().__init__(env)
        self.episode_length = int(episode_length)

    def reset(self, key):
        state = self.env.reset(key)
        info = dict(state.info)
        info["steps"] = jnp.zeros((), jnp.int32)
        info["truncation"] = jnp.zeros((), jnp.float32)
        return state.replace(info=info)

    def step(self, state, action):
        steps = state.info["steps"] + 1
        nstate = self.env.step(state, action)
        terminated = nstate.done > 0
        timeout = steps >= self.episode_length
        info = dict(nstate.info)
        info["steps"] = steps
        info["truncation"] = jnp.where(timeout & ~terminated, 1.0, 0.0).astype(jnp.float32)
        done = jnp.where(terminated | timeout, 1.0, 0.0).astype(jnp.float32)
        return nstate.replace(done=done, info=info)


class AutoReset(Wrapper):
    """Resets an environment the step it finishes, from a fresh key (not a cached first state).

    Keeps its own key in `info["reset_key"]`; `info["final_obs"]` is the observation the step
    reached before any reset, which is what the replay must store as the next observation.
    """

    def reset(self, key):
        key, sub = jax.random.split(key)
        return self.adopt(self.env.reset(sub), key)

    def adopt(self, state, key):
        """An auto-resetting state from a state of the wrapped env (e.g. `env.reset(k)`, so that an
        episode starts exactly where an unwrapped one with key k starts); later resets draw from `key`."""
        info = dict(state.info)
        info["reset_key"] = key
        info["final_obs"] = state.obs
        return state.replace(info=info)

    def step(self, state, action):
        key, sub = jax.random.split(state.info["reset_key"])
        nstate = self.env.step(state, action)
        fresh = self.env.reset(sub)
        done = nstate.done > 0

        fresh_info = dict(fresh.info)
        # Keep every info key of the stepped state; take the fresh episode's values where done.
        info = {}
        for name, value in nstate.info.items():
            # truncation describes the step just taken: the trainer needs it for this transition.
            if name in fresh_info and name != "truncation":
                info[name] = jax.tree_util.tree_map(lambda f, n: jnp.where(done, f, n), fresh_info[name], value)
            else:
                info[name] = value
        info["reset_key"] = key
        info["final_obs"] = nstate.obs
        merged = nstate.replace(
            pipeline_state=jax.tree_util.tree_map(lambda f, n: jnp.where(done, f, n), fresh.pipeline_state, nstate.pipeline_state),
            obs=jnp.where(done, fresh.obs, nstate.obs),
            metrics=jax.tree_util.tree_map(lambda f, n: jnp.where(done, f, n), fresh.metrics, nstate.metrics),
            info=info,
        )
        # reward and done describe the step just taken, not the fresh episode.
        return merged
