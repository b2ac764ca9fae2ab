"""Does a trained policy walk, run or stand? The final policy of every seed of an ant, rllab
humanoid or sparse humanoid run, rolled out deterministically on its MJX task: its return, episode
length, forward speed and the share of its steps inside the healthy z-range. The measurement
behind docs/RESULTS.md's "Ant" reading (a return near 1,000 is an ant that stands: its healthy
reward of 1 per step) and its check of the rllab humanoid's return (its reward is the COM's x-velocity plus 0.2 per step, less small costs, so
return / length - 0.2 should be about the speed measured here from the COM's path), and of the
sparse humanoid's (1 per step while the COM is 0.6 m or more from x = 0: a return near the episode's
length is a humanoid that got there fast and stayed up; the root's x-velocity says which way it went).

    python docs/gait.py RUN_DIR [TASK] [EPISODES]
        TASK: the task to roll out on (default: the run's own; for an ant run `ant` or
        `ant_no_termination`, so a policy trained without early episode ends can be tried on the
        ant that has them)
        EPISODES: per seed (default 2)

One line per seed, then the seeds' mean. Speed, averaged over the steps before the episode ended:
on the ants the torso's x-velocity (qvel[0], the observation's 14th entry); on the rllab humanoid
the x-velocity of the centre of mass, from its position (the observation's last 3 entries) one
step apart; on the sparse humanoid the root's x-velocity (qvel[0], the observation's 23rd entry).
Not part of the library; on the 2-core CPU a 5-seed run takes under a minute (one compile, then
1,000 MJX steps per seed). A moving policy's figures depend on the machine's float rounding (1,000
steps amplify it; docs/RESULTS.md, "Ant": 0.31 against 0.39 m/s for one seed at AVX2 and SSE4.2), so
compare them on one machine, over several episodes.
"""
from __future__ import annotations

import sys

import numpy as np

ANT_TASKS = ("ant", "ant_no_termination")


def _root(vx: int):
    """Speed and height of a Brax task whose observation starts with qpos[2:] (root z first) and has
    the root's x-velocity (qvel[0]) at index `vx`: (x-velocity [n, T], root z [n, T]) after each step,
    from observations [n, T+1, o]."""
    return lambda obs, dt: (obs[:, 1:, vx], obs[:, 1:, 0])


def _humanoid_rllab(obs, dt):
    """(COM x-velocity over each step, root z after it), from the rllab observation: qpos (x, y, z
    first) ... subtree_com of the torso (the last 3)."""
    return np.diff(obs[:, :, -3], axis=1) / dt, obs[:, 1:, 2]


# a run's task -> (the tasks its policy may be rolled out on, speed and height from the observations)
# (qvel[0] follows qpos[2:]: 13 values on the ant (z, orientation, 8 joints), 22 on Brax's humanoid)
FAMILIES = {"ant": (ANT_TASKS, _root(13)), "ant_no_termination": (ANT_TASKS, _root(13)),
            "humanoid_rllab": (("humanoid_rllab",), _humanoid_rllab),
            "sparse_humanoid": (("sparse_humanoid",), _root(22))}


def gait(run_dir: str, task: str | None = None, episodes: int = 2) -> list[dict]:
    """Per seed: {seed, return, length, vx, healthy} (means over `episodes` deterministic episodes)."""
    import jax

    import envs
    from nfsac_jax.runner import load_all, run_config
    from nfsac_jax.trainer import Program

    cfg = run_config(run_dir)  # checked before any policy is built
    task = task or cfg.env
    if cfg.env not in FAMILIES:
        raise SystemExit(f"RUN_DIR: {run_dir!r} trained {cfg.env!r}; allowed: runs of {', '.join(FAMILIES)}")
    tasks, speed_and_height = FAMILIES[cfg.env]
    if task not in tasks:
        raise SystemExit(f"TASK: {task!r} (run trained {cfg.env!r}); allowed: {', '.join(tasks)}")
    program, params = load_all(run_dir)[:2]
    if task != cfg.env:  # the same policy on the other ant: same observation and action sizes
        program = Program(cfg, env=envs.make(task, episode_length=cfg.episode_length))
    env = program.eval_env.unwrapped
    low, high = env._healthy_z_range  # the Brax task's own range (ant 0.2-1.0 m, rllab humanoid 0.8-2.0)
    rollout = jax.jit(program.rollout, static_argnums=(2, 3))
    out = []
    for seed in range(cfg.seeds):
        p = jax.tree_util.tree_map(lambda x: x[seed], params)
        obs, alive, rewards = jax.device_get(rollout(p, jax.random.PRNGKey(seed), episodes, True))
        live = alive[:, 1:]  # the steps taken before the episode ended
        vx, z = speed_and_height(obs, float(env.dt))
        out.append({"seed": seed, "return": float(np.mean(np.sum(rewards * live, axis=1))),
                    "length": float(np.mean(np.sum(live, axis=1))),
                    "vx": float(np.sum(vx * live) / np.sum(live)),
                    "healthy": float(np.sum(((z >= low) & (z <= high)) * live) / np.sum(live))})
    return out


def main(argv) -> int:
    if not 1 <= len(argv) <= 3:
        raise SystemExit(__doc__)
    episodes = argv[2] if len(argv) > 2 else "2"
    if not episodes.isdigit() or int(episodes) < 1:
        raise SystemExit(f"EPISODES: {episodes!r}; allowed: an integer >= 1")
    try:
        rows = gait(argv[0], argv[1] if len(argv) > 1 else None, int(episodes))
    except (FileNotFoundError, ValueError) as err:  # not a run folder: one line, as the CLI says it
        raise SystemExit(str(err)) from None
    for r in rows:
        print(f"seed {r['seed']}: return {r['return']:.0f}, length {r['length']:.0f}, "
              f"x-velocity {r['vx']:.2f} m/s, healthy {100 * r['healthy']:.0f}% of steps")
    mean = {k: float(np.mean([r[k] for r in rows])) for k in ("return", "length", "vx", "healthy")}
    print(f"mean over {len(rows)} seeds: return {mean['return']:.0f}, length {mean['length']:.0f}, "
          f"x-velocity {mean['vx']:.2f} m/s, healthy {100 * mean['healthy']:.0f}% of steps")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
