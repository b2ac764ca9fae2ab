"""How readily an ant ends its episode under uniform random actions: our MJX ant (Brax's, as training
uses it: `envs.make("ant")`) against gymnasium's Ant (MuJoCo's C solver), the measurement quoted in
docs/RESULTS.md ("Ant").

    python docs/ant_termination.py [EPISODES] [GYM_ID] [ITERATIONS,LS_ITERATIONS]
        (defaults: 16, Ant-v4, and the MJX solver settings of Brax's ant: 1,4)

For each action amplitude A (actions uniform in [-A, A] on every joint) it prints how many episodes
ended before the 1,000-step limit, whether the torso left the healthy range (0.2-1.0 m) above or
below, the median episode length and the median of each episode's highest torso z. Not part of
the library; the 2-core CPU runs it in about a minute.
"""
from __future__ import annotations

import sys

import numpy as np

AMPLITUDES = (0.3, 0.6, 1.0)
STEPS = 1000


def mjx(episodes: int, solver=None):
    import jax
    import jax.numpy as jnp

    import envs

    env = envs.make("ant")
    if solver is not None:  # the Brax env under our wrappers holds the MJX model (`sys`)
        task = env
        while type(task).__name__ != "BraxTask":
            task = task.env
        task.env.sys = task.env.sys.tree_replace({"opt.iterations": solver[0], "opt.ls_iterations": solver[1]})

    def episode(amp, key):
        k_reset, k_act = jax.random.split(key)

        def body(carry, k):
            s, alive = carry
            s2 = env.step(s, amp * jax.random.uniform(k, (env.action_size,), minval=-1, maxval=1))
            ended = alive * s2.done * (1 - s2.info["truncation"])
            return (s2, alive * (1 - s2.done)), (s2.obs[0], alive, ended)  # obs[0]: the torso's z

        _, (z, alive, ended) = jax.lax.scan(body, (env.reset(k_reset), 1.0), jax.random.split(k_act, STEPS))
        z_end = jnp.sum(jnp.where(ended > 0, z, 0.0))
        z_max = jnp.max(jnp.where(alive > 0, z, -jnp.inf))
        return jnp.sum(ended) > 0, z_end, jnp.sum(alive), z_max

    amps = jnp.repeat(jnp.asarray(AMPLITUDES), episodes)
    keys = jax.random.split(jax.random.PRNGKey(0), len(amps))
    out = [np.asarray(x) for x in jax.jit(jax.vmap(episode))(amps, keys)]
    for i, amp in enumerate(AMPLITUDES):
        yield (amp,) + tuple(x[i * episodes:(i + 1) * episodes] for x in out)


def gym(episodes: int, name: str):
    import gymnasium

    for amp in AMPLITUDES:
        env = gymnasium.make(name)
        rng = np.random.default_rng(0)
        rows = []
        for ep in range(episodes):
            env.reset(seed=ep)
            z_max, steps, term = -np.inf, 0, False
            while steps < STEPS:
                _, _, term, trunc, _ = env.step(amp * rng.uniform(-1, 1, env.action_space.shape))
                steps += 1
                z = float(env.unwrapped.data.qpos[2])
                z_max = max(z_max, z)
                if term or trunc:
                    break
            rows.append((term, z if term else 0.0, steps, z_max))
        yield (amp,) + tuple(np.asarray(c) for c in zip(*rows))


def report(label, rows):
    for amp, ended, z_end, steps, z_max in rows:
        ended = ended.astype(bool)
        print(f"{label} amplitude {amp}: ended early {ended.sum()}/{len(ended)} (torso above 1.0 m: "
              f"{(z_end[ended] > 1.0).sum()}, below 0.2 m: {(z_end[ended] < 0.2).sum()}), median length "
              f"{np.median(steps):.0f} steps, median highest torso z {np.median(z_max):.2f} m")


def main(argv) -> int:
    episodes = int(argv[0]) if argv else 16
    name = argv[1] if len(argv) > 1 else "Ant-v4"
    solver = tuple(int(v) for v in argv[2].split(",")) if len(argv) > 2 else None
    report("MJX ant" + (f" (solver iterations {solver[0]}, line search {solver[1]})" if solver else ""),
           mjx(episodes, solver))
    report(f"gymnasium {name}", gym(episodes, name))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
