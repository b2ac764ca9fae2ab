"""A short training run on one MJX task (CPU): the whole trainer path with a Brax/MJX environment."""
import numpy as np
import pytest

from nfsac_jax.config import resolve
from nfsac_jax.runner import run


@pytest.mark.mjx
def test_sacnf_trains_on_mjx_hopper(tmp_path):
    cfg = resolve("hopper-sacnf-fast", seeds=2, num_envs=2, updates_per_iter=2, batch_size=8, buffer_size=64,
                  start_steps=4, eval_every=8, steps=16, eval_episodes=1, episode_length=10,
                  hidden=(16,), critic_hidden=(16,), analysis_every=0, checkpoint_every=0,
                  out=str(tmp_path / "hopper"))
    result = run(cfg, progress=False)
    assert [r["env_steps"] for r in result.rows] == [8, 8, 16, 16]
    assert all(np.isfinite(r["q_loss"]) and np.isfinite(r["eval_return"]) for r in result.rows)
    assert result.rows[-1]["updates"] > 0
    assert result.summary["policy_params"] > 0
    # the checkpoint holds the MJX physics state (some of its arrays are empty) and restores
    import dataclasses

    more = run(dataclasses.replace(cfg, steps=24), resume=True, progress=False)
    assert [r["env_steps"] for r in more.rows][-2:] == [24, 24]
    assert more.rows[:4] == result.rows


@pytest.mark.mjx
def test_overlapped_evaluation_on_mjx_hopper():
    """eval_mode overlap (the fast presets' mode) with MJX states: the evaluation episodes and the
    training envs step as one batch, and the reported returns are those of eval_mode end."""
    kw = dict(seeds=1, num_envs=2, updates_per_iter=1, batch_size=8, buffer_size=64, start_steps=4,
              eval_every=8, steps=24, eval_episodes=2, episode_length=10, hidden=(16,), critic_hidden=(16,),
              analysis_every=0, checkpoint_every=0)
    end = run(resolve("hopper-sacnf-fast", **kw, eval_mode="end"), progress=False)
    over = run(resolve("hopper-sacnf-fast", **kw, eval_mode="overlap"), progress=False)
    assert over.program.eval_cohorts == 3  # 10-step episodes, 4 iterations per segment
    got = {r["eval_env_steps"]: r["eval_return"] for r in over.rows if r["eval_return"] != ""}
    want = {r["env_steps"]: r["eval_return"] for r in end.rows}
    assert sorted(got) == sorted(want) == [8, 16, 24]
    np.testing.assert_allclose([got[k] for k in sorted(got)], [want[k] for k in sorted(want)], rtol=1e-4, atol=1e-4)
