"""The toy tasks through the training path's wrappers, AutoReset(TimeLimit(task)) (the MJX tasks'
same test shares each task's one compiled probe in tests/test_mujoco_envs.py).

The sticking-`done` defect (Brax's halfcheetah never writes `done` in its step, so a `done = 1` that
AutoReset reported for an episode end stayed 1 and ended every later step) went unseen because every
wrapper test used toy tasks that write `done` themselves. Here each toy task runs, in one jitted
program, B = 2 envs for T = 9 steps with a time limit of 3:
  env 0 starts normally: done exactly at steps 3, 6, 9, all truncations;
  env 1 starts in a terminal configuration where the task has a termination: done at step 1 (not a
  truncation), then a normal start, so truncations at steps 4 and 7.
Every restart is checked against a start state (steps counter 0, an observation other than the
stored `final_obs`), and the stored `final_obs` of the first episode against the same start stepped
by the time-limited task alone.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from _helpers import DEFAULT_COMPILE

# the session's fast options (tests/conftest.py) but XLA's default fusion emitters: with the classic
# ones XLA computes `obs` and `final_obs` of a step that did not end (the same value) in two fusions
# that round one ulp apart, and the exact check below fails (seen on four_goals); the toy program
# compiles in about a second either way
_COMPILE = {"xla_cpu_use_fusion_emitters": DEFAULT_COMPILE["xla_cpu_use_fusion_emitters"]}

B, T, LENGTH = 2, 9, 3


def _pit(env, state):
    pos = jnp.asarray(env.unwrapped.pit_center, jnp.float32)
    return state.replace(pipeline_state=pos, info=dict(state.info, pos=pos))


# task -> edit of one env's start state that makes its first step a termination (None: the task has
# no termination)
TERMINAL = {
    "four_goals": None,  # ends only by time limit (terminate_at_goal=False)
    "pitfall": _pit,
}


def test_every_toy_task_is_covered():
    assert set(TERMINAL) == set(envs.TOY_TASKS)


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
        _, ref = jax.lax.scan(plain_body, s0, actions[:LENGTH])
        return traj, ref

    return env, jax.jit(run, compiler_options=_COMPILE)


@pytest.mark.parametrize("name", sorted(TERMINAL))
def test_auto_reset_past_time_limit_and_termination(name):
    starts = "cached" if name == "pitfall" else "fresh"  # both restart modes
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
    first = {0: 3, 1: 1 if has_term else 3}
    for i, n in first.items():
        ref_obs, ref_reward = ref
        np.testing.assert_allclose(final_obs[:n, i], ref_obs[:n, i], rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(reward[:n, i], ref_reward[:n, i], rtol=1e-5, atol=1e-5)
    assert np.isfinite(obs).all() and np.isfinite(final_obs).all() and np.isfinite(reward).all()
