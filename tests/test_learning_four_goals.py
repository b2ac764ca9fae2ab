"""SAC-NF learns the four-goal navigation task (supplementary 'toy navigation').

Criterion: after the paper's 10,000 steps (500 epochs of 20), with 5 vmapped seeds,
  1. every seed's deterministic policy ends its episode within 0.25 of a goal (it learned the task:
     a random policy ends ~1 away), and
  2. pooling 100 sampled (stochastic) episodes of each seed, at least three distinct goals are each
     the end point (within 0.25) of at least 5% of the episodes.
Criterion 2 pools the seeds: it says nothing of one policy. Per seed (docs/TOY.md, the toy grid) the
paper's preset reached 1 or 2 goals (1.8 per seed) and Gaussian SAC at the same alpha more (3.2), so no
test asserts a per-seed or SAC-NF-over-SAC claim.
"""
import jax
import numpy as np
import pytest

import nfsac_jax


@pytest.mark.slow
def test_sacnf_learns_four_goals_and_reaches_three_goals():
    res = nfsac_jax.train("four_goals-sacnf")
    program, cfg = res.program, res.config
    goals = np.asarray(program.eval_env.unwrapped.goals)
    rollout = jax.jit(program.rollout, static_argnums=(2, 3))
    ends = []
    for s in range(cfg.seeds):
        params = jax.tree_util.tree_map(lambda x: x[s], res.state.params["policy"])
        det_obs, _, _ = rollout(params, jax.random.PRNGKey(100 + s), 1, True)
        d_det = np.linalg.norm(np.asarray(det_obs)[0, -1, :2][None] - goals, axis=-1).min()
        assert d_det < 0.25, f"seed {s}: deterministic policy ends {d_det:.2f} from the closest goal"
        obs, _, _ = rollout(params, jax.random.PRNGKey(s), 100, False)
        ends.append(np.asarray(obs)[:, -1, :2])
    ends = np.concatenate(ends)
    dist = np.linalg.norm(ends[:, None, :] - goals[None], axis=-1)
    reached = dist.min(1) < 0.25
    shares = np.bincount(dist.argmin(1)[reached], minlength=4) / len(ends)
    assert (shares >= 0.05).sum() >= 3, f"share of sampled episodes ending at each goal: {shares}"
    # the run also logged a learning curve: the last evaluation beats the first
    first = np.mean([r["eval_return"] for r in res.rows if r["env_steps"] == cfg.eval_every])
    last = np.mean([r["eval_return"] for r in res.rows if r["env_steps"] == cfg.steps])
    assert last > first
