"""Host-stepped tasks by name: `gym:Hopper-v5` (gymnasium's MuJoCo tasks) and
`pybullet:HopperBulletEnv-v0` (pybullet-envs-gymnasium), stepped on the CPU by the host runner
(nfsac_jax/host_runner.py), never inside a compiled scan.

This module imports nothing heavy at import time: names are checked without gymnasium, which is
imported only when an environment is built (`pip install nfsac-jax[host]`; PyBullet tasks also need
`nfsac-jax[host-pybullet]`). The MJX and toy paths never import it beyond `is_host`.

Episodes: gymnasium's own TimeLimit (the id's `max_episode_steps`, 1000 for every task here, or the
config's episode_length) marks time-limit ends with `truncated`; the task's own ends with
`terminated`. The host runner keeps a plain list of environments and resets one itself the step it
ends, after reading the final observation (no vector env, so no autoreset mode is involved).
gymnasium 1.3.0's vector envs default to AutoresetMode.NEXT_STEP: the step after an episode's end
only resets (it returns the reset observation, reward 0), so a vector-env loop must drop that step
and would store the final observation from the previous step; the plain list avoids both.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

GYM_IDS = tuple(f"{task}-{v}" for task in ("Hopper", "HalfCheetah", "Walker2d", "Ant", "Humanoid")
                for v in ("v5", "v4"))
PYBULLET_IDS = ("HopperBulletEnv-v0", "Walker2DBulletEnv-v0", "HalfCheetahBulletEnv-v0", "AntBulletEnv-v0",
                "HumanoidBulletEnv-v0", "HumanoidFlagrunBulletEnv-v0", "HumanoidFlagrunHarderBulletEnv-v0")
PREFIXES = {"gym:": GYM_IDS, "pybullet:": PYBULLET_IDS}
INSTALL = {"gym:": "pip install 'nfsac-jax[host]'", "pybullet:": "pip install 'nfsac-jax[host,host-pybullet]'"}


def is_host(name) -> bool:
    """Whether `name` asks for a host task (a known prefix), known id or not."""
    return isinstance(name, str) and any(name.startswith(p) for p in PREFIXES)


def names() -> tuple[str, ...]:
    return tuple(p + i for p, ids in PREFIXES.items() for i in ids)


def env_seed(*parts: int) -> int:
    """The reset seed of one host environment from integer parts (the host runner's: config seed,
    seed index, env index, epoch, stream), independent of how many environments run."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0])


def split(name: str) -> tuple[str, str]:
    """(prefix, id) of a host task; ValueError naming the allowed prefixes and known ids."""
    for prefix, ids in PREFIXES.items():
        if isinstance(name, str) and name.startswith(prefix):
            task_id = name[len(prefix):]
            if task_id not in ids:
                raise ValueError(f"unknown {prefix[:-1]} task {name!r}; known ids after {prefix!r}: {', '.join(ids)}")
            return prefix, task_id
    raise ValueError(f"unknown host task {name!r}; allowed prefixes: {', '.join(PREFIXES)}")


def check_name(name: str) -> None:
    split(name)


def _gymnasium(prefix: str):
    try:
        import gymnasium
    except ImportError:
        raise ImportError(f"host tasks need gymnasium: {INSTALL[prefix]}") from None
    if prefix == "pybullet:":
        try:
            import pybullet_envs_gymnasium  # noqa: F401  (registers the *BulletEnv-v0 ids)
        except ImportError:
            raise ImportError(f"pybullet tasks need pybullet-envs-gymnasium: {INSTALL[prefix]}") from None
    else:
        try:
            import mujoco  # noqa: F401
            import imageio  # noqa: F401  (gymnasium.envs.mujoco imports it for rendering)
        except ImportError:
            raise ImportError(f"gym MuJoCo tasks need gymnasium's mujoco extra: {INSTALL[prefix]}") from None
    return gymnasium


def available(name: str) -> Optional[str]:
    """None when `name` can be built here, else why not (one line)."""
    try:
        _gymnasium(split(name)[0])
    except (ImportError, ValueError) as err:
        return str(err)
    return None


