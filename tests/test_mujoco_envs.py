"""MJX tasks through the training path's wrappers, AutoReset(TimeLimit(task)): shapes, finiteness,
sparse rewards, terminations, flag moves, the harder task's start, and (the sticking-`done` defect:
Brax's halfcheetah never writes `done` in its step) episode ends, truncations, stored final
observations and restarts on every MJX task.

CPU cost is compilation, so every task is compiled exactly once, as one jitted "probe": batched reset
(B = 2), optional edits of the reset state (qpos entries, a few info entries, chosen per env by masks),
then a T_RUN = 9 step batched rollout of AutoReset(envs.make(name, episode_length=LENGTH = 4)). The
task tests read its first T = 3 steps (no time limit reached there); the auto-reset test all 9. All
tests of a task call the same probe with arrays of the same shapes (module-level cache), so nothing
recompiles. Reset and rollout in one program compile in about half the time of two separate
programs, and XLA's backend optimisation is off, as for the whole session (tests/conftest.py: it
halves CPU compile time again; the few steps run here do not need fast code). The toy tasks' auto-reset test is tests/test_autoreset_tasks.py.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs

pytestmark = pytest.mark.mjx

B, T = 2, 3          # envs; the steps the task tests read
T_RUN, LENGTH = 9, 4  # steps the probe runs; the time limit (ends at 4, 8; after a termination at 1: 5, 9)
STARTS = {"hopper": "cached"}  # the restart modes: cached starts on hopper, fresh elsewhere
REFERENCE = ("hopper",)  # the stored final observation also checked against the time-limited task alone
SIZES = {  # task: (observation_size, action_size)
    "ant": (27, 8),
    "halfcheetah": (17, 6),
    "hopper": (11, 3),
    "humanoid": (244, 17),
    "walker2d": (17, 6),
    "humanoid_rllab": (122, 17),
    "sparse_halfcheetah": (17, 6),
    "sparse_humanoid": (244, 17),
    "humanoid_flagrun": (248, 17),
    "humanoid_flagrun_harder": (248, 17),
    "ant_no_termination": (27, 8),
}

_FLAG_INFO = {"flag": ((2,), np.float32), "flag_steps": ((), np.int32)}
INFO_EDITS = {  # task: editable info entries, name -> (shape, dtype)
    "humanoid_flagrun": _FLAG_INFO,
    "humanoid_flagrun_harder": dict(_FLAG_INFO, frame=((), np.int32), ground_steps=((), np.int32)),
}


class Harness:
    """One task and its single compiled probe: reset -> edits -> T_RUN steps, auto-reset."""

    def __init__(self, name: str):
        self.name = name
        self.env = envs.AutoReset(envs.make(name, episode_length=LENGTH), starts=STARTS.get(name, "fresh"))
        self.task = self.env.unwrapped
        self.nq = int(self.task.sys.q_size())
        self.info_spec = INFO_EDITS.get(name, {})
        self.keys = jax.random.split(jax.random.PRNGKey(0), B)
        self.probe = jax.jit(self._probe)
        self._base = None

    def _probe(self, keys, qpos_set, qpos_mask, info_set, info_mask, actions):
        s0 = jax.vmap(self.env.reset)(keys)
        ps = s0.pipeline_state
        qpos = jnp.where(qpos_mask, qpos_set, ps.qpos)
        info = dict(s0.info)
        for k in self.info_spec:
            mask = info_mask[k].reshape((B,) + (1,) * (info[k].ndim - 1))
            info[k] = jnp.where(mask, info_set[k], info[k]).astype(info[k].dtype)
        start = s0.replace(pipeline_state=ps.replace(qpos=qpos, q=qpos), info=info)

        def body(s, a):
            s = jax.vmap(self.env.step)(s, a)
            return s, (s.obs, s.reward, s.done, s.metrics, s.info, s.pipeline_state.qpos)

        final, traj = jax.lax.scan(body, start, actions)
        # the final state's avals, read at trace time: returning the state itself (MJX data) costs
        # a third more compile time
        self.final_avals = _avals(final)
        ref = None
        if self.name in REFERENCE:  # TimeLimit(task) alone from the same start, to the first time limit
            plain = self.env.env

            def plain_body(s, a):
                s = jax.vmap(plain.step)(s, a)
                return s, (s.obs, s.reward)

            ref = jax.lax.scan(plain_body, start, actions[:LENGTH])[1]
        return start, traj, ref

    def __call__(self, qpos=None, info=None, actions=None):
        """(edited start, first T steps of (obs, reward, done, metrics, info,
        qpos)). qpos: [B, nq] with NaN = keep; info: name -> per-env values, None = keep; actions
        [T_RUN, B, A] (default zeros)."""
        start, traj, _ = self.run(qpos, info, actions)
        return start, jax.tree_util.tree_map(lambda x: x[:T], traj)

    def run(self, qpos=None, info=None, actions=None):
        """As __call__, all T_RUN steps, and the reference (obs, reward) [LENGTH, B, ...] or None."""
        qset = np.zeros((B, self.nq), np.float32)
        qmask = np.zeros((B, self.nq), bool)
        if qpos is not None:
            qpos = np.asarray(qpos, np.float32)
            qmask = ~np.isnan(qpos)
            qset = np.nan_to_num(qpos)
        iset, imask = {}, {}
        for k, (shape, dtype) in self.info_spec.items():
            iset[k] = np.zeros((B,) + shape, dtype)
            imask[k] = np.zeros(B, bool)
            for i, v in enumerate((info or {}).get(k, [None] * B)):
                if v is not None:
                    iset[k][i] = v
                    imask[k][i] = True
        unknown = set(info or {}) - set(self.info_spec)
        assert not unknown, unknown
        if actions is None:
            actions = np.zeros((T_RUN, B, self.env.action_size), np.float32)
        return self.probe(self.keys, qset, qmask, iset, imask, jnp.asarray(actions, jnp.float32))

    @property
    def base(self):
        """(reset state, trajectory) of the unedited zero-action probe."""
        if self._base is None:
            self._base = self()
        return self._base

    def qpos_edit(self, **columns):
        """[B, nq] NaN array with column i set to the given per-env values (None/NaN = keep)."""
        q = np.full((B, self.nq), np.nan, np.float32)
        for col, values in columns.items():
            q[:, int(col.lstrip("q"))] = [np.nan if v is None else v for v in values]
        return q


@pytest.fixture(scope="module")
def harness():
    cache = {}

    def get(name: str) -> Harness:
        if name not in cache:
            cache[name] = Harness(name)
        return cache[name]

    return get


def _set_qpos(state, fn):
    """state with pipeline_state.qpos replaced by fn(qpos) (batched [B, nq]), for eager checks."""
    ps = state.pipeline_state
    qpos = jnp.asarray(fn(np.array(ps.qpos)), ps.qpos.dtype)
    return state.replace(pipeline_state=ps.replace(qpos=qpos, q=qpos))


def _avals(tree):
    return jax.tree_util.tree_structure(tree), [jax.typeof(x) for x in jax.tree_util.tree_leaves(tree)]


# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(SIZES))
def test_task_resets_and_steps(harness, name):
    h = harness(name)
    obs_size, act_size = SIZES[name]
    assert (h.env.observation_size, h.env.action_size, h.env.episode_length) == (obs_size, act_size, LENGTH)
    assert envs.make(name).episode_length == 1000  # the default time limit

    actions = jax.random.uniform(jax.random.PRNGKey(1), (T_RUN, B, act_size), minval=-1.0, maxval=1.0)
    s0, (obs, rew, done, _, info, _) = h(actions=actions)
    assert s0.obs.shape == (B, obs_size) and np.isfinite(np.asarray(s0.obs)).all()
    assert obs.shape == (T, B, obs_size) and rew.shape == (T, B) and done.shape == (T, B)
    assert np.isfinite(np.asarray(obs)).all() and np.isfinite(np.asarray(rew)).all()
    assert set(np.unique(np.asarray(done))) <= {0.0, 1.0}
    assert np.asarray(info["steps"])[-1].tolist() == [T] * B
    # reset and step states have equal structure and avals (strong dtypes): a jitted function fed
    # its own output state does not retrace
    assert _avals(s0) == h.final_avals
    # a second call with other values reuses the compiled probe
    h(actions=-actions)
    assert h.probe._cache_size() == 1


def test_sparse_halfcheetah_reward(harness):
    h = harness("sparse_halfcheetah")
    task = h.task
    assert task.x_threshold == 15.0
    s0 = h.base[0]
    reward = jax.vmap(task.sparse_reward)
    for xs, expected in (([14.99, -14.99], [0, 0]), ([15.0, -15.0], [1, 1]), ([0.0, 40.0], [0, 1])):
        st = _set_qpos(s0, lambda q: np.concatenate([np.array(xs)[:, None], q[:, 1:]], axis=1))
        np.testing.assert_array_equal(np.asarray(reward(st.pipeline_state)), expected)

    # through a step with zero action: x read from the physics state, no termination, no control cost
    _, (_, rew, done, *_rest) = h(qpos=h.qpos_edit(q0=[20.0, None]))
    np.testing.assert_array_equal(np.asarray(rew[0]), [1.0, 0.0])
    assert np.asarray(done).max() == 0.0
    assert np.asarray(h.base[1][1]).max() == 0.0  # starting near x = 0: no reward


def test_sparse_humanoid_reward_and_termination(harness):
    h = harness("sparse_humanoid")
    task = h.task
    assert task.com_threshold == 0.6
    s0 = h.base[0]
    ps = s0.pipeline_state
    com_x = np.asarray(jax.vmap(task.com)(ps))[:, 0]
    for target, expected in ((0.6 + 1e-3, 1), (0.6 - 1e-3, 0), (-0.6 - 1e-3, 1), (-0.6 + 1e-3, 0)):
        xipos = np.array(ps.xipos)
        xipos[:, :, 0] += (target - com_x)[:, None]
        got = jax.vmap(task.sparse_reward)(ps.replace(xipos=jnp.asarray(xipos)))
        np.testing.assert_array_equal(np.asarray(got), [expected] * B)

    # through a step: env 0 moved to x = 1 m -> COM beyond 0.6
    _, (_, rew, done, *_rest) = h(qpos=h.qpos_edit(q0=[1.0, None]))
    np.testing.assert_array_equal(np.asarray(rew[0]), [1.0, 0.0])
    assert np.asarray(done[0]).tolist() == [0.0, 0.0]

    # torso height outside [1, 2] ends the episode
    term = jax.vmap(task.terminated)
    for zs, expected in (([0.99, 1.01], [1, 0]), ([1.99, 2.01], [0, 1])):
        st = _set_qpos(s0, lambda q: np.concatenate([q[:, :2], np.array(zs)[:, None], q[:, 3:]], axis=1))
        np.testing.assert_array_equal(np.asarray(term(st.pipeline_state)), expected)
    _, (_, _, done, *_rest) = h(qpos=h.qpos_edit(q2=[2.5, None]))
    assert np.asarray(done[0]).tolist() == [1.0, 0.0]


def test_humanoid_rllab_observation_reward_termination(harness):
    h = harness("humanoid_rllab")
    task = h.task
    s0 = h.base[0]
    ps = s0.pipeline_state
    obs = np.asarray(s0.obs)
    nq, nv = ps.qpos.shape[1], ps.qvel.shape[1]
    np.testing.assert_allclose(obs[:, :nq], np.asarray(ps.qpos), rtol=1e-6)
    np.testing.assert_allclose(obs[:, nq:nq + nv], np.asarray(ps.qvel), rtol=1e-6)
    np.testing.assert_allclose(obs[:, -3:], np.asarray(ps.subtree_com[:, 1]), rtol=1e-6)
    assert np.abs(obs[:, nq + nv:-3]).max() <= 1.0

    term = jax.vmap(task.terminated)
    for zs, expected in (([0.79, 0.81], [1, 0]), ([1.99, 2.01], [0, 1])):
        st = _set_qpos(s0, lambda q: np.concatenate([q[:, :2], np.array(zs)[:, None], q[:, 3:]], axis=1))
        np.testing.assert_array_equal(np.asarray(term(st.pipeline_state)), expected)

    # env 0 lifted to z = 2.5 -> done
    _, (_, _, done, *_rest) = h(qpos=h.qpos_edit(q2=[2.5, None]))
    assert np.asarray(done[0]).tolist() == [1.0, 0.0]
    # env 0 lifted to z = 1.9 (healthy: no restart, so the metrics are the step's): it falls freely;
    # env 1 lowered to 1.26 -> feet in the floor, contact forces show
    _, (obs, rew, done, metrics, _, _) = h(qpos=h.qpos_edit(q2=[1.9, 1.26]))
    assert np.asarray(done).max() == 0.0
    cfrc = np.asarray(obs[0, 1, nq + nv:-3])
    assert np.abs(cfrc).max() > 0.0 and np.abs(cfrc).max() <= 1.0
    recomposed = (metrics["lin_vel_reward"] + metrics["alive_bonus"] - metrics["ctrl_cost"]
                  - metrics["impact_cost"] - metrics["vel_deviation_cost"])
    np.testing.assert_allclose(np.asarray(rew), np.asarray(recomposed), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(metrics["alive_bonus"]), 0.2)
    # env 0 falls freely: its COM x-velocity is constant, so the exact velocity matches the COM's motion
    dt = float(task.dt)
    com_x = np.asarray(obs[:, 0, -3])
    np.testing.assert_allclose(np.asarray(metrics["lin_vel_reward"][1:, 0]), np.diff(com_x) / dt, atol=2e-3)


def test_ant_no_termination_withholds_the_healthy_reward_instead_of_ending(harness):
    """Where ant's episode ends (torso above the healthy z-range), ant_no_termination's goes on
    and that step earns no healthy reward; inside the range its steps are ant's steps."""
    with pytest.raises(ValueError, match="terminate_when_unhealthy"):
        envs.make("ant_no_termination", terminate_when_unhealthy=True)
    h = harness("ant_no_termination")
    lift = h.qpos_edit(q2=[None, 2.5])  # env 1's torso at 2.5 m, above the range's 1.0
    _, (_, rew, done, metrics, _, qpos) = h(qpos=lift)
    assert np.asarray(done).max() == 0.0
    assert np.asarray(metrics["reward_survive"][0]).tolist() == [1.0, 0.0]
    assert (np.asarray(qpos[:, 1, 2]) > 1.0).all()  # still up there, falling, for all T steps
    # the same start through ant: env 1 ends at its first step; env 0's steps are the same
    ant = harness("ant")
    _, (_, ant_rew, ant_done, _, _, ant_qpos) = ant(qpos=lift)
    assert np.asarray(ant_done)[0].tolist() == [0.0, 1.0]
    np.testing.assert_allclose(np.asarray(rew)[:, 0], np.asarray(ant_rew)[:, 0], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(qpos)[:, 0], np.asarray(ant_qpos)[:, 0], rtol=1e-5, atol=1e-5)


