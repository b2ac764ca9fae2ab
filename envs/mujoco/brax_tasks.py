"""Brax's own MJX tasks (ant, halfcheetah, hopper, humanoid, walker2d) as the project's environments,
and ant_no_termination (Brax's ant with its own option that ends episodes only at the time limit)."""
from __future__ import annotations

from typing import Optional

import jax
from brax.envs import get_environment
from brax.envs.base import State

from ._common import EPISODE_LENGTH, _settle


class BraxTask:
    """A thin delegate around a Brax MJX environment: adds `episode_length`, strong dtypes, nothing else."""

    def __init__(self, name: str, episode_length: int = EPISODE_LENGTH, **kwargs):
        kwargs.setdefault("backend", "mjx")
        self.name = name
        self.env = get_environment(name, **kwargs)
        self.episode_length = int(episode_length)
        self._obs_size: Optional[int] = None

    def __getattr__(self, name):  # sys, dt, backend, pipeline_init, ... come from the Brax env
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    @property
    def unwrapped(self):
        return self

    @property
    def observation_size(self) -> int:
        if self._obs_size is None:
            self._obs_size = int(jax.eval_shape(self.env.reset, jax.random.PRNGKey(0)).obs.shape[-1])
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    def reset(self, key: jax.Array) -> State:
        return _settle(self.env.reset(key))

    def step(self, state: State, action: jax.Array) -> State:
        return _settle(self.env.step(state, action))


def ant(**kwargs) -> BraxTask:
    """Brax `ant` (MJX): obs 27, action 8."""
    return BraxTask("ant", **kwargs)


def ant_no_termination(**kwargs) -> BraxTask:
    """Brax `ant` (MJX) whose episodes end only at the time limit: a step outside the healthy z-range
    earns no healthy reward instead of ending the episode (Brax's and gym's
    `terminate_when_unhealthy=False`). Not a paper task: the test of whether this ant's early
    terminations keep the trainers standing (docs/RESULTS.md, "Ant")."""
    if "terminate_when_unhealthy" in kwargs:
        raise ValueError("terminate_when_unhealthy: fixed to False by task 'ant_no_termination'; "
                         "allowed: leave it out (task 'ant' takes it)")
    return BraxTask("ant", terminate_when_unhealthy=False, **kwargs)


def halfcheetah(**kwargs) -> BraxTask:
    """Brax `halfcheetah` (MJX): obs 17, action 6."""
    return BraxTask("halfcheetah", **kwargs)


def hopper(**kwargs) -> BraxTask:
    """Brax `hopper` (MJX): obs 11, action 3."""
    return BraxTask("hopper", **kwargs)


def humanoid(**kwargs) -> BraxTask:
    """Brax `humanoid` (MJX): obs 244, action 17."""
    return BraxTask("humanoid", **kwargs)


def walker2d(**kwargs) -> BraxTask:
    """Brax `walker2d` (MJX): obs 17, action 6."""
    return BraxTask("walker2d", **kwargs)
