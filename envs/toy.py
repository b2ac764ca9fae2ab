"""The two toy tasks of SAC-NF, in pure JAX: four-goal navigation and the deceptive "pitfall" room.

Both are 2-D point masses whose action in [-1, 1]^2 is a displacement scaled by `max_step`; the
position is clipped to a box (the walls). Everything is float32 and jit/vmap-able; `reset` takes a
single PRNG key and `step` a single action (vmap for many environments).

State layout (both tasks):
    pipeline_state: the position [2] (float32)
    obs:            the observation (see each class)
    reward, done:   float32 scalars
    info:           the incoming info dict, plus "pos" [2] and "t" (int32, steps since reset)
    metrics:        {}
Stepping a state that has already terminated just keeps moving the point (there is no absorbing
state); evaluation loops should mask everything after the first `done`.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.base import Env, State

_F32 = jnp.float32


def _check_options(numbers: dict, flags: dict, episode_length, pairs: dict = {}) -> None:
    """One-line ValueErrors naming the option: numbers are real, flags bool, pairs two numbers."""
    from nfsac_jax import _checks

    for name, value in numbers.items():
        _checks.check_number(value, name)
    for name, value in flags.items():
        _checks.check_bool(value, name)
    for name, value in pairs.items():
        try:
            ok = len(value) == 2
        except TypeError:
            ok = False
        if not ok:
            raise ValueError(f"{name}: expected two numbers (x, y), got {value!r}")
        for v in value:
            _checks.check_number(v, name, "two numbers (x, y)")
    _checks.check_int(episode_length, "episode_length", 1)


def _clip_action(action: jax.Array) -> jax.Array:
    action = jnp.asarray(action, _F32)
    return jnp.clip(jnp.nan_to_num(action), -1.0, 1.0)


class FourGoals(Env):
    """Four-goal navigation (SAC-NF supplementary, "toy navigation task").

    A point starts at the origin; four goals sit symmetrically around it at distance
    `goal_distance` (g) on the axes. Each step moves the point by `max_step * clip(action, -1, 1)`
    (per coordinate) and clips it to the box [-bound, bound]^2.

              y
              ^       box [-bound, bound]^2 (default bound = 1.5 g)
          +---------------+
          |       G1      |        G0 = ( g, 0)    G1 = (0,  g)
          |       |       |        G2 = (-g, 0)    G3 = (0, -g)
          |  G2---S---G0  |--> x   S  = (0, 0) start (+ optional N(0, start_noise^2) noise)
          |       |       |
          |       G3      |        default g = 1, max_step = 0.2: a goal is 5 steps away
          +---------------+

    Reward (of the position after the move), with d = distance to the closest goal:
        reward="distance" (default): r = -d          (0 on a goal, -g at the start)
        reward="gaussian":           r = exp(-d^2 / (2 * reward_scale^2))   (in (0, 1])
    The reward is invariant under the four rotations by multiples of 90 degrees.

    Episodes last `episode_length` = 20 steps (TimeLimit from `envs.make`). By default there is no
    termination; with `terminate_at_goal=True` the episode ends when d <= goal_radius.

    Observation: the position [2]; with `include_time=True` also t / episode_length ([3]).
    """

    def __init__(
        self,
        goal_distance: float = 1.0,
        max_step: float = 0.2,
        bound: float = 1.5,
        episode_length: int = 20,
        start_noise: float = 0.0,
        reward: str = "distance",
        reward_scale: float = 0.25,
        goal_radius: float = 0.1,
        terminate_at_goal: bool = False,
        include_time: bool = False,
    ):
        if reward not in ("distance", "gaussian"):
            raise ValueError(f"reward: expected 'distance' or 'gaussian', got {reward!r}")
        _check_options(dict(goal_distance=goal_distance, max_step=max_step, bound=bound, start_noise=start_noise,
                            reward_scale=reward_scale, goal_radius=goal_radius),
                       dict(terminate_at_goal=terminate_at_goal, include_time=include_time), episode_length)
        if not (goal_distance > 0 and max_step > 0 and bound >= goal_distance):
            raise ValueError("FourGoals: need goal_distance > 0, max_step > 0, bound >= goal_distance")
        self.goal_distance = float(goal_distance)
        self.max_step = float(max_step)
        self.bound = float(bound)
        self.episode_length = int(episode_length)
        self.start_noise = float(start_noise)
        self.reward_type = reward
        self.reward_scale = float(reward_scale)
        self.goal_radius = float(goal_radius)
        self.terminate_at_goal = bool(terminate_at_goal)
        self.include_time = bool(include_time)
        g = self.goal_distance
        self.goals = jnp.array([[g, 0.0], [0.0, g], [-g, 0.0], [0.0, -g]], _F32)
        self.start = jnp.zeros((2,), _F32)
        self.observation_size = 3 if self.include_time else 2
        self.action_size = 2

    # ---- geometry helpers (vectorised over leading dims of pos [..., 2]) ----
    def goal_distances(self, pos: jax.Array) -> jax.Array:
        """Distances [..., 4] from pos [..., 2] to each goal."""
        pos = jnp.asarray(pos, _F32)
        return jnp.linalg.norm(pos[..., None, :] - self.goals, axis=-1)

    def min_distance(self, pos: jax.Array) -> jax.Array:
        return jnp.min(self.goal_distances(pos), axis=-1)

    def closest_goal(self, pos: jax.Array) -> jax.Array:
        """Index (int32, [...]) of the goal closest to pos [..., 2]."""
        return jnp.argmin(self.goal_distances(pos), axis=-1).astype(jnp.int32)

    def reached_goal(self, pos: jax.Array, radius: float | None = None) -> jax.Array:
        """Bool [...]: pos within `radius` (default goal_radius) of some goal."""
        radius = self.goal_radius if radius is None else radius
        return self.min_distance(pos) <= radius

    def reward_map(self, xy: jax.Array) -> jax.Array:
        """Reward of positions xy [..., 2] (float32 [...])."""
        d = self.min_distance(xy)
        if self.reward_type == "distance":
            return (-d).astype(_F32)
        return jnp.exp(-(d**2) / (2.0 * self.reward_scale**2)).astype(_F32)

    def _obs(self, pos, t):
        if self.include_time:
            frac = jnp.asarray(t, _F32) / jnp.asarray(self.episode_length, _F32)
            return jnp.concatenate([pos, frac[None]]).astype(_F32)
        return pos

    # ---- protocol ----
    def reset(self, key: jax.Array) -> State:
        noise = self.start_noise * jax.random.normal(key, (2,), _F32)
        pos = jnp.clip(self.start + noise, -self.bound, self.bound).astype(_F32)
        t = jnp.zeros((), jnp.int32)
        zero = jnp.zeros((), _F32)
        return State(pipeline_state=pos, obs=self._obs(pos, t), reward=zero, done=zero,
                     metrics={}, info={"pos": pos, "t": t})

    def step(self, state: State, action: jax.Array) -> State:
        pos = state.pipeline_state + self.max_step * _clip_action(action)
        pos = jnp.clip(pos, -self.bound, self.bound).astype(_F32)
        t = state.info["t"] + 1
        reward = self.reward_map(pos)
        if self.terminate_at_goal:
            done = self.reached_goal(pos).astype(_F32)
        else:
            done = jnp.zeros((), _F32)
        info = dict(state.info)
        info["pos"] = pos
        info["t"] = t
        return state.replace(pipeline_state=pos, obs=self._obs(pos, t), reward=reward, done=done, info=info)


class Pitfall(Env):
    """The deceptive-reward room of SAC-NF section 4.1 ("pitfall").

    A point starts at (4.5, 0) in the room [x_min, x_max] x [y_min, y_max] = [-5, 5]^2. Each step moves
    it by `max_step * clip(action, -1, 1)` (default 0.5 per coordinate) and clips it to the walls.
    The reward is that of the location reached after the move (`reward_map`):

        y
        5 +-----+---------------------------+-----+
          |     |       safe corridor       |     |
      3.5 |     +---------------------------+     |
          |  G  |                           |  L  |
          |  O  |          P I T            |  O  |
          |  A  |   (reward -10, episode    |  C  |   S = start (4.5, 0), inside the local strip
        0 |  L  |        terminates)        |  S  |--> x
          |     |                           |  T  |
          | +1  |                           |  R  |
     -3.5 |     +---------------------------+ +0.2|
          |     |       safe corridor       |     |
       -5 +-----+---------------------------+-----+
         -5    -4  -2.5                  2.5  3.5    5
                   (zero reward between the regions and in the corridors)

        goal   (global optimum): x <= goal_x_max = -4.0            reward goal_reward  = +1.0
        local strip (deceptive): x >= strip_x_min = 3.5             reward strip_reward = +0.2
        pit:   |x| <= pit_half_width = 2.5 and |y| <= pit_half_height = 3.5 (pit_center = (0, 0))
                                                                    reward pit_reward   = -10, done
        elsewhere:                                                  reward 0

    Walking straight left from the start enters the pit after 4 steps (x <= 2.5). The safe path
    along a wall -- up to y ~ 4.25 (9 steps), left to x <= -4 (17 steps), ~26 steps in all -- reaches
    the goal well inside the default `episode_length` = 50, and staying there pays +1 a step, which
    beats the strip's +0.2 a step. The goal does not terminate the episode.

    Observation: the position [2]; with `normalize_obs=True` it is mapped to [-1, 1]^2 by the room
    bounds. `info["pos"]` always holds the raw position.
    """

    def __init__(
        self,
        x_min: float = -5.0,
        x_max: float = 5.0,
        y_min: float = -5.0,
        y_max: float = 5.0,
        start: tuple[float, float] = (4.5, 0.0),
        start_noise: float = 0.0,
        max_step: float = 0.5,
        episode_length: int = 50,
        goal_x_max: float = -4.0,
        goal_reward: float = 1.0,
        strip_x_min: float = 3.5,
        strip_reward: float = 0.2,
        pit_center: tuple[float, float] = (0.0, 0.0),
        pit_half_width: float = 2.5,
        pit_half_height: float = 3.5,
        pit_reward: float = -10.0,
        terminate_in_pit: bool = True,
        normalize_obs: bool = False,
    ):
        _check_options(dict(x_min=x_min, x_max=x_max, y_min=y_min, y_max=y_max, start_noise=start_noise,
                            max_step=max_step, goal_x_max=goal_x_max, goal_reward=goal_reward,
                            strip_x_min=strip_x_min, strip_reward=strip_reward, pit_half_width=pit_half_width,
                            pit_half_height=pit_half_height, pit_reward=pit_reward),
                       dict(terminate_in_pit=terminate_in_pit, normalize_obs=normalize_obs), episode_length,
                       dict(start=start, pit_center=pit_center))
        if not (x_min < goal_x_max < pit_center[0] - pit_half_width
                and pit_center[0] + pit_half_width < strip_x_min < x_max):
            raise ValueError("Pitfall: need x_min < goal_x_max < pit left edge and pit right edge < strip_x_min < x_max")
        if not (y_min < pit_center[1] - pit_half_height and pit_center[1] + pit_half_height < y_max):
            raise ValueError("Pitfall: the pit must leave a corridor along the top and bottom walls")
        self.x_min, self.x_max = float(x_min), float(x_max)
        self.y_min, self.y_max = float(y_min), float(y_max)
        self.low = jnp.array([x_min, y_min], _F32)
        self.high = jnp.array([x_max, y_max], _F32)
        self.start = jnp.clip(jnp.array(start, _F32), self.low, self.high)
        self.start_noise = float(start_noise)
        self.max_step = float(max_step)
        self.episode_length = int(episode_length)
        self.goal_x_max = float(goal_x_max)
        self.goal_reward = float(goal_reward)
        self.strip_x_min = float(strip_x_min)
        self.strip_reward = float(strip_reward)
        self.pit_center = jnp.array(pit_center, _F32)
        self.pit_half_size = jnp.array([pit_half_width, pit_half_height], _F32)
        self.pit_reward = float(pit_reward)
        self.terminate_in_pit = bool(terminate_in_pit)
        self.normalize_obs = bool(normalize_obs)
        self.observation_size = 2
        self.action_size = 2

    @property
    def bounds(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """((x_min, x_max), (y_min, y_max))."""
        return (self.x_min, self.x_max), (self.y_min, self.y_max)

    @property
    def pit_box(self) -> tuple[float, float, float, float]:
        """(x0, x1, y0, y1) of the pit, as Python floats (for figures)."""
        c = [float(v) for v in self.pit_center]
        h = [float(v) for v in self.pit_half_size]
        return c[0] - h[0], c[0] + h[0], c[1] - h[1], c[1] + h[1]

    # ---- geometry (vectorised over leading dims of pos [..., 2]) ----
    def in_pit(self, pos: jax.Array) -> jax.Array:
        pos = jnp.asarray(pos, _F32)
        return jnp.all(jnp.abs(pos - self.pit_center) <= self.pit_half_size, axis=-1)

    def in_goal(self, pos: jax.Array) -> jax.Array:
        return jnp.asarray(pos, _F32)[..., 0] <= self.goal_x_max

    def in_strip(self, pos: jax.Array) -> jax.Array:
        return jnp.asarray(pos, _F32)[..., 0] >= self.strip_x_min

    def reward_map(self, xy: jax.Array) -> jax.Array:
        """Reward of positions xy [..., 2] (float32 [...])."""
        r = jnp.where(self.in_strip(xy), self.strip_reward, 0.0)
        r = jnp.where(self.in_goal(xy), self.goal_reward, r)
        r = jnp.where(self.in_pit(xy), self.pit_reward, r)
        return r.astype(_F32)

    def _obs(self, pos):
        if self.normalize_obs:
            return (2.0 * (pos - self.low) / (self.high - self.low) - 1.0).astype(_F32)
        return pos

    # ---- protocol ----
    def reset(self, key: jax.Array) -> State:
        noise = self.start_noise * jax.random.normal(key, (2,), _F32)
        pos = jnp.clip(self.start + noise, self.low, self.high).astype(_F32)
        zero = jnp.zeros((), _F32)
        return State(pipeline_state=pos, obs=self._obs(pos), reward=zero, done=zero,
                     metrics={}, info={"pos": pos, "t": jnp.zeros((), jnp.int32)})

    def step(self, state: State, action: jax.Array) -> State:
        pos = state.pipeline_state + self.max_step * _clip_action(action)
        pos = jnp.clip(pos, self.low, self.high).astype(_F32)
        reward = self.reward_map(pos)
        if self.terminate_in_pit:
            done = self.in_pit(pos).astype(_F32)
        else:
            done = jnp.zeros((), _F32)
        info = dict(state.info)
        info["pos"] = pos
        info["t"] = state.info["t"] + 1
        return state.replace(pipeline_state=pos, obs=self._obs(pos), reward=reward, done=done, info=info)