def test_flagrun_moves_flag_when_reached(harness):
    h = harness("humanoid_flagrun")
    task = h.task
    s0, (_, _, _, _, base_info, _) = h.base
    flag0 = np.asarray(s0.info["flag"])
    torso = np.asarray(s0.pipeline_state.qpos[:, :2])
    assert (np.abs(flag0) <= np.asarray(task.flag_range)).all()
    # observation ends with the flag's relative position (heading frame, then world frame)
    rel = flag0 - torso
    np.testing.assert_allclose(np.asarray(s0.obs[:, -2:]), rel, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(s0.obs[:, -4:-2]), axis=1), np.linalg.norm(rel, axis=1),
                               rtol=1e-5)
    # far flags do not move in an ordinary rollout
    if (np.linalg.norm(rel, axis=1) > 2.0).all():
        np.testing.assert_array_equal(np.asarray(base_info["flag"][-1]), flag0)

    # env 0: flag under the torso (reached on the first step); env 1: flag about to time out
    edits = {"flag": [torso[0], None], "flag_steps": [None, task.flag_timeout - 1]}
    _, (obs, rew, done, metrics, info, _) = h(info=edits)
    assert np.asarray(metrics["flags_reached"][0])[0] == 1.0
    moved = np.asarray(info["flag"][0])
    assert np.linalg.norm(moved[0] - torso[0]) > 1e-3 and np.linalg.norm(moved[1] - flag0[1]) > 1e-3
    assert np.asarray(info["flag_steps"][0]).tolist() == [0, 0]
    # the observation already shows the new flag
    np.testing.assert_allclose(np.linalg.norm(np.asarray(obs[0, :, -2:]), axis=1),
                               np.asarray(metrics["flag_distance"][0]), rtol=1e-5)
    assert np.isfinite(np.asarray(rew)).all()


