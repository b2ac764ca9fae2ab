"""The toy tasks: protocol (jit, vmap, shapes, dtypes), reward structure, scripted policies, figures."""
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.toy import FourGoals, Pitfall

TASKS = {"four_goals": FourGoals, "pitfall": Pitfall}


@functools.lru_cache(maxsize=None)
def _jitted_rollout(env):
    @jax.jit
    def run(key, actions):
        def body(state, a):
            nstate = env.step(state, a)
            return nstate, (nstate.info["pos"], nstate.reward, nstate.done)

        return jax.lax.scan(body, env.reset(key), actions)[1]

    return run


def rollout(env, actions, key=None, stop_at_done=True):
    """Jitted rollout of a fixed action sequence [T, 2]; returns positions [T, 2], rewards, dones."""
    key = jax.random.PRNGKey(0) if key is None else key
    run = _jitted_rollout(env)
    pos, rew, done = (np.asarray(x) for x in run(key, jnp.asarray(actions, jnp.float32)))
    if stop_at_done and done.any():
        end = int(np.argmax(done > 0)) + 1
        pos, rew, done = pos[:end], rew[:end], done[:end]
    return pos, rew, done


@pytest.mark.parametrize("name", list(TASKS))
def test_protocol_jit_vmap_shapes(name):
    env = envs.make(name)
    assert isinstance(env.unwrapped, TASKS[name])
    assert env.action_size == 2 and env.observation_size == 2
    n = 7
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    state = jax.jit(jax.vmap(env.reset))(keys)
    assert state.obs.shape == (n, env.observation_size) and state.obs.dtype == jnp.float32
    assert state.reward.shape == (n,) and state.reward.dtype == jnp.float32
    assert state.done.shape == (n,) and state.done.dtype == jnp.float32
    step = jax.jit(jax.vmap(env.step))
    actions = jax.random.uniform(jax.random.PRNGKey(2), (n, 2), minval=-1.0, maxval=1.0)
    for _ in range(3):
        state = step(state, actions)
    for leaf in (state.obs, state.reward, state.done, state.info["pos"]):
        assert leaf.dtype == jnp.float32
        assert np.all(np.isfinite(np.asarray(leaf)))
    assert state.obs.shape == (n, env.observation_size)
    assert state.reward.shape == (n,) and state.done.shape == (n,)
    assert state.pipeline_state.shape == (n, 2)
    # Single (unbatched) reset/step under jit too.
    s = jax.jit(env.reset)(jax.random.PRNGKey(3))
    s = jax.jit(env.step)(s, jnp.array([0.3, -0.7]))
    assert s.obs.shape == (env.observation_size,) and s.reward.shape == () and s.done.shape == ()


@pytest.mark.parametrize("name", list(TASKS))
def test_out_of_range_and_nan_actions_stay_in_bounds(name):
    env = TASKS[name]()
    s = env.reset(jax.random.PRNGKey(0))
    for a in ([100.0, -100.0], [jnp.nan, jnp.inf]):
        for _ in range(40):
            s = env.step(s, jnp.array(a, jnp.float32))
        pos = np.asarray(s.info["pos"])
        assert np.all(np.isfinite(pos)) and np.isfinite(float(s.reward))
        if name == "four_goals":
            assert np.all(np.abs(pos) <= env.bound + 1e-6)
        else:
            (x0, x1), (y0, y1) = env.bounds
            assert x0 <= pos[0] <= x1 and y0 <= pos[1] <= y1


def test_options_observation_variants():
    fg = FourGoals(include_time=True)
    assert fg.observation_size == 3
    s = fg.step(fg.reset(jax.random.PRNGKey(0)), jnp.zeros(2))
    np.testing.assert_allclose(np.asarray(s.obs), [0.0, 0.0, 1.0 / 20.0], atol=1e-7)
    pf = Pitfall(normalize_obs=True)
    s = pf.reset(jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(s.obs), [0.9, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.info["pos"]), [4.5, 0.0])
    noisy = FourGoals(start_noise=0.05)
    a = noisy.reset(jax.random.PRNGKey(0)).obs
    b = noisy.reset(jax.random.PRNGKey(1)).obs
    assert not np.allclose(a, b)


