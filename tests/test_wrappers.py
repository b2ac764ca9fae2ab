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


# ---- starts="cached": restarts from a start cached per env, refreshed on demand


def _noisy(length=3, starts="cached"):
    """FourGoals with random starts (N(0, 0.1^2) around the origin), episodes of `length` steps."""
    return AutoReset(TimeLimit(FourGoals(start_noise=0.1), length), starts=starts)


def _run_episode(step, s, length, action=jnp.array([0.5, 0.25])):
    for _ in range(length):
        prev = np.asarray(s.obs)
        s = step(s, action)
    return s, prev


def test_cached_start_restarts_from_the_cache_and_keeps_final_obs():
    env = _noisy()
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0))
    # adopt caches the adopted state itself: no extra reset
    np.testing.assert_array_equal(np.asarray(s.info["next_start"]["obs"]), np.asarray(s.obs))
    assert set(s.info["next_start"]["info"]) == {"pos", "t", "steps"}  # not truncation, not its own keys
    s = jax.jit(env.refresh)(s)
    cached = np.asarray(s.info["next_start"]["obs"])
    s, prev = _run_episode(step, s, 3)
    assert float(s.done) == 1.0 and float(s.info["truncation"]) == 1.0 and float(s.reward) != 0.0
    # the true last observation: one move of 0.2 * action from the previous one
    np.testing.assert_allclose(np.asarray(s.info["final_obs"]), prev + 0.2 * np.array([0.5, 0.25]), atol=1e-6)
    assert not np.allclose(np.asarray(s.info["final_obs"]), cached)
    # the new episode starts at the cached start, physics and info included
    np.testing.assert_array_equal(np.asarray(s.obs), cached)
    np.testing.assert_array_equal(np.asarray(s.pipeline_state), cached)
    np.testing.assert_array_equal(np.asarray(s.info["pos"]), cached)
    assert int(s.info["steps"]) == 0 and int(s.info["t"]) == 0
    s = step(s, jnp.zeros(2))
    assert float(s.done) == 0.0 and float(s.info["truncation"]) == 0.0 and int(s.info["steps"]) == 1


def test_cached_start_repeats_until_refreshed_and_refresh_leaves_the_episode_alone():
    env = _noisy()
    step, refresh = jax.jit(env.step), jax.jit(env.refresh)
    s = refresh(env.reset(jax.random.PRNGKey(1)))
    first, _ = _run_episode(step, s, 3)
    second, _ = _run_episode(step, first, 3)
    assert float(first.done) == float(second.done) == 1.0
    np.testing.assert_array_equal(np.asarray(first.obs), np.asarray(second.obs))  # same start twice
    # refresh: a new start from the key (split, the rest kept), the running episode untouched
    mid = step(second, jnp.array([1.0, 0.0]))
    fresh = refresh(mid)
    assert not np.allclose(np.asarray(fresh.info["next_start"]["obs"]), np.asarray(mid.info["next_start"]["obs"]))
    key, sub = jax.random.split(mid.info["reset_key"])
    np.testing.assert_array_equal(np.asarray(fresh.info["reset_key"]), np.asarray(key))
    np.testing.assert_allclose(np.asarray(fresh.info["next_start"]["obs"]), np.asarray(env.env.reset(sub).obs), atol=1e-6)
    for name in ("obs", "pipeline_state", "reward", "done"):
        np.testing.assert_array_equal(np.asarray(getattr(fresh, name)), np.asarray(getattr(mid, name)))
    for name in ("pos", "t", "steps", "truncation", "final_obs"):
        np.testing.assert_array_equal(np.asarray(fresh.info[name]), np.asarray(mid.info[name]))
    # the episode runs on, and its end restarts at the new start
    end, _ = _run_episode(step, fresh, 2)
    assert float(end.done) == 1.0
    np.testing.assert_array_equal(np.asarray(end.obs), np.asarray(fresh.info["next_start"]["obs"]))


def test_cached_start_vmapped_with_terminations_matches_fresh_dynamics():
    # Pitfall (a fixed start): cached and fresh restarts are the same episodes, terminations included
    n, T = 16, 40
    acts = jax.random.uniform(jax.random.PRNGKey(1), (T, n, 2), minval=-1.0, maxval=1.0)
    acts = acts.at[:, : n // 2].set(jnp.clip(acts[:, : n // 2] + jnp.array([-0.8, 0.0]), -1, 1))
    keys = jax.random.split(jax.random.PRNGKey(0), n)

    def rollout(env):
        def body(s, a):
            ns = jax.vmap(env.step)(s, a)
            return ns, (ns.obs, ns.info["final_obs"], ns.done, ns.info["truncation"], ns.reward, ns.info["steps"])
        return jax.tree_util.tree_map(np.asarray, jax.jit(lambda k: jax.lax.scan(body, jax.vmap(env.reset)(k), acts)[1])(keys))

    fresh = rollout(AutoReset(TimeLimit(Pitfall(), 12)))
    cached = rollout(AutoReset(TimeLimit(Pitfall(), 12), starts="cached"))
    done, trunc = fresh[2] > 0, fresh[3] > 0
    assert (done & ~trunc).any() and trunc.any()
    for a, b in zip(fresh, cached):
        np.testing.assert_array_equal(a, b)


def test_fresh_starts_have_no_cache_and_unknown_starts_are_rejected():
    env = AutoReset(envs.make("pitfall"), starts="fresh")
    s = env.reset(jax.random.PRNGKey(0))
    assert set(s.info) == {"pos", "t", "steps", "truncation", "reset_key", "final_obs"}
    assert set(env.step(s, LEFT).info) == set(s.info)
    assert AutoReset(envs.make("pitfall")).starts == "fresh"
    with pytest.raises(ValueError, match="refresh"):
        env.refresh(s)
    with pytest.raises(ValueError, match="starts: got 'segment'; allowed: fresh, cached"):
        AutoReset(envs.make("pitfall"), starts="segment")


class _LeavesDone:
    """A task whose step never writes `done` (like Brax's halfcheetah): it returns the state it was
    given with a new position, so whatever `done` it was handed comes back."""
    observation_size = action_size = 1
    episode_length = 1000

    @property
    def unwrapped(self):
        return self

    def reset(self, key):
        from envs.base import State
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=jnp.zeros(1), obs=jnp.zeros(1), reward=zero, done=zero, metrics={}, info={})

    def step(self, state, action):
        pos = state.pipeline_state + action
        return state.replace(pipeline_state=pos, obs=pos, reward=jnp.sum(action).astype(jnp.float32))