def test_flagrun_harder_lies_down_is_pushed_and_times_out_on_ground(harness):
    h = harness("humanoid_flagrun_harder")
    task = h.task
    s0, (obs, rew, done, _, info, qpos_t) = h.base
    qpos = np.asarray(s0.pipeline_state.qpos)
    assert (qpos[:, 2] < 0.45).all()
    # the torso's long (z) axis is horizontal: lying down
    for q in qpos:
        w, x, y, z = q[3:7]
        up_z = 1.0 - 2.0 * (x * x + y * y)  # z component of the body z axis
        assert abs(up_z) < 0.1

    # lying on the ground does not end the episode at the start, and the body rests on the floor
    assert np.asarray(done).max() == 0.0
    assert (np.asarray(qpos_t[-1][:, 2]) < 0.6).all()
    assert (np.asarray(qpos_t[-1][:, 2]) > 0.0).all()
    assert np.asarray(info["ground_steps"][-1]).tolist() == [T, T]
    assert np.abs(np.asarray(info["push"])).max() == 0.0  # no pushes before frame 100

    # env 0: a push frame while the ground counter is 0 -> kicked; env 1: 169 steps on the ground -> ends
    _, (_, rew, done, _, info, _) = h(info={"frame": [120, 121], "ground_steps": [0, 169]})
    push = np.asarray(info["push"][0])
    speed = np.linalg.norm(push[0, :2])
    assert task.push_speed[0] - 0.05 <= speed <= task.push_speed[1] + 0.05
    assert np.abs(push[1]).max() == 0.0
    assert np.asarray(done[0]).tolist() == [0.0, 1.0]
    assert np.isfinite(np.asarray(rew)).all()


