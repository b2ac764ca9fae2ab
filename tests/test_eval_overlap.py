"""eval_mode "overlap": evaluation episodes step inside the training iterations' batched env step.

It must be a pure scheduling change: the same episodes of the same policies as eval_mode "end",
reported when they finish (the last ones at the end of the run), and training itself untouched.
"""
import dataclasses

import numpy as np
import pytest

from nfsac_jax.config import ConfigError, resolve, validate
from nfsac_jax.runner import run

BASE = dict(steps=120, eval_every=10, seeds=2, batch_size=16, buffer_size=200, start_steps=20,
            critic_hidden=(16, 16), hidden=(32,), eval_episodes=3, analysis_every=0, num_envs=1)


def cfg(**kw):
    return resolve("four_goals-sacnf", **{**BASE, **kw})


def evals(rows):
    """{(seed, env step of the evaluated policy): (return, std)} of the rows holding an evaluation."""
    out = {}
    for r in rows:
        if r["eval_return"] != "":
            key = (r["seed"], r.get("eval_env_steps", r["env_steps"]))
            assert key not in out, f"evaluation {key} reported twice"
            out[key] = (r["eval_return"], r["eval_return_std"])
    return out


SEGMENT_ROWS = BASE["steps"] // BASE["eval_every"] * BASE["seeds"]  # then the drained evaluations' rows


@pytest.fixture(scope="module")
def both():
    return run(cfg(), progress=False), run(cfg(eval_mode="overlap"), progress=False)


def test_overlap_reports_the_same_evaluations_as_end(both):
    end, over = both
    e, o = evals(end.rows), evals(over.rows)
    # 12 segments x 2 seeds; four_goals episodes last 20 steps = 2 segments, so 2 cohorts in flight
    assert over.program.eval_cohorts == 2
    assert sorted(e) == sorted(o) and len(e) == 24
    for k in e:
        np.testing.assert_allclose(o[k], e[k], rtol=1e-5, atol=1e-5, err_msg=str(k))
    assert end.summary["max_eval_return_mean"] == pytest.approx(over.summary["max_eval_return_mean"], abs=1e-5)
    assert end.summary["final_eval_return_mean"] == pytest.approx(over.summary["final_eval_return_mean"], abs=1e-5)


def test_overlap_leaves_training_unchanged(both):
    end, over = both
    seg = lambda rows: [(r["seed"], r["env_steps"], r["q_loss"], r["pi_loss"]) for r in rows[:SEGMENT_ROWS]]
    a, b = seg(end.rows), seg(over.rows)
    assert len(a) == len(b) == 24
    assert [x[:2] for x in a if x[2] == ""] == [(0, 10), (1, 10)]  # batch 16: no update in 10 steps
    for x, y in zip(a, b):
        assert x[:2] == y[:2]
        if x[2] == "":
            assert x[2:] == y[2:] == ("", "")
        else:
            np.testing.assert_allclose(x[2:], y[2:], rtol=1e-5, atol=1e-6)


def test_overlap_reports_late_and_drains_at_the_end(both):
    _, over = both
    rows = over.rows
    segment_rows = rows[:SEGMENT_ROWS]
    # the first cohort (policy at step 10) finishes 2 segments later, at step 30
    first = [r for r in segment_rows if r["eval_return"] != ""][0]
    assert (first["env_steps"], first["eval_env_steps"]) == (30, 10)
    assert all(r["eval_return"] == "" for r in segment_rows if r["env_steps"] < 30)
    drained = rows[SEGMENT_ROWS:]
    assert all(r["q_loss"] == "" and r["train_return"] == "" for r in drained)  # no training in them
    assert sorted({r["eval_env_steps"] for r in drained}) == [110, 120]
    assert all(r["env_steps"] == 120 for r in drained)


@pytest.mark.parametrize("train_resets", ["fresh", "segment"])
def test_overlap_resumes_exactly(tmp_path, both, train_resets):
    end, over = both
    out = str(tmp_path / "run")
    run(cfg(eval_mode="overlap", train_resets=train_resets, steps=50, out=out), progress=False)
    resumed = run(cfg(eval_mode="overlap", train_resets=train_resets, steps=120, out=out), resume=True, progress=False)
    if train_resets == "fresh":
        a, b, tol = evals(over.rows), evals(resumed.rows), 1e-6
    else:
        # cached starts (their checkpointed cache included, resumed mid-run): four_goals starts every
        # episode at the origin, so training is that of fresh restarts, and the overlapped
        # evaluations equal the end-of-segment ones
        a, b, tol = evals(end.rows), evals(resumed.rows), 1e-5
        assert resumed.program.train_env.starts == "cached"
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_allclose(b[k], a[k], rtol=tol, atol=tol)


def test_unknown_eval_mode_is_rejected():
    with pytest.raises(ConfigError, match="eval_mode"):
        validate(dataclasses.replace(cfg(), eval_mode="sometimes"))


def test_init_resets_the_training_envs_only_and_starts_no_cohort():
    # the cohorts start empty (nothing is evaluated before the first segment ends): their episodes
    # are copies of training env states, not resets of their own, and are masked until rotated in
    import jax

    from envs.toy import FourGoals
    from envs.wrappers import TimeLimit
    from nfsac_jax.trainer import Program

    c = cfg(eval_mode="overlap", num_envs=2)
    prog = Program(c, env=TimeLimit(FourGoals(start_noise=0.1), 20))  # random starts
    key, policy = jax.random.PRNGKey(5), {"w": np.zeros(2, np.float32)}
    train, evals = jax.jit(prog._init_envs)(key, policy)
    want = jax.jit(jax.vmap(prog.train_env.reset))(jax.random.split(key, 2))
    for x, y in zip(jax.tree_util.tree_leaves(train), jax.tree_util.tree_leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    assert prog.eval_cohorts == 4 and evals.ret.shape == (4, 3) and evals.policy["w"].shape == (4, 2)
    assert not np.asarray(evals.alive).any() and (np.asarray(evals.started) == -1).all()
    obs = np.asarray(evals.env_state.obs).reshape(-1, 2)
    np.testing.assert_array_equal(obs, np.asarray(train.obs)[np.arange(12) % 2])
    assert not np.array_equal(obs[0], obs[1])