@pytest.mark.parametrize("starts", ["fresh", "cached"])
def test_a_task_that_leaves_done_alone_ends_only_at_the_time_limit(starts):
    env = AutoReset(TimeLimit(_LeavesDone(), 3), starts=starts)
    step = jax.jit(env.step)
    s = env.reset(jax.random.PRNGKey(0))
    dones, truncs = [], []
    for _ in range(9):
        s = step(s, jnp.ones(1))
        dones.append(float(s.done))
        truncs.append(float(s.info["truncation"]))
    ends = [t + 1 for t, d in enumerate(dones) if d]
    assert ends == [3, 6, 9], ends  # the defect gave [3, 4, 5, 6, 7, 8, 9]
    assert truncs == dones
    np.testing.assert_array_equal(np.asarray(s.info["final_obs"]), [3.0])  # three moves of +1
    np.testing.assert_array_equal(np.asarray(s.obs), [0.0])  # the restart


def test_traced_traces_each_function_once_for_every_program_and_batch():
    """envs.Traced (around every MJX task): reset and step run their Python once per argument shape
    in a process, whatever number of programs, call sites and vmap batch sizes use them, and give
    the results of the unwrapped task."""
    calls = {"reset": 0, "step": 0}

    class Counting(FourGoals):
        def reset(self, key):
            calls["reset"] += 1
            return super().reset(key)

        def step(self, state, action):
            calls["step"] += 1
            return super().step(state, action)

    plain = AutoReset(TimeLimit(FourGoals(), 3))
    traced = AutoReset(TimeLimit(envs.Traced(Counting()), 3))
    assert isinstance(traced.unwrapped, Counting)

    def program(env, n):
        def run(key):
            s = jax.vmap(env.reset)(jax.random.split(key, n))
            s = jax.lax.scan(lambda s, _: (jax.vmap(env.step)(s, jnp.full((n, 2), 0.3)), None), s, None, length=4)[0]
            return s.obs, s.done, s.info["final_obs"]
        return jax.jit(run)

    for n in (2, 5):  # two programs, two batch sizes; the auto-reset inside step calls reset too
        got = program(traced, n)(jax.random.PRNGKey(n))
        want = program(plain, n)(jax.random.PRNGKey(n))
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)
    assert calls == {"reset": 1, "step": 1}


def test_mjx_tasks_are_traced_and_toy_tasks_are_not():
    assert isinstance(envs.make_task("hopper"), envs.Traced)
    assert envs.make("hopper").unwrapped.name == "hopper"
    assert not isinstance(envs.make_task("four_goals"), envs.Traced)


@pytest.mark.parametrize("starts", ["fresh", "cached"])
def test_step_no_restart_is_the_step_until_the_end_and_never_restarts(starts):
    # pitfall: walking left enters the pit (a termination) at step 4
    env = AutoReset(envs.make("pitfall"), starts=starts)
    step, plain = jax.jit(env.step), jax.jit(env.step_no_restart)
    s = a = env.reset(jax.random.PRNGKey(0))
    for t in range(1, 5):
        s, a = step(s, LEFT), plain(a, LEFT)
        assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(s)  # one while-loop carry
        assert float(a.reward) == float(s.reward) and float(a.done) == float(s.done), t
        if t < 4:  # a live step: the same state in every leaf but final_obs (kept as it was)
            for x, y in zip(jax.tree_util.tree_leaves(a.replace(info={})), jax.tree_util.tree_leaves(s.replace(info={}))):
                np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
            np.testing.assert_array_equal(np.asarray(a.info["steps"]), np.asarray(s.info["steps"]))
    assert float(a.done) == 1.0 and float(a.reward) == env.pit_reward
    # the step that ended the episode stays where it ended: no restart (AutoReset's step restarted)
    np.testing.assert_allclose(np.asarray(a.obs), [2.5, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.obs), [4.5, 0.0])
    assert int(a.info["steps"]) == 4 and int(s.info["steps"]) == 0
    # this wrapper's own entries are carried unchanged
    first = env.reset(jax.random.PRNGKey(0))
    for name in ("reset_key", "final_obs") + (("next_start",) if starts == "cached" else ()):
        for x, y in zip(jax.tree_util.tree_leaves(a.info[name]), jax.tree_util.tree_leaves(first.info[name])):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
