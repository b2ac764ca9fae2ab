"""TimeLimit and AutoReset on the toy tasks: truncation vs termination, resets, final_obs, vmap/jit."""
import copy

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.toy import FourGoals, Pitfall
from envs.wrappers import AutoReset, TimeLimit

LEFT = jnp.array([-1.0, 0.0])


def test_time_limit_truncates_exactly_at_episode_length():
    env = envs.make("four_goals")
    assert isinstance(env, TimeLimit) and env.episode_length == 20
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0))
    assert int(s.info["steps"]) == 0 and float(s.info["truncation"]) == 0.0
    for t in range(1, 21):
        s = step(s, jnp.array([0.1, 0.0]))
        assert int(s.info["steps"]) == t
        if t < 20:
            assert float(s.done) == 0.0 and float(s.info["truncation"]) == 0.0, t
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0
    assert s.done.dtype == jnp.float32 and s.info["truncation"].dtype == jnp.float32


def test_time_limit_custom_length_and_validation():
    env = envs.make("pitfall", episode_length=3)
    s = env.reset(jax.random.PRNGKey(0))
    for _ in range(3):
        s = env.step(s, jnp.zeros(2))
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0
    with pytest.raises(ValueError):
        envs.make("pitfall", episode_length=0)


def test_truncation_zero_on_true_termination():
    env = envs.make("pitfall")
    s = env.reset(jax.random.PRNGKey(0))
    for t in range(1, 10):
        s = env.step(s, LEFT)
        if float(s.done):
            break
    assert t == 4 and float(s.reward) == env.pit_reward
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 0.0


def test_termination_on_the_last_step_is_not_truncation():
    env = envs.make("pitfall", episode_length=4)  # the pit is reached on step 4
    s = env.reset(jax.random.PRNGKey(0))
    for _ in range(4):
        s = env.step(s, LEFT)
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 0.0


def test_wrappers_forward_task_attributes():
    env = AutoReset(envs.make("pitfall"))
    assert env.episode_length == 50 and env.observation_size == 2 and env.action_size == 2
    assert isinstance(env.unwrapped, Pitfall)
    assert float(env.reward_map(jnp.array([4.5, 0.0]))) == pytest.approx(env.strip_reward)


def test_auto_reset_on_termination_keeps_final_obs():
    env = AutoReset(envs.make("pitfall"))
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0))
    start = np.asarray(s.obs)
    np.testing.assert_allclose(start, [4.5, 0.0])
    np.testing.assert_allclose(np.asarray(s.info["final_obs"]), start)
    for t in range(1, 5):
        prev = np.asarray(s.obs)
        s = step(s, LEFT)
        if t < 4:
            assert float(s.done) == 0.0
            np.testing.assert_allclose(np.asarray(s.info["final_obs"]), np.asarray(s.obs))
            np.testing.assert_allclose(np.asarray(s.obs), prev + [-0.5, 0.0], atol=1e-6)
    # step 4 enters the pit: reward/done describe it, obs is the fresh episode's first obs
    assert float(s.done) == 1.0 and float(s.reward) == env.pit_reward
    assert float(s.info["truncation"]) == 0.0
    np.testing.assert_allclose(np.asarray(s.info["final_obs"]), [2.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.obs), start)
    np.testing.assert_allclose(np.asarray(s.pipeline_state), start)
    assert int(s.info["steps"]) == 0
    # the new episode runs on from the start
    s = step(s, jnp.array([0.0, 1.0]))
    assert float(s.done) == 0.0 and int(s.info["steps"]) == 1
    np.testing.assert_allclose(np.asarray(s.obs), [4.5, 0.5], atol=1e-6)


