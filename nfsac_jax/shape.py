"""`nfsac analyse RUN_DIR`: the paper's policy-shape analysis of a trained run.

For every seed: states from the agent's own (sampled) rollouts; on them, the gap statistic of
actions per state (k = 1..10, gap differences k1-k2 and k1-k10), skewness and excess kurtosis of
the same samples, and the KL between the standardised policy and N(0, I). Samples are the flow's
output before tanh (the distribution the flows shape; a Gaussian policy is exactly Gaussian there).
Paper defaults: 500 states x 250 actions (gap, moments), 1,000 states x 500 samples (KL).
Writes analysis.json and analysis.png into the run folder.
"""
from __future__ import annotations

import json
import os

import jax
import numpy as np

from nfsac_jax import analysis


def not_analysable(algo: str) -> str | None:
    """Why a run trained by `algo` has no policy shape to measure (a one-line error), or None. TD3
    acts deterministically and never trains its Gaussian head (trainer.Program.analyses)."""
    if algo == "sac":
        return None
    return f"algo: the shape analysis measures a stochastic policy; allowed: sac, this run has {algo}"


def gaussian_counterpart_params(cfg: dict, obs_size: int, act_size: int) -> int:
    """Policy parameters of the paper's Gaussian SAC at this task: 2 hidden layers of 256
    (16 for the toy tasks), conditional scale."""
    hidden = (16, 16) if cfg["env"] in ("four_goals", "pitfall") else (256, 256)
    return analysis.policy_param_count(dict(env=cfg["env"], policy="gaussian", flows=0, base="conditional",
                                            hidden=hidden), obs_size, act_size)


def rollout_states(agent, key, n_states: int, episodes: int = 16):
    """Observed states of the agent's own sampled episodes (alive steps only), [N, obs]."""
    obs, alive, _ = agent.rollout(key, episodes, deterministic=False)
    states = np.asarray(obs)[np.asarray(alive)]
    if len(states) < n_states:  # short episodes (pits, falls): roll more
        more, alive2, _ = agent.rollout(jax.random.fold_in(key, 1), episodes * 4, deterministic=False)
        states = np.concatenate([states, np.asarray(more)[np.asarray(alive2)]])
    return states


def analyse_run(run_dir: str, seeds=None, key: int = 0, n_gap_states: int = 500, n_gap_actions: int = 250,
                n_kl_states: int = 1000, n_kl_samples: int = 500, ks=tuple(range(1, 11)), n_refs: int = 10,
                figure: bool = True) -> dict:
    from nfsac_jax.runner import atomic_write, load, run_config

    cfg = run_config(run_dir).to_dict()  # a bad folder fails here, before any seed is analysed
    why = not_analysable(cfg["algo"])
    if why:
        raise ValueError(why)
    seeds = range(cfg["seeds"]) if seeds is None else seeds
    per_seed, example = [], None
    for s in seeds:
        agent = load(run_dir, seed=s)
        k = jax.random.fold_in(jax.random.PRNGKey(key), s)
        states = rollout_states(agent, k, max(n_gap_states, n_kl_states))

        def sample_fn(obs, kk, n, agent=agent):
            return agent.policy.sample_n(agent.params, obs, kk, n, squash=False)

        report = analysis.policy_shape_report(
            sample_fn, states, jax.random.fold_in(k, 2), n_gap_states=n_gap_states, n_gap_actions=n_gap_actions,
            n_kl_states=n_kl_states, n_kl_samples=n_kl_samples, ks=ks, n_refs=n_refs)
        report["seed"] = s
        per_seed.append(report)
        if example is None:
            example = (agent, states)
    agent = example[0]
    n_params = analysis.count_params(agent.params)
    n_gauss = gaussian_counterpart_params(cfg, agent.program.obs_size, agent.program.act_size)
    keys = [k for k in per_seed[0] if k != "seed"]
    result = {
        "run": os.path.abspath(run_dir),
        "policy": cfg["policy"], "flows": cfg["flows"], "env": cfg["env"],
        "samples": "flow output before tanh",
        "mean": {k: float(np.mean([r[k] for r in per_seed])) for k in keys},
        "std_over_seeds": {k: float(np.std([r[k] for r in per_seed])) for k in keys},
        "per_seed": per_seed,
        "policy_params": n_params,
        "gaussian_sac_policy_params": n_gauss,
        "param_ratio_to_gaussian_sac": n_params / n_gauss,
    }
    atomic_write(os.path.join(run_dir, "analysis.json"), json.dumps(result, indent=2))
    if figure:
        result["figure"] = shape_figure(example[0], example[1], os.path.join(run_dir, "analysis.png"))
    return result


def shape_figure(agent, states, path: str, n_states: int = 4, n: int = 2000) -> str:
    """Sampled pre-tanh actions (first two dimensions) at a few observed states."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    idx = np.linspace(0, len(states) - 1, n_states).astype(int)
    acts, _ = agent.policy.sample_n(agent.params, states[idx], jax.random.PRNGKey(7), n, squash=False)
    acts = np.asarray(acts)
    fig, axes = plt.subplots(1, n_states, figsize=(3.4 * n_states, 3.3))
    for i, ax in enumerate(np.atleast_1d(axes)):
        if acts.shape[-1] >= 2:
            ax.hist2d(acts[i, :, 0], acts[i, :, 1], bins=60, cmap="magma")
            ax.set_ylabel("a_pre[1]")
        else:
            ax.hist(acts[i, :, 0], bins=60)
        ax.set_xlabel("a_pre[0]")
        ax.set_title(f"state {idx[i]}")
    fig.suptitle("policy samples before tanh")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
