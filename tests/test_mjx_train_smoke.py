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