class HostEnv:
    """One gymnasium environment with actions in [-1, 1] (rescaled to the task's box) and float32
    observations. `reset(seed)` -> obs; `step(action)` -> (obs, reward, terminated, truncated)."""

    def __init__(self, name: str, episode_length: Optional[int] = None):
        prefix, task_id = split(name)
        gym = _gymnasium(prefix)
        kwargs = {} if episode_length is None else {"max_episode_steps": int(episode_length)}
        # disable_env_checker: the checker re-validates every step (slow; these tasks are known good)
        self.env = gym.make(task_id, disable_env_checker=True, **kwargs)
        space = self.env.action_space
        self.low = np.asarray(space.low, np.float64)
        self.high = np.asarray(space.high, np.float64)
        self.observation_size = int(np.prod(self.env.observation_space.shape))
        self.action_size = int(np.prod(space.shape))
        self.episode_length = int(self.env.spec.max_episode_steps)

    def reset(self, seed: Optional[int] = None) -> np.ndarray:
        obs, _ = self.env.reset(seed=seed)
        return np.asarray(obs, np.float32).reshape(-1)

    def step(self, action):
        a = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        obs, reward, terminated, truncated, _ = self.env.step(self.low + 0.5 * (a + 1.0) * (self.high - self.low))
        return np.asarray(obs, np.float32).reshape(-1), float(reward), bool(terminated), bool(truncated)

    def close(self):
        self.env.close()


class Spec:
    """Sizes of a host task, for `trainer.Program(cfg, env=Spec(...))`: the program builds its
    networks from them and never steps this env (the host runner steps the HostEnvs)."""

    def __init__(self, observation_size: int, action_size: int, episode_length: int):
        self.observation_size, self.action_size, self.episode_length = observation_size, action_size, episode_length

    def reset(self, key):  # pragma: no cover - never called by the host runner
        raise RuntimeError("a host task is stepped by nfsac_jax.host_runner, not in a compiled program")

    step = reset


def spec(name: str, episode_length: Optional[int] = None) -> Spec:
    """The Spec of host task `name` (made once and closed to read its sizes); ValueError if the task's
    packages are missing."""
    why = available(name)
    if why is not None:
        raise ValueError(why)
    env = HostEnv(name, episode_length)
    try:
        return Spec(env.observation_size, env.action_size, env.episode_length)
    finally:
        env.close()


def step_envs(envs, actions, final, reward, flags, nxt):
    """Step each env of `envs` on its row of `actions` and reset the ones whose episode ended, after
    reading their final observation: into final [k, o], reward [k] (float64), flags [k, 2]
    (terminated, truncated) and nxt [k, o] (the next observation: the reset one where it ended)."""
    for j, env in enumerate(envs):
        obs, reward[j], term, trunc = env.step(actions[j])
        final[j], flags[j] = obs, (term, trunc)
        nxt[j] = env.reset() if (term or trunc) else obs


