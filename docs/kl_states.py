"""Does the KL to a Gaussian depend on which states it is measured at? Each seed's final policy of a
run, its KL between the standardised policy and N(0, I) (500 samples per state, the in-training
column's measure, nfsac_jax.analysis.mean_kl_to_standard_normal) at three sets of 500 states:
its own deterministic rollouts, its own stochastic rollouts (the states its training data came
from late in the run), and rollouts of uniform random actions (like the start steps' states, which
a replay buffer holds until it wraps). The check behind docs/RESULTS.md's reading of the rllab
humanoid's in-training KL, which fell after 1M steps.

    python docs/kl_states.py RUN_DIR

One line per seed. Not part of the library; on the 2-core CPU a 5-seed rllab humanoid run takes
about a minute.
"""
from __future__ import annotations

import sys

import numpy as np

STATES, SAMPLES, ENVS, RANDOM_STEPS = 500, 500, 64, 100


def _pick(obs, alive, n, rng):
    """n states (without replacement) of those reached before the episode ended."""
    obs, alive = np.asarray(obs), np.asarray(alive)
    obs, alive = obs.reshape(-1, obs.shape[-1]), alive.reshape(-1)
    idx = np.flatnonzero(alive)
    return obs[rng.choice(idx, size=min(n, idx.size), replace=False)]


def kl_by_states(run_dir: str) -> list[dict]:
    """Per seed: {seed, own_deterministic, own_stochastic, random_actions} mean KLs."""
    import jax
    import jax.numpy as jnp

    from nfsac_jax import analysis
    from nfsac_jax.runner import load_all, run_config

    cfg = run_config(run_dir)  # checked before any policy is built
    program, params = load_all(run_dir)[:2]
    env = program.eval_env
    rollout = jax.jit(program.rollout, static_argnums=(2, 3))

    @jax.jit
    def random_rollouts(key):
        k_reset, k_act = jax.random.split(key)
        states = jax.vmap(env.reset)(jax.random.split(k_reset, ENVS))

        def step(carry, k):
            s, alive = carry
            a = jax.random.uniform(k, (ENVS, env.action_size), minval=-1.0, maxval=1.0)
            return (jax.vmap(env.step)(s, a), alive & (s.done <= 0)), (s.obs, alive)

        _, (obs, alive) = jax.lax.scan(step, (states, jnp.ones((ENVS,), bool)),
                                       jax.random.split(k_act, RANDOM_STEPS))
        return obs, alive

    @jax.jit
    def kl(p, states, key):
        actions, log_probs = program.policy.sample_n(p, states, key, SAMPLES, squash=False)
        return analysis.mean_kl_to_standard_normal(actions, log_probs)

    rng = np.random.default_rng(0)
    random_states = _pick(*jax.device_get(random_rollouts(jax.random.PRNGKey(123))), STATES, rng)
    out = []
    for seed in range(cfg.seeds):
        p = jax.tree_util.tree_map(lambda x: x[seed], params)
        sets = {}
        for name, deterministic in (("own_deterministic", True), ("own_stochastic", False)):
            obs, alive, _ = jax.device_get(rollout(p, jax.random.PRNGKey(seed), 2, deterministic))
            sets[name] = _pick(obs, alive, STATES, rng)
        sets["random_actions"] = random_states
        out.append({"seed": seed, **{k: float(kl(p, jnp.asarray(v), jax.random.PRNGKey(7))) for k, v in sets.items()},
                    "states": {k: len(v) for k, v in sets.items()}})
    return out


def run_script(argv, usage: str, measure, line) -> int:
    """`python docs/SCRIPT.py RUN_DIR`: measure(RUN_DIR) -> rows, one printed line(row) each; a bad
    argument or folder exits with one line (docs/kl_parts.py runs the same way)."""
    if len(argv) != 1:
        raise SystemExit(usage)
    try:
        rows = measure(argv[0])
    except (FileNotFoundError, ValueError) as err:  # not a run folder: one line, as the CLI says it
        raise SystemExit(str(err)) from None
    for r in rows:
        print(line(r))
    return 0


def main(argv) -> int:
    return run_script(argv, __doc__, kl_by_states, lambda r: f"seed {r['seed']}: " + ", ".join(
        f"{k.replace('_', ' ')} ({r['states'][k]} states) {r[k]:.4f}"
        for k in ("own_deterministic", "own_stochastic", "random_actions")))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
