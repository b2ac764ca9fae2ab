"""How much of the paper's KL to a Gaussian is correlation between action dimensions? The paper
standardises each dimension of a state's actions by its own mean and std, then scores them against
N(0, I) (nfsac_jax.analysis.kl_to_standard_normal). A Gaussian whose dimensions correlate reads more
than 0 there. The KL splits exactly in two, with R the standardised actions' correlation matrix:

    KL(pi' || N(0, I)) = KL(pi' || N(0, R))  +  KL(N(0, R) || N(0, I)),   the second = -log det(R) / 2,

the first the shape no Gaussian has (the KL to the Gaussian of the same mean and full covariance),
the second what a Gaussian with those correlations would read. This script measures both, per seed
of a run's final policies, at STATES states of the policy's own stochastic rollouts with SAMPLES
samples each (before tanh, as the in-training column). With n samples the plug-in -log det(R)/2 is
biased up by ~d(d-1)/(4n) (0.0034 for 17 dimensions at n = 20,000); that first-order term is subtracted.

    python docs/kl_parts.py RUN_DIR

One line per seed. Not part of the library; on the 2-core CPU a 5-seed rllab humanoid run takes a few
minutes.
"""
from __future__ import annotations

import os
import sys

import numpy as np

STATES, SAMPLES = 100, 20_000

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from kl_states import _pick, run_script  # noqa: E402  (the same choice of states, the same command line)


def kl_parts(run_dir: str) -> list[dict]:
    """Per seed: {seed, states, kl, correlation, shape} (means over the states; kl = correlation + shape)."""
    import jax
    import jax.numpy as jnp

    from nfsac_jax import analysis
    from nfsac_jax.runner import load_all, run_config

    cfg = run_config(run_dir)  # checked before any policy is built
    program, params = load_all(run_dir)[:2]
    rollout = jax.jit(program.rollout, static_argnums=(2, 3))

    @jax.jit
    def one_state(p, obs, key):
        a, log_probs = program.policy.sample_n(p, obs[None], key, SAMPLES, squash=False)
        kl = analysis.kl_to_standard_normal(a, log_probs)[0]
        z = a[0] - jnp.mean(a[0], axis=0)
        z = z / jnp.sqrt(jnp.mean(z * z, axis=0))
        corr = z.T @ z / SAMPLES
        d = corr.shape[0]
        return kl, -0.5 * jnp.linalg.slogdet(corr)[1] - d * (d - 1) / (4.0 * SAMPLES)

    rng = np.random.default_rng(0)
    out = []
    for seed in range(cfg.seeds):
        p = jax.tree_util.tree_map(lambda x: x[seed], params)
        obs, alive, _ = jax.device_get(rollout(p, jax.random.PRNGKey(seed), 2, False))
        states = _pick(obs, alive, STATES, rng)
        kls, corrs = map(np.asarray, zip(*[jax.device_get(one_state(p, jnp.asarray(o), jax.random.PRNGKey(i)))
                                           for i, o in enumerate(states)]))
        ok = np.isfinite(kls)  # a state float32 cannot standardise is NaN (the estimator's rule)
        out.append({"seed": seed, "states": int(ok.sum()), "kl": float(kls[ok].mean()),
                    "correlation": float(corrs[ok].mean()), "shape": float((kls - corrs)[ok].mean())})
    return out


def main(argv) -> int:
    return run_script(argv, __doc__, kl_parts, lambda r: f"seed {r['seed']} ({r['states']} states): KL {r['kl']:.4f}"
                      f" = correlation {r['correlation']:.4f} + shape {r['shape']:.4f}")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
