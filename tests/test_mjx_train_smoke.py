"""A short training run on one MJX task (CPU): the whole trainer path with a Brax/MJX environment.

Compiling the trainer with MJX hopper is the cost here (minutes on a 2-core CPU), so both tests use
the same settings (KW): the overlapped runs of both tests and the resumed run are one program, which
the session's compilation cache compiles once; XLA's fast-compile options are on (tests/conftest.py).
"""
import numpy as np
import pytest

from nfsac_jax.config import resolve
from nfsac_jax.runner import run

KW = dict(seeds=2, num_envs=2, updates_per_iter=2, batch_size=8, buffer_size=64, start_steps=4, eval_every=8,
          eval_episodes=2, episode_length=10, hidden=(16,), critic_hidden=(16,), analysis_every=0,
          checkpoint_every=0)


@pytest.mark.mjx
def test_sacnf_trains_on_mjx_hopper(tmp_path):
    cfg = resolve("hopper-sacnf-fast", **KW, steps=16, out=str(tmp_path / "hopper"))
    assert cfg.eval_mode == "overlap"  # the fast presets' mode: evaluations in flight hold MJX states too
    result = run(cfg, progress=False)
    segments = [r for r in result.rows if r["q_loss"] != ""]
    drained = [r for r in result.rows if r["q_loss"] == ""]
    assert [r["env_steps"] for r in segments] == [8, 8, 16, 16]
    assert all(np.isfinite(r["q_loss"]) for r in segments) and segments[-1]["updates"] > 0
    # 10-step episodes over 4-iteration segments: nothing finishes within 2 segments, both
    # evaluations (policies at steps 8 and 16) are finished at the end
    assert [(r["seed"], r["eval_env_steps"]) for r in drained] == [(0, 8), (1, 8), (0, 16), (1, 16)]
    assert all(np.isfinite(r["eval_return"]) for r in drained)
    assert result.summary["policy_params"] > 0
    # the checkpoint holds the MJX physics states (some of their arrays are empty), those of the
    # evaluations in flight included, and restores
    import dataclasses

    more = run(dataclasses.replace(cfg, steps=24), resume=True, progress=False)
    assert [r["env_steps"] for r in more.rows if r["q_loss"] != ""][-2:] == [24, 24]
    assert more.rows[:4] == segments
    evals = lambda rows: {(r["seed"], r["eval_env_steps"]): r["eval_return"] for r in rows if r["eval_return"] != ""}
    first, second = evals(result.rows), evals(more.rows)
    assert sorted(second) == [(s, t) for s in (0, 1) for t in (8, 16, 24)]
    for k in first:
        np.testing.assert_allclose(second[k], first[k], rtol=1e-5, atol=1e-5)


@pytest.mark.mjx
def test_overlapped_evaluation_on_mjx_hopper():
    """eval_mode overlap (the fast presets' mode) with MJX states: the evaluation episodes and the
    training envs step as one batch, and the reported returns are those of eval_mode end."""
    end = run(resolve("hopper-sacnf-fast", **KW, steps=24, eval_mode="end"), progress=False)
    over = run(resolve("hopper-sacnf-fast", **KW, steps=24, eval_mode="overlap"), progress=False)
    assert over.program.eval_cohorts == 3  # 10-step episodes, 4 iterations per segment
    got = {(r["seed"], r["eval_env_steps"]): r["eval_return"] for r in over.rows if r["eval_return"] != ""}
    want = {(r["seed"], r["env_steps"]): r["eval_return"] for r in end.rows}
    assert sorted(got) == sorted(want) == [(s, t) for s in (0, 1) for t in (8, 16, 24)]
    np.testing.assert_allclose([got[k] for k in sorted(got)], [want[k] for k in sorted(want)], rtol=1e-4, atol=1e-4)
