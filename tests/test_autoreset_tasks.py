"""Every task of `envs.names()` through the training path's wrappers, AutoReset(TimeLimit(task)).

The sticking-`done` defect (Brax's halfcheetah never writes `done` in its step, so a `done = 1` that
AutoReset reported for an episode end stayed 1 and ended every later step) went unseen because every
wrapper test used toy tasks that write `done` themselves. Here each real task runs, in one jitted
program per task, B = 2 envs for T = 9 steps with a time limit of 3:
  env 0 starts normally: done exactly at steps 3, 6, 9, all truncations;
  env 1 starts in a terminal configuration where the task has a termination: done at step 1 (not a
  truncation), then a normal start, so truncations at steps 4 and 7.
Every restart is checked against a start state (steps counter 0, an observation other than the
stored `final_obs`). On the toy tasks and on hopper (termination and restart, cached starts) the
stored `final_obs` of the first episode is also checked against the same start stepped by the
time-limited task alone; that second scan is left out on the other MJX tasks, whose CPU cost is
compilation (one MJX step body per scan).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs

B, T, LENGTH = 2, 9, 3
_FAST_COMPILE = {"xla_backend_optimization_level": 0, "xla_llvm_disable_expensive_passes": True}


def _set_qpos(index, value):
    def edit(env, state):
        ps = state.pipeline_state
        qpos = ps.qpos.at[index].set(value)
        return state.replace(pipeline_state=ps.replace(qpos=qpos, q=qpos))
    return edit


def _pit(env, state):
    pos = jnp.asarray(env.unwrapped.pit_center, jnp.float32)
    return state.replace(pipeline_state=pos, info=dict(state.info, pos=pos))


# task -> edit of one env's start state that makes its first step a termination (None: the task has
# no termination). hopper/walker2d: the torso angle qpos[2] outside its healthy range; the others: the
# free joint's height qpos[2] above the healthy range.
TERMINAL = {
    "four_goals": None,  # ends only by time limit (terminate_at_goal=False)
    "pitfall": _pit,
    "ant": _set_qpos(2, 2.5),
    "halfcheetah": None,
    "hopper": _set_qpos(2, 1.0),
    "humanoid": _set_qpos(2, 2.5),
    "walker2d": _set_qpos(2, 1.5),
    "humanoid_rllab": _set_qpos(2, 2.5),
    "sparse_halfcheetah": None,
    "sparse_humanoid": _set_qpos(2, 2.5),
    "humanoid_flagrun": _set_qpos(2, 2.5),
    "humanoid_flagrun_harder": _set_qpos(2, 2.5),
}


def test_every_task_is_covered():
    assert set(TERMINAL) == set(envs.names())


REFERENCE = ("four_goals", "pitfall", "hopper")


def _program(name, starts):
    env = envs.AutoReset(envs.make(name, episode_length=LENGTH), starts=starts)
    plain = env.env  # TimeLimit(task): the same start stepped without restarts
    edit = TERMINAL[name]

    def run(keys, actions):
        s0 = jax.vmap(env.reset)(keys)
        if edit is not None:  # env 1 only
            one = edit(env, jax.tree_util.tree_map(lambda x: x[1], s0))
            s0 = jax.tree_util.tree_map(lambda x, y: x.at[1].set(y), s0, one)

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return s, (s.obs, s.done, s.info["truncation"], s.info["final_obs"], s.info["steps"], s.reward)

        def plain_body(s, a):
            s = jax.vmap(plain.step)(s, a)
            return s, (s.obs, s.reward)

        _, traj = jax.lax.scan(body, s0, actions)
        if name not in REFERENCE:
            return traj, None
        _, ref = jax.lax.scan(plain_body, s0, actions[:LENGTH])
        return traj, ref

    return env, jax.jit(run, compiler_options=_FAST_COMPILE)


@pytest.mark.parametrize("name", [n if n in envs.TOY_TASKS else pytest.param(n, marks=pytest.mark.mjx)
                                  for n in envs.names()])
def test_auto_reset_past_time_limit_and_termination(name):
    starts = "cached" if name in ("pitfall", "hopper") else "fresh"  # both restart modes on real tasks
    env, run = _program(name, starts)
    keys = jax.random.split(jax.random.PRNGKey(3), B)
    # random actions, so an episode's last observation differs from the start it restarts from
    actions = jax.random.uniform(jax.random.PRNGKey(4), (T, B, env.action_size), minval=-1.0, maxval=1.0)
    (obs, done, trunc, final_obs, steps, reward), ref = jax.device_get(run(keys, actions))

    has_term = TERMINAL[name] is not None
    ends0 = [3, 6, 9]
    ends1 = [1, 4, 7] if has_term else ends0
    for i, ends in enumerate((ends0, ends1)):
        got = [t + 1 for t in range(T) if done[t, i] == 1.0]
        assert got == ends, (name, i, got)
        assert set(np.unique(done[:, i])) <= {0.0, 1.0}
        # a time-limit end is a truncation; a termination is not
        want_trunc = [1.0 if (t + 1) in ends and not (has_term and i == 1 and t == 0) else 0.0 for t in range(T)]
        np.testing.assert_array_equal(trunc[:, i], want_trunc, err_msg=f"{name} env {i}")
        # the restart: a start state (steps 0), not the observation the step reached
        for t in range(T):
            if done[t, i]:
                assert steps[t, i] == 0, (name, i, t)
                assert not np.allclose(obs[t, i], final_obs[t, i]), (name, i, t)
            else:
                assert steps[t, i] == (t + 1) - max([e for e in ends if e <= t] + [0]), (name, i, t)
                np.testing.assert_array_equal(obs[t, i], final_obs[t, i])
    # final_obs of the first episode is what the time-limited task alone reaches from the same start
    first = {0: 3, 1: 1 if has_term else 3} if ref is not None else {}
    for i, n in first.items():
        ref_obs, ref_reward = ref
        np.testing.assert_allclose(final_obs[:n, i], ref_obs[:n, i], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(reward[:n, i], ref_reward[:n, i], rtol=1e-5, atol=1e-5)
    assert np.isfinite(obs).all() and np.isfinite(final_obs).all() and np.isfinite(reward).all()
