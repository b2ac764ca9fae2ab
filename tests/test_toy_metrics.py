"""The per-seed toy measures on hand-made episodes with known answers (no training)."""
import numpy as np
import pytest

from envs.toy import FourGoals, Pitfall
from nfsac_jax import toy_metrics as tm

GOALS = np.asarray(FourGoals().goals)


def ends_at(counts, jitter=0.1, rng=None):
    """Episode ends: counts[g] near goal g (within jitter), plus the rest of 100 at the start."""
    rng = rng or np.random.default_rng(0)
    pts = []
    for g, c in enumerate(counts):
        angle = rng.uniform(0, 2 * np.pi, c)
        r = rng.uniform(0, jitter, c)
        pts.append(GOALS[g] + np.stack([r * np.cos(angle), r * np.sin(angle)], -1))
    rest = 100 - sum(counts)
    pts.append(np.zeros((rest, 2)))
    return np.concatenate(pts)


@pytest.mark.parametrize("counts, reached", [
    ((25, 25, 25, 25), 4),
    ((100, 0, 0, 0), 1),
    ((50, 5, 4, 0), 2),        # 5 of 100 is exactly 5%: counts; 4 does not
    ((0, 0, 0, 0), 0),         # all at the start, 1 from every goal
    ((30, 30, 30, 5), 4),
])
def test_goals_reached_counts_goals_with_5_percent_of_episodes(counts, reached):
    ends = ends_at(counts)
    np.testing.assert_array_equal(tm.goal_counts(ends, GOALS), counts)
    assert tm.goals_reached(ends, GOALS) == reached


def test_goal_radius_is_0_25():
    ends = np.array([[1.24, 0.0]] * 10 + [[0.0, 1.26]] * 10 + [[0.0, 0.0]] * 80)
    np.testing.assert_array_equal(tm.goal_counts(ends, GOALS), [10, 0, 0, 0])
    assert tm.goals_reached(ends, GOALS) == 1
    assert tm.goals_reached(np.zeros((0, 2)), GOALS) == 0


def test_episode_ends_reads_the_last_alive_state():
    obs = np.arange(2 * 4 * 2, dtype=float).reshape(2, 4, 2)
    alive = np.array([[1, 1, 1, 1], [1, 1, 0, 0]], bool)
    np.testing.assert_array_equal(tm.episode_ends(obs, alive), [obs[0, 3], obs[1, 1]])


def _walk(start, moves):
    pos = [np.asarray(start, float)]
    for m in moves:
        pos.append(pos[-1] + m)
    return np.array(pos)


def test_pitfall_outcomes_of_hand_made_episodes():
    env = Pitfall()
    up_then_left = _walk((4.5, 0), [(0, 0.5)] * 9 + [(-0.5, 0)] * 18)            # corridor to the goal
    straight_left = _walk((4.5, 0), [(-0.5, 0)] * 5)                             # into the pit at x = 2.0
    stay = _walk((4.5, 0), [(0, 0)] * 50)                                        # the strip
    corridor = _walk((4.5, 0), [(0, 0.5)] * 9 + [(-0.5, 0)] * 8)                 # stops at x = 0.5, y = 4.5
    goal_then_pit = np.concatenate([up_then_left, _walk((-4.5, 4.5), [(0.5, -0.5)] * 8)[1:]])
    assert tm.pitfall_outcome(up_then_left, env) == "goal"
    assert tm.pitfall_outcome(straight_left, env) == "pit"
    assert tm.pitfall_outcome(stay, env) == "strip"
    assert tm.pitfall_outcome(corridor, env) == "elsewhere"
    assert tm.pitfall_outcome(goal_then_pit, env) == "pit"  # the pit takes precedence: it ended the episode
    shares = tm.pitfall_shares([up_then_left] * 3 + [straight_left] * 5 + [stay] * 2, env)
    assert shares == {"goal": 0.3, "pit": 0.5, "strip": 0.2, "elsewhere": 0.0}
    assert sum(tm.pitfall_shares([corridor, stay], env).values()) == pytest.approx(1.0)


def test_best_k_separates_one_blob_from_four():
    rng = np.random.default_rng(0)
    one = rng.normal(0, 1, (1000, 2))
    centres = np.array([[3, 0], [0, 3], [-3, 0], [0, -3]], float)
    four = centres[rng.integers(0, 4, 1000)] + rng.normal(0, 0.3, (1000, 2))
    k = tm.best_k(np.stack([one, four]))
    assert k[0] == 1 and k[1] == 4


def test_sweep_reports_give_each_setting_the_plain_runs_measures(monkeypatch):
    """A sweep's agent a = setting * seeds + seed is measured with its seed's keys, and the gap
    statistic (whose reference keys depend on how many states one call gets) is called once per
    setting: each setting's report is seed_report of its seeds alone. No training: four distinct
    untrained policies stand for 2 settings x 2 seeds; best_k is replaced by a cheap stand-in that
    depends on the samples, the call's size and its key, as the real one does."""
    import jax

    from nfsac_jax.config import resolve
    from nfsac_jax.trainer import Program

    calls = []

    def fake_best_k(samples, key=0):
        samples = np.asarray(samples)
        calls.append(len(samples))
        return (np.floor(np.abs(samples).mean(axis=(-2, -1)) * 1e3) % 7 + 10 * len(samples) + key).astype(int)

    monkeypatch.setattr(tm, "best_k", fake_best_k)
    cfg = resolve("four_goals-sacnf", seeds=2, sweep={"alpha": [0.2, 0.5]})
    program = Program(cfg)
    keys = jax.random.split(jax.random.PRNGKey(3), 4)
    params = jax.vmap(lambda k: program.policy.init(k, program.obs_size))(keys)
    reps = tm.sweep_reports(program, params, "four_goals", seeds=2, episodes=20)
    assert len(reps) == 2 and calls == [2, 2]
    for i, rep in enumerate(reps):
        alone = tm.seed_report(program, jax.tree_util.tree_map(lambda x: x[2 * i:2 * i + 2], params), "four_goals",
                               episodes=20)
        assert rep["goal_counts"] == alone["goal_counts"]
        assert rep["goals_reached_per_seed"] == alone["goals_reached_per_seed"]
        assert rep["best_k_per_seed"] == alone["best_k_per_seed"]
        np.testing.assert_allclose(rep["probe_positions"], alone["probe_positions"], atol=1e-4)
    # the sampled episodes and actions behind them: setting 1's are those of its seeds alone; by
    # agent index (the keys of seeds 2, 3) they would be others
    ids = np.arange(4) % 2
    pos, _ = tm.sample_episodes(program, params, 20, seed_ids=ids)
    pos1, _ = tm.sample_episodes(program, jax.tree_util.tree_map(lambda x: x[2:], params), 20)
    by_index, _ = tm.sample_episodes(program, params, 20)
    np.testing.assert_allclose(pos[2:], pos1, atol=1e-5)
    assert np.abs(by_index[2:] - pos1).max() > 1e-3
    with pytest.raises(ValueError, match="seeds"):
        tm.sweep_reports(program, params, "four_goals", seeds=3)