# ------------------------------------------------------------------------- auto-reset on every MJX task

# task -> qpos[2] of env 1's start that makes its first step a termination (None: the task has no
# termination). hopper/walker2d: the torso angle outside its healthy range; the others: the free
# joint's height above the healthy range.
TERMINAL_Z = {"ant": 2.5, "halfcheetah": None, "hopper": 1.0, "humanoid": 2.5, "walker2d": 1.5,
              "humanoid_rllab": 2.5, "sparse_halfcheetah": None, "sparse_humanoid": 2.5,
              "humanoid_flagrun": 2.5, "humanoid_flagrun_harder": 2.5,
              "ant_no_termination": None}  # its test below: the same start ends ant's episode


def test_every_mjx_task_is_covered():
    assert set(SIZES) == set(TERMINAL_Z) == set(envs.names()) - set(envs.TOY_TASKS)


@pytest.mark.parametrize("name", list(SIZES))
def test_auto_reset_past_time_limit_and_termination(harness, name):
    """env 0 starts normally: done exactly at steps 4 and 8, both truncations; env 1 starts in a
    terminal configuration where the task has a termination: done at step 1 (not a truncation),
    then truncations at 5 and 9. Every restart is a start state (steps counter 0, an observation
    other than the stored final one)."""
    h = harness(name)
    z = TERMINAL_Z[name]
    # random actions, so an episode's last observation differs from the start it restarts from
    actions = jax.random.uniform(jax.random.PRNGKey(4), (T_RUN, B, h.env.action_size), minval=-1.0, maxval=1.0)
    _, traj, ref = jax.device_get(h.run(qpos=None if z is None else h.qpos_edit(q2=[None, z]), actions=actions))
    obs, reward, done, _, info, _ = traj
    trunc, final_obs, steps = info["truncation"], info["final_obs"], info["steps"]
    ends0 = [4, 8]
    ends1 = [1, 5, 9] if z is not None else ends0
    for i, ends in enumerate((ends0, ends1)):
        got = [t + 1 for t in range(T_RUN) if done[t, i] == 1.0]
        assert got == ends, (name, i, got)
        assert set(np.unique(done[:, i])) <= {0.0, 1.0}
        # a time-limit end is a truncation; a termination is not
        want_trunc = [1.0 if (t + 1) in ends and not (z is not None and i == 1 and t == 0) else 0.0
                      for t in range(T_RUN)]
        np.testing.assert_array_equal(trunc[:, i], want_trunc, err_msg=f"{name} env {i}")
        for t in range(T_RUN):
            if done[t, i]:  # the restart: a start state, not the observation the step reached
                assert steps[t, i] == 0, (name, i, t)
                assert not np.allclose(obs[t, i], final_obs[t, i]), (name, i, t)
            else:
                assert steps[t, i] == (t + 1) - max([e for e in ends if e <= t] + [0]), (name, i, t)
                np.testing.assert_array_equal(obs[t, i], final_obs[t, i])
    if ref is not None:  # the first episode's final_obs is what the time-limited task alone reaches
        ref_obs, ref_reward = ref
        for i, n in {0: LENGTH, 1: 1 if z is not None else LENGTH}.items():
            np.testing.assert_allclose(final_obs[:n, i], ref_obs[:n, i], rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(reward[:n, i], ref_reward[:n, i], rtol=1e-5, atol=1e-5)
    assert np.isfinite(obs).all() and np.isfinite(final_obs).all() and np.isfinite(reward).all()