# ----------------------------------------------------------------------------- four goals
def test_four_goals_geometry_and_helpers():
    env = FourGoals()
    goals = np.asarray(env.goals)
    assert goals.shape == (4, 2)
    np.testing.assert_allclose(np.linalg.norm(goals, axis=1), env.goal_distance)
    np.testing.assert_allclose(goals.sum(0), 0.0, atol=1e-7)
    np.testing.assert_allclose(np.asarray(env.reset(jax.random.PRNGKey(0)).obs), [0.0, 0.0])
    np.testing.assert_array_equal(np.asarray(env.closest_goal(goals * 0.9)), [0, 1, 2, 3])
    assert bool(jnp.all(env.reached_goal(goals)))
    assert not bool(env.reached_goal(jnp.zeros(2)))
    assert bool(env.reached_goal(jnp.zeros(2), radius=1.01))
    # reachable well under the 20-step episode
    assert env.goal_distance / env.max_step <= 10
    assert env.episode_length == 20 and envs.make("four_goals").episode_length == 20


def test_four_goals_reward_rotation_symmetric():
    xy = jax.random.uniform(jax.random.PRNGKey(0), (500, 2), minval=-1.5, maxval=1.5)
    rot = jnp.array([[0.0, -1.0], [1.0, 0.0]])
    for env in (FourGoals(), FourGoals(reward="gaussian")):
        base = np.asarray(env.reward_map(xy))
        p = xy
        for _ in range(3):
            p = p @ rot.T
            np.testing.assert_allclose(np.asarray(env.reward_map(p)), base, atol=1e-6)
        # mirror symmetry too
        np.testing.assert_allclose(np.asarray(env.reward_map(xy * jnp.array([-1.0, 1.0]))), base, atol=1e-6)


def test_four_goals_walk_to_goal_beats_standing_still():
    env = FourGoals()
    _, r_still, _ = rollout(env, np.zeros((20, 2)))
    np.testing.assert_allclose(r_still, -env.goal_distance, atol=1e-6)
    for g in range(4):
        direction = np.asarray(env.goals[g]) / env.goal_distance
        n_steps = int(round(env.goal_distance / env.max_step))
        actions = np.zeros((20, 2))
        actions[:n_steps] = direction
        pos, r_walk, done = rollout(env, actions)
        assert len(r_walk) == 20 and not done.any()  # no termination by default
        assert r_walk.sum() > r_still.sum() + 5.0
        assert bool(env.reached_goal(pos[-1])) and int(env.closest_goal(pos[-1])) == g
        assert abs(r_walk[-1]) < 1e-5


def test_four_goals_optional_termination():
    env = FourGoals(terminate_at_goal=True)
    _, _, done = rollout(env, np.tile([1.0, 0.0], (20, 1)))
    assert done[-1] == 1.0 and len(done) == 5


# ----------------------------------------------------------------------------- pitfall
def test_pitfall_start_and_strip():
    env = Pitfall()
    s = env.reset(jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(s.obs), [4.5, 0.0])
    assert float(s.done) == 0.0
    r_start = float(env.reward_map(jnp.array([4.5, 0.0])))
    assert 0.0 < r_start < 0.5 * env.goal_reward  # small positive, below the goal's reward
    # standing still collects only the strip reward, never terminates
    _, r, done = rollout(env, np.zeros((env.episode_length, 2)))
    np.testing.assert_allclose(r, env.strip_reward, atol=1e-6)
    assert not done.any()
    assert env.episode_length == 50 and envs.make("pitfall").episode_length == 50


def test_pitfall_reward_map_regions():
    env = Pitfall()
    pts = jnp.array([[0.0, 0.0], [-4.5, 0.0], [-4.5, 4.5], [4.5, -4.5], [0.0, 4.5], [0.0, -4.5], [-3.0, 0.0], [3.0, 0.0]])
    r = np.asarray(env.reward_map(pts))
    assert r[0] == env.pit_reward and r[0] <= -5.0
    assert r[1] == r[2] == env.goal_reward and r[1] == r.max()
    assert r[3] == env.strip_reward
    np.testing.assert_array_equal(r[4:], 0.0)  # corridors and the gaps between regions
    np.testing.assert_array_equal(np.asarray(env.in_pit(pts))[:2], [True, False])
    np.testing.assert_array_equal(np.asarray(env.in_goal(pts))[:3], [False, True, True])
    grid = jnp.stack(jnp.meshgrid(jnp.linspace(-5, 5, 11), jnp.linspace(-5, 5, 9)), -1)
    assert env.reward_map(grid).shape == (9, 11)


