"""Wrappers: time limit with truncation info, and auto-reset for training.

Evaluation uses the time-limited environment without auto-reset; training uses
`AutoReset(TimeLimit(task))`, which keeps the true last observation of a finished episode in
`info["final_obs"]` so the replay stores the real next state (never the reset one). Its
starts="cached" restarts from a start cached per env instead of computing a reset every step.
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


class Traced(Wrapper):
    """`reset` and `step` of `env` as nested jits, so that JAX traces each once per process (for one
    argument shape) however many programs and call sites use them: a training run's init, segment
    and drain, the auto-reset inside a step, the evaluation's resets. What is traced again at
    each further site is only the batching (vmap) of the cached jaxpr. It matters for MJX tasks,
    whose Python tracing takes seconds per call site (`envs.make` puts it around them); XLA inlines
    the nested calls, so the compiled programs are the same."""

    def __init__(self, env):
        super().__init__(env)
        self._reset = jax.jit(env.reset)
        self._step = jax.jit(env.step)

    def reset(self, key):
        return self._reset(key)

    def step(self, state, action):
        return self._step(state, action)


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
        nstate = self.env.step(_cleared(state), action)
        terminated = nstate.done > 0
        timeout = steps >= self.episode_length
        info = dict(nstate.info)
        info["steps"] = steps
        info["truncation"] = jnp.where(timeout & ~terminated, 1.0, 0.0).astype(jnp.float32)
        done = jnp.where(terminated | timeout, 1.0, 0.0).astype(jnp.float32)
        return nstate.replace(done=done, info=info)


def _cleared(state):
    """`state` with done = 0: the step about to be taken starts a live step, whatever the last step
    ended with. A task's step need not write `done` (Brax's halfcheetah never does), so a `done = 1`
    kept from the previous step (an episode end, reported by AutoReset with the restarted state)
    would otherwise stick and end every later step."""
    return state.replace(done=jnp.zeros_like(state.done))


STARTS = ("fresh", "cached")
# Info entries AutoReset owns: never part of a start (a start holding a start would nest forever).
_OWN = ("reset_key", "final_obs", "next_start")


def _start_of(state):
    """What a restart takes from a start state: physics, observation, metrics, and the info entries
    of the wrapped env's reset except `truncation` (which describes the step just taken)."""
    info = {name: value for name, value in state.info.items() if name not in _OWN and name != "truncation"}
    return {"pipeline_state": state.pipeline_state, "obs": state.obs, "metrics": dict(state.metrics), "info": info}


class AutoReset(Wrapper):
    """Restarts an environment the step it finishes. `info["final_obs"]` is the observation the step
    reached before any restart, which is what the replay must store as the next observation; reward,
    done and `info["truncation"]` describe the step just taken. `info["reset_key"]` holds its own key.

    starts="fresh" (default): every restart is a new reset from a fresh key. Under vmap a reset cannot
    be skipped for the envs that did not finish, so `step` computes one reset for every env at every
    step (on MJX tasks MuJoCo's forward pass: +20% per step, hopper with 128 envs on a 2-core CPU).

    starts="cached": `info["next_start"]` holds the start the env takes at its next episode end
    (physics, observation, metrics and the reset's info entries), and `step` restarts from it, so no
    reset is computed in `step`. `adopt` caches the adopted state itself (no extra reset); `refresh`
    (per env; vmap it) draws a new cached start with one real reset from `info["reset_key"]`. An env
    that ends several episodes between two refreshes restarts from the same start each time (and
    whatever the start holds repeats too, e.g. keys a task keeps in its info); Brax's auto-reset
    wrapper caches one start per env and never refreshes. Every start is still a fresh draw from the
    task's start distribution. The cache costs a second copy of each env's start state in memory.
    """

    def __init__(self, env, starts: str = "fresh"):
        super().__init__(env)
        if starts not in STARTS:
            raise ValueError(f"starts: got {starts!r}; allowed: {', '.join(STARTS)}")
        self.starts = starts

    def reset(self, key):
        key, sub = jax.random.split(key)
        return self.adopt(self.env.reset(sub), key)

    def adopt(self, state, key):
        """An auto-resetting state from a state of the wrapped env (e.g. `env.reset(k)`, so that an
        episode starts exactly where an unwrapped one with key k starts); later resets draw from `key`.
        With starts="cached" the adopted state is also the cached start."""
        info = dict(state.info)
        if self.starts == "cached":
            info["next_start"] = _start_of(state)
        info["reset_key"] = key
        info["final_obs"] = state.obs
        return state.replace(info=info)

    def refresh(self, state):
        """starts="cached": a new cached start, one reset drawn from `info["reset_key"]` (split; the
        rest kept). The running episode is untouched."""
        if self.starts != "cached":
            raise ValueError(f"refresh: needs starts='cached', this wrapper has starts={self.starts!r}")
        key, sub = jax.random.split(state.info["reset_key"])
        info = dict(state.info)
        info["next_start"] = _start_of(self.env.reset(sub))
        info["reset_key"] = key
        return state.replace(info=info)

    def step_no_restart(self, state, action):
        """The wrapped env's step alone, for episodes that are masked once they end (the evaluations
        a run finishes at its end): no restart is computed (on MJX tasks with starts="fresh", one
        forward pass fewer per step, and one fewer in the compiled program), and this wrapper's info
        entries are carried as they are, so the state keeps its structure. An ended episode goes on
        stepping from its last state, so read its steps through `done`, not through the state."""
        nstate = self.env.step(_cleared(state), action)
        info = dict(nstate.info)
        for name in _OWN:
            if name in state.info:
                info[name] = state.info[name]
        return nstate.replace(info=info)

    def step(self, state, action):
        if self.starts == "cached":
            key, start = state.info["reset_key"], state.info["next_start"]
            nstate = self.env.step(_cleared(state), action)
        else:
            key, sub = jax.random.split(state.info["reset_key"])
            nstate = self.env.step(_cleared(state), action)
            start = _start_of(self.env.reset(sub))
        done = nstate.done > 0
        pick = lambda s, n: jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), s, n)

        # Keep every info key of the stepped state; take the start's values where done.
        info = {}
        for name, value in nstate.info.items():
            if name in start["info"]:  # (truncation is not: it describes the step just taken)
                info[name] = pick(start["info"][name], value)
            else:
                info[name] = value
        if self.starts == "cached":
            info["next_start"] = start  # the same start until the next refresh
        info["reset_key"] = key
        info["final_obs"] = nstate.obs
        # reward and done describe the step just taken, not the new episode.
        return nstate.replace(
            pipeline_state=pick(start["pipeline_state"], nstate.pipeline_state),
            obs=jnp.where(done, start["obs"], nstate.obs),
            metrics=pick(start["metrics"], nstate.metrics),
            info=info,
        )
