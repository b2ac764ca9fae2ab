"""Tasks by name: `envs.make(name, **kwargs)` builds any task of the project.

Every task comes wrapped in `TimeLimit` (its episode length), so `done` includes time-limit ends
and `info["truncation"]` tells them apart from true terminations. Training adds `AutoReset`.
Modules are imported lazily: building a toy task never imports Brax or MuJoCo.
"""
from __future__ import annotations

import importlib
import inspect

from envs._gl import default_mujoco_gl

# MuJoCo picks its OpenGL backend when it is first imported: off-screen EGL where the machine has it,
# unless the user chose one (MUJOCO_GL=glfw with a display, osmesa)
default_mujoco_gl()

from envs.base import Env, State  # noqa: F401
from envs.wrappers import AutoReset, TimeLimit, Traced  # noqa: F401
from envs import host  # noqa: F401  (names only: gymnasium is imported when a host env is built)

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
    "ant_no_termination": "envs.mujoco:ant_no_termination",
}

TOY_TASKS = ("four_goals", "pitfall")


def names() -> tuple[str, ...]:
    """All task names, toy tasks first."""
    return tuple(_TASKS)


def check_name(name: str) -> None:
    if not isinstance(name, str) or name not in _TASKS:
        raise ValueError(f"name: unknown task {name!r}; known tasks: {', '.join(_TASKS)}")


def check_episode_length(value) -> int:
    """An integer >= 1 (not a bool, float or string)."""
    from nfsac_jax._checks import check_int

    return check_int(value, "episode_length", 1)


def make_task(name: str, **kwargs):
    """The task itself, without the time limit. Unknown options raise ValueError naming them."""
    check_name(name)
    module, factory = _TASKS[name].split(":")
    family = importlib.import_module(module)
    build = getattr(family, factory)
    params = inspect.signature(build).parameters
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        unknown = sorted(set(kwargs) - set(params))
        if unknown:
            raise ValueError(f"{unknown[0]}: unknown option of task {name!r}; allowed: {', '.join(params)}")
    if "episode_length" in kwargs:
        check_episode_length(kwargs["episode_length"])
    task = build(**kwargs)
    # a family whose tasks are dear to trace (MJX) asks for envs.Traced: traced once per process
    return Traced(task) if getattr(family, "TRACE_ONCE", False) else task


def make(name: str, episode_length: int | None = None, **kwargs):
    """Build task `name`, time-limited to its own episode length (or `episode_length`, an int >= 1)."""
    check_name(name)
    if episode_length is not None:
        episode_length = check_episode_length(episode_length)
    task = make_task(name, **kwargs)
    return TimeLimit(task, task.episode_length if episode_length is None else episode_length)
