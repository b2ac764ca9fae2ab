"""Does a trained ant walk or stand? The final policy of every seed of an ant run, rolled out
deterministically on an MJX ant task: its return, episode length, forward speed and the share of its
steps inside the healthy z-range. The measurement behind docs/RESULTS.md's "Ant" reading (a return
near 1,000 is an ant that stands: its healthy reward of 1 per step).

    python docs/ant_gait.py RUN_DIR [TASK] [EPISODES]
        TASK: the task to roll out on (default: the run's own; `ant` or `ant_no_termination`, so a
        policy trained without early episode ends can be tried on the ant that has them)
        EPISODES: per seed (default 2)

One line per seed, then the seeds' mean. Speed is the torso's x-velocity (qvel[0], the observation's
14th entry) averaged over the steps before the episode ended. Not part of the library; on the 2-core
CPU a 5-seed run takes about a minute (one compile, then 1,000 MJX steps per seed).
"""
from __future__ import annotations

import sys

import numpy as np

ANT_TASKS = ("ant", "ant_no_termination")
VX = 13  # the observation: qpos[2:] (z, orientation, 8 joints: 13 values), then qvel (x-velocity first)


def gait(run_dir: str, task: str | None = None, episodes: int = 2) -> list[dict]:
    """Per seed: {seed, return, length, vx, healthy} (means over `episodes` deterministic episodes)."""
    import jax

    import envs
    from nfsac_jax.runner import load_all, run_config
    from nfsac_jax.trainer import Program

    cfg = run_config(run_dir)  # checked before any policy is built
    task = task or cfg.env
    if cfg.env not in ANT_TASKS or task not in ANT_TASKS:
        raise SystemExit(f"TASK: {task!r} (run trained {cfg.env!r}); allowed: {', '.join(ANT_TASKS)} for both")
    program, params = load_all(run_dir)[:2]
    if task != cfg.env:  # the same policy on the other ant: same observation and action sizes
        program = Program(cfg, env=envs.make(task, episode_length=cfg.episode_length))
    low, high = program.eval_env.unwrapped._healthy_z_range  # the Brax ant's own range (0.2-1.0 m)
    rollout = jax.jit(program.rollout, static_argnums=(2, 3))
    out = []
    for seed in range(cfg.seeds):
        p = jax.tree_util.tree_map(lambda x: x[seed], params)
        obs, alive, rewards = jax.device_get(rollout(p, jax.random.PRNGKey(seed), episodes, True))
        live = alive[:, 1:]  # the steps taken before the episode ended
        z = obs[:, 1:, 0]
        out.append({"seed": seed, "return": float(np.mean(np.sum(rewards * live, axis=1))),
                    "length": float(np.mean(np.sum(live, axis=1))),
                    "vx": float(np.sum(obs[:, 1:, VX] * live) / np.sum(live)),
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