def test_pitfall_straight_line_falls_in_pit():
    env = Pitfall()
    pos, r, done = rollout(env, np.tile([-1.0, 0.0], (env.episode_length, 1)))
    assert done[-1] == 1.0 and len(done) < 10  # dies early
    assert r[-1] == env.pit_reward and r.sum() < 0
    assert bool(env.in_pit(pos[-1]))
    assert not done[:-1].any()


def test_pitfall_gaussian_explorer_heading_for_goal_mostly_dies():
    env = Pitfall()
    n, T = 256, env.episode_length
    noise = jax.random.normal(jax.random.PRNGKey(0), (n, T, 2))
    actions = jnp.clip(jnp.array([-0.7, 0.0]) + 0.5 * noise, -1.0, 1.0)
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    _, _, done = jax.vmap(lambda k, a: rollout_arrays(env, k, a))(keys, actions)
    died = np.asarray(done).max(axis=1)
    assert died.mean() > 0.9


def rollout_arrays(env, key, actions):
    def body(state, a):
        nstate = env.step(state, a)
        return nstate, (nstate.info["pos"], nstate.reward, nstate.done)

    return jax.lax.scan(body, env.reset(key), actions)[1]


@pytest.mark.parametrize("wall", [1.0, -1.0])
def test_pitfall_safe_path_reaches_goal(wall):
    env = Pitfall()
    T = env.episode_length
    up = 9  # 4.5 / 0.5: to the top (or bottom) wall
    actions = np.zeros((T, 2))
    actions[:up] = [0.0, wall]
    actions[up:] = [-1.0, 0.0]
    pos, r, done = rollout(env, actions)
    assert len(r) == T and not done.any()
    in_goal = np.asarray(env.in_goal(pos))
    first = int(np.argmax(in_goal))
    assert in_goal.any() and first < T - 10
    assert in_goal[first:].all()
    assert not np.asarray(env.in_pit(pos)).any()
    # the safe path beats staying in the strip
    assert r.sum() > env.strip_reward * T


def test_pitfall_with_time_limit_and_no_pit_termination():
    env = Pitfall(terminate_in_pit=False)
    _, r, done = rollout(env, np.tile([-1.0, 0.0], (20, 1)))
    assert not done.any() and (r == env.pit_reward).sum() > 5


# ----------------------------------------------------------------------------- figures
def test_render_writes_pngs(tmp_path):
    from nfsac_jax.plots import four_goals_figure, render_reward_map

    pf = Pitfall()
    actions = np.zeros((pf.episode_length, 2))
    actions[:9] = [0.0, 1.0]
    actions[9:] = [-1.0, 0.0]
    safe, _, _ = rollout(pf, actions)
    straight, _, _ = rollout(pf, np.tile([-1.0, 0.0], (pf.episode_length, 1)))
    p1 = render_reward_map(envs.make("pitfall"), [safe, straight], path=str(tmp_path / "pitfall.png"), title="t")
    fg = FourGoals()
    rng = np.random.default_rng(0)
    trajs = np.stack([
        rollout(fg, np.clip(np.asarray(fg.goals[i % 4]) + rng.normal(0, 0.4, (20, 2)), -1, 1), stop_at_done=False)[0]
        for i in range(12)
    ])
    p2 = render_reward_map(fg, trajs, path=str(tmp_path / "fg_map.png"))
    p3 = four_goals_figure(trajs, str(tmp_path / "fg.png"))
    p4 = four_goals_figure(np.zeros((5, 20, 2)), str(tmp_path / "fg_degenerate.png"))  # singular KDE input
    for p in (p1, p2, p3, p4):
        data = open(p, "rb").read()
        assert len(data) > 5000 and data[:8] == b"\x89PNG\r\n\x1a\n"
