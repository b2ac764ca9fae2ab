"""Tasks by name: `envs.make(name, **kwargs)` builds any task of the project.

Every task comes wrapped in `TimeLimit` (its episode length), so `done` includes time-limit ends
and `info["truncation"]` tells them apart from true terminations. Training adds `AutoReset`.
Modules are imported lazily: building a toy task never imports Brax or MuJoCo.
"""
from __future__ import annotations

import importlib

from envs.base import Env, State  # noqa: F401
from envs.wrappers import AutoReset, TimeLimit  # noqa: F401

# name -> "module:factory". A factory takes keyword options and returns an env with
# reset/step/observation_size/action_size/episode_length.
_TASKS = {
    "four_goals": "envs.toy:FourGoals",
    "pitfall": "envs.toy:Pitfall",
    "ant": "envs.mujoco:ant",
    "halfcheetah": "envs.mujoco:halfcheetah",
    "hopper": "envs.mujoco:hopper",
    "humanoid": "envs.mujoco:humanoid",
    "walker2d": "envs.mujoco:walker2d",
    "humanoid_rllab": "envs.mujoco:humanoid_rllab",
    "sparse_halfcheetah": "envs.mujoco:sparse_halfcheetah",
    "sparse_humanoid": "envs.mujoco:sparse_humanoid",
    "humanoid_flagrun": "envs.mujoco:humanoid_flagrun",
    "humanoid_flagrun_harder": "envs.mujoco:humanoid_flagrun_harder",
}

TOY_TASKS = ("four_goals", "pitfall")


def names() -> tuple[str, ...]:
    """All task names, toy tasks first."""
    return tuple(_TASKS)


def check_name(name: str) -> None:
    if name not in _TASKS:
        raise ValueError(f"env: unknown task {name!r}; known tasks: {', '.join(_TASKS)}")


def make_task(name: str, **kwargs):
    """The task itself, without the time limit."""
    check_name(name)
    module, factory = _TASKS[name].split(":")
    return getattr(importlib.import_module(module), factory)(**kwargs)


def make(name: str, episode_length: int | None = None, **kwargs):
    """Build task `name`, time-limited to its own episode length (or `episode_length`)."""
    task = make_task(name, **kwargs)
    length = task.episode_length if episode_length is None else int(episode_length)
    if length < 1:
        raise ValueError(f"episode_length: must be >= 1, got {length}")
    return TimeLimit(task, length)