class HostEnvs:
    """cfg.seeds x n host environments of task cfg.env (seed-major), stepped one after another
    (`_step_all`; nfsac_jax/host_workers.py steps them in processes); each resets itself the step
    its episode ends, after its final observation was read. Seed s's environments are seeded from
    (config seed, first_seed + s, env index, `epoch`, `stream`): they do not depend on how many seeds
    run."""

    def __init__(self, cfg, n: int):
        self.cfg, self.n = cfg, n
        self.envs = [[HostEnv(cfg.env, cfg.episode_length) for _ in range(n)] for _ in range(cfg.seeds)]
        first = self.envs[0][0]
        self.obs_size, self.act_size, self.episode_length = first.observation_size, first.action_size, first.episode_length
        self.ep_return = np.zeros((cfg.seeds, n), np.float64)

    def _reset_all(self, seeds) -> np.ndarray:
        """Reset every env (seed-major) with its seed -> first observations [seeds * n, o]."""
        return np.stack([env.reset(seed=seed) for env, seed in zip((e for row in self.envs for e in row), seeds)])

    def _step_all(self, actions, final, reward, flags, nxt):
        """step_envs over every env (seed-major rows)."""
        step_envs([env for row in self.envs for env in row], actions, final, reward, flags, nxt)

    def reset(self, epoch: int, stream: int = 0) -> np.ndarray:
        seeds = [env_seed(self.cfg.seed, self.cfg.first_seed + s, i, epoch, stream) for s in range(self.cfg.seeds)
                 for i in range(self.n)]
        obs = self._reset_all(seeds).astype(np.float32).reshape(self.cfg.seeds, self.n, self.obs_size)
        self.ep_return[:] = 0.0
        return obs

    def step(self, action: np.ndarray):
        """-> (final obs, reward, terminal, next obs (reset where the episode ended), finished
        returns per seed)."""
        k, shape = self.cfg.seeds * self.n, (self.cfg.seeds, self.n)
        final, nxt = np.empty((k, self.obs_size), np.float32), np.empty((k, self.obs_size), np.float32)
        reward, flags = np.empty(k, np.float64), np.empty((k, 2), bool)
        self._step_all(np.asarray(action).reshape(k, self.act_size), final, reward, flags, nxt)
        self.ep_return += reward.reshape(shape)  # running returns, summed step by step (float64)
        ended = flags.any(axis=1).reshape(shape)
        finished = [list(self.ep_return[s][ended[s]]) for s in range(self.cfg.seeds)]
        self.ep_return[ended] = 0.0
        obs = (self.obs_size,)
        return (final.reshape(shape + obs), reward.astype(np.float32).reshape(shape),
                flags[:, 0].astype(np.float32).reshape(shape), nxt.reshape(shape + obs), finished)

    def close(self):
        for row in self.envs:
            for env in row:
                env.close()


def run_episodes(envs, obs, act, steps: int, keep_obs: bool = True):
    """Step `envs` in lockstep from their first observations `obs` [n, o], at most `steps` steps,
    each until its episode ends: `act(obs [n, o], t) -> actions [n, a]` once per step (an ended
    env's row holds its last observation and its action is not used). -> (obs [n, steps+1, o], or
    None without keep_obs; alive [n, steps+1]; rewards [n, steps], float64): alive is True up to and
    including each episode's last observation; after it obs and rewards are 0."""
    n = len(envs)
    current = np.array(obs, np.float32)
    history = np.zeros((n, steps + 1, current.shape[1]), np.float32) if keep_obs else None
    if keep_obs:
        history[:, 0] = current
    alive = np.zeros((n, steps + 1), bool)
    rewards = np.zeros((n, steps), np.float64)
    alive[:, 0] = live = np.ones(n, bool)
    for t in range(steps):
        if not live.any():
            break
        action = np.asarray(act(current, t))
        alive[:, t + 1] = live  # the observation this step returns is real, the last one too
        for i in np.flatnonzero(live):
            current[i], rewards[i, t], terminated, truncated = envs[i].step(action[i])
            live[i] = not (terminated or truncated)
        if keep_obs:
            history[:, t + 1] = np.where(alive[:, t + 1, None], current, 0.0)
    return history, alive, rewards


def rollout(name: str, episode_length: Optional[int], act, seeds, keys):
    """Episodes of a policy on fresh host environments of task `name`, one per entry of `seeds`
    (each env's reset seed), stepped in lockstep (`run_episodes`): `act(obs [n, o], key) -> actions
    [n, a]` is called once per step with the step's entry of `keys` (at least the episode length of
    them). -> obs [n, T+1, o], alive [n, T+1], rewards [n, T] (numpy, float32), as
    trainer.Program.rollout gives for compiled tasks: alive is True up to and including each
    episode's last observation; after it the env is no longer stepped and its obs and rewards are 0."""
    envs = [HostEnv(name, episode_length) for _ in seeds]
    try:
        T = envs[0].episode_length
        if len(keys) < T:
            raise ValueError(f"keys: expected at least the episode length {T}, got {len(keys)}")
        first = np.stack([env.reset(seed=int(seed)) for env, seed in zip(envs, seeds)])
        obs, alive, rewards = run_episodes(envs, first, lambda o, t: act(o, keys[t]), T)
        return obs, alive, rewards.astype(np.float32)
    finally:
        for env in envs:
            env.close()