def test_auto_reset_on_time_limit_preserves_truncation():
    env = AutoReset(envs.make("four_goals"))
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0))
    for t in range(1, 21):
        s = step(s, jnp.array([0.25, 0.0]))
        if t < 20:
            assert float(s.done) == 0.0 and float(s.info["truncation"]) == 0.0
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0
    np.testing.assert_allclose(np.asarray(s.info["final_obs"]), [1.0, 0.0], atol=1e-5)  # 20 steps of 0.05
    np.testing.assert_allclose(np.asarray(s.obs), [0.0, 0.0])
    assert int(s.info["steps"]) == 0
    s = step(s, jnp.zeros(2))
    assert float(s.info["truncation"]) == 0.0 and float(s.done) == 0.0 and int(s.info["steps"]) == 1


def test_auto_reset_draws_fresh_starts():
    env = AutoReset(TimeLimit(FourGoals(start_noise=0.1), 2))
    s = env.reset(jax.random.PRNGKey(0))
    starts = [np.asarray(s.obs)]
    for _ in range(3):
        for _ in range(2):
            s = env.step(s, jnp.zeros(2))
        assert float(s.done) == 1.0
        starts.append(np.asarray(s.obs))
    starts = np.array(starts)
    assert len({tuple(np.round(x, 6)) for x in starts}) == 4  # no cached first state


def test_auto_reset_vmap_jit_many_envs():
    task = Pitfall()
    env = AutoReset(TimeLimit(task, 30))
    n, T = 128, 90
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    acts = jax.random.uniform(jax.random.PRNGKey(1), (T, n, 2), minval=-1.0, maxval=1.0)
    acts = acts.at[:, : n // 2].set(jnp.clip(acts[:, : n // 2] + jnp.array([-0.8, 0.0]), -1, 1))

    @jax.jit
    def run(keys, acts):
        def body(s, a):
            ns = jax.vmap(env.step)(s, a)
            out = dict(prev_obs=s.obs, obs=ns.obs, final=ns.info["final_obs"], done=ns.done,
                       trunc=ns.info["truncation"], steps=ns.info["steps"], reward=ns.reward)
            return ns, out

        return jax.lax.scan(body, jax.vmap(env.reset)(keys), acts)[1]

    out = jax.tree_util.tree_map(np.asarray, run(keys, acts))
    done, trunc = out["done"] > 0, out["trunc"] > 0
    assert out["obs"].shape == (T, n, 2) and out["done"].dtype == np.float32
    assert done.any() and trunc.any()
    terminated = done & ~trunc
    assert terminated.any()  # some fell in the pit
    # final_obs is the true next state: the dynamics applied to the previous observation
    expected = np.clip(out["prev_obs"] + task.max_step * np.clip(np.asarray(acts), -1, 1), [-5, -5], [5, 5])
    np.testing.assert_allclose(out["final"], expected, atol=1e-5)
    # where done, obs restarted; where not, obs == final_obs
    np.testing.assert_allclose(out["obs"][done], np.broadcast_to([4.5, 0.0], out["obs"][done].shape))
    np.testing.assert_allclose(out["obs"][~done], out["final"][~done])
    # truncation only at the time limit, never together with the pit; terminations carry the pit reward
    assert np.all(out["steps"][~done] >= 1) and np.all(out["steps"] <= 30)
    assert np.all(out["steps"][done] == 0)
    assert np.all(task.in_pit(out["final"][terminated]))
    assert np.all(out["reward"][terminated] == task.pit_reward)
    assert not np.any(np.asarray(task.in_pit(out["final"][trunc])))
    # episode lengths: truncations happen exactly every 30 steps of an episode that survived
    for i in range(n):
        ends = np.flatnonzero(done[:, i])
        starts = np.concatenate([[0], ends[:-1] + 1])
        lengths = ends - starts + 1
        assert np.all(lengths[trunc[ends, i]] == 30)
        assert np.all(lengths[~trunc[ends, i]] <= 30)


def test_wrappers_can_be_copied():
    env = AutoReset(envs.make("pitfall"))
    clone = copy.deepcopy(env)
    assert clone.episode_length == 50
