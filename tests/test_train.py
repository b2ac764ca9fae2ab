"""The compiled training program: determinism, seeds, vmap, stored transitions, resume."""
import csv
import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from nfsac_jax.config import resolve
from nfsac_jax.runner import run
from nfsac_jax.trainer import Program, build, make_train, seed_keys

TINY = dict(steps=200, eval_every=100, seeds=2, batch_size=32, buffer_size=500, start_steps=50,
            critic_hidden=(16, 16), eval_episodes=2)


def tiny(**kw):
    return resolve("four_goals-sacnf", **{**TINY, **kw})


def test_pure_train_vmaps_over_seeds_and_repeats():
    cfg = tiny(flows=2)
    train = jax.jit(jax.vmap(make_train(cfg)))
    keys = seed_keys(cfg)
    state1, m1 = train(keys)
    state2, m2 = train(keys)
    assert m1["eval_return"].shape == (cfg.seeds, cfg.num_segments)
    np.testing.assert_array_equal(m1["eval_return"], m2["eval_return"])  # equal keys repeat
    assert not np.allclose(m1["q_loss"][0], m1["q_loss"][1])  # different seeds differ
    assert np.all(m1["env_steps"][:, -1] == cfg.steps)
    assert np.all(m1["nonfinite"] == -1)
    # seed i does not depend on how many seeds are vmapped with it: tests/test_merge.py (the runner's
    # 1- and 3-seed runs are the 4-seed run's, every metric column) and tests/test_sweep.py (the pure
    # program at 2 agents and at 4, bit for bit at XLA's default optimisation)


def test_replay_stores_true_next_obs_and_terminal_flags():
    # Pitfall with random actions: pit deaths are terminal, time-limit ends are not.
    cfg = resolve("pitfall-sac", steps=400, eval_every=400, seeds=1, num_envs=4, start_steps=400,
                  batch_size=32, buffer_size=400, critic_hidden=(8,), eval_episodes=1)
    p = build(cfg)
    state = jax.jit(p.init)(jax.random.PRNGKey(3))
    state, _ = jax.jit(p.segment)(state)
    data = jax.device_get(state.replay.data)
    task = p.eval_env.unwrapped
    in_pit = np.asarray(jax.vmap(task.in_pit)(jnp.asarray(data.next_obs)))
    np.testing.assert_array_equal(data.terminal > 0, in_pit)
    assert data.terminal.sum() > 0
    # next_obs is the position one move of at most max_step away, never the reset start point
    step = np.linalg.norm(data.next_obs - data.obs, axis=-1)
    assert step.max() <= task.max_step * np.sqrt(2) + 1e-5


def test_segment_resets_redraw_the_cached_starts_once_per_segment():
    # random starts, 4-step episodes, 12 iterations per segment, 2 envs: an env restarts at
    # iterations 4, 8 from the start drawn when segment 1 began (S1), at 12 from S1 too (its episode
    # ended in segment 1's last iteration), at 16, 20 from the one drawn when segment 2 began (S2)
    from envs.toy import FourGoals
    from envs.wrappers import TimeLimit

    cfg = tiny(seeds=1, policy="gaussian", flows=0, num_envs=2, eval_every=24, steps=48, batch_size=16,
               buffer_size=48, eval_episodes=1, analysis_every=0, train_resets="segment")
    p = Program(cfg, env=TimeLimit(FourGoals(start_noise=0.1), 4))
    assert p.train_env.starts == "cached"
    state = jax.jit(p.init)(jax.random.PRNGKey(0))
    seg = jax.jit(p.segment)
    s0 = np.asarray(state.env_state.obs)
    state, m1 = seg(state)
    s1 = np.asarray(state.env_state.info["next_start"]["obs"])
    state, m2 = seg(state)
    s2 = np.asarray(state.env_state.info["next_start"]["obs"])
    obs = np.asarray(state.replay.data.obs).reshape(24, 2, 2)  # [iteration, env, xy]
    next_obs = np.asarray(state.replay.data.next_obs).reshape(24, 2, 2)
    np.testing.assert_array_equal(obs[0], s0)
    for t in (4, 8, 12):
        np.testing.assert_array_equal(obs[t], s1)
    for t in (16, 20):
        np.testing.assert_array_equal(obs[t], s2)
    assert np.all(np.abs(s0 - s1) > 0) and np.all(np.abs(s1 - s2) > 0)
    assert np.all(np.abs(next_obs[3] - obs[4]) > 0)  # the replay keeps the true last obs, not the restart
    for m in (m1, m2):
        assert np.isfinite(float(m["q_loss"])) and np.isfinite(float(m["eval_return"]))
        assert int(m["nonfinite"].max()) == -1
    assert int(m2["updates"]) > 0


def test_gaussian_v_critic_td3_and_autotune_run():
    for kw in (dict(policy="gaussian"), dict(critic="v"), dict(autotune=True, policy="planar"),
               dict(algo="td3", policy="gaussian"), dict(policy="iaf", flows=2, base="average")):
        cfg = tiny(seeds=1, steps=100, **kw)
        _, m = jax.jit(jax.vmap(make_train(cfg)))(seed_keys(cfg))
        assert np.all(np.isfinite(m["q_loss"])) and np.all(m["nonfinite"] == -1), kw
        if kw.get("autotune"):
            assert float(m["alpha"][0, -1]) != pytest.approx(cfg.alpha)


def _columns(run_dir):
    """A run folder's metrics.csv rows, every column but the wall time."""
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]


def test_resume_equals_uninterrupted_run(tmp_path, cache_lookups, compiles):
    from nfsac_jax.runner import forget_compiled

    cfg_full = tiny(steps=300, out=str(tmp_path / "full"))
    run(cfg_full, progress=False)
    part = str(tmp_path / "part")
    run(tiny(steps=100, out=part), progress=False)
    compiles.clear()
    run(tiny(steps=200, out=part), resume=True, progress=False)  # resume and extend 100 -> 200
    # in the same process the resume reuses the jitted programs of the first part: no trace, no compile
    assert not [e for e in compiles if e.endswith(("jaxpr_trace_duration", "backend_compile_duration"))], compiles
    forget_compiled()  # as a new process: traced again, compiled from XLA's persistent cache
    cache_lookups()
    run(tiny(steps=300, out=part), resume=True, progress=False)  # 200 -> 300
    # the restored state reaches the programs with the shardings of a fresh run's state, so a
    # resume compiles nothing new (it once compiled the segment again: P('agents') vs jit's P())
    lookups = cache_lookups()
    assert "/jax/compilation_cache/cache_hits" in lookups and "/jax/compilation_cache/cache_misses" not in lookups
    assert _columns(part) == _columns(str(tmp_path / "full"))
    summary = json.load(open(os.path.join(part, "summary.json")))
    assert summary["env_steps"] == 300 and len(summary["per_seed_max_eval_return"]) == 2
    cfg = json.load(open(os.path.join(part, "config.json")))
    assert cfg["steps"] == 300 and cfg["flows"] == 4


def test_keep_zero_writes_no_checkpoint_and_trains_the_same(tmp_path):
    # keep 0: no checkpoints (on a lent machine whose disk goes with it, saving a 5-seed humanoid
    # replay cost 9-17 s per save), the same rows, the policy and summary still written
    import dataclasses

    from nfsac_jax.config import SAME_TRAINING_IGNORES, ConfigError, config_difference, validate

    kept, bare = str(tmp_path / "kept"), str(tmp_path / "bare")
    run(tiny(steps=200, out=kept), progress=False)
    run(tiny(steps=200, out=bare, keep=0), progress=False)
    assert os.listdir(os.path.join(kept, "checkpoints")) and not os.path.exists(os.path.join(bare, "checkpoints"))
    assert {"config.json", "metrics.csv", "policy.msgpack", "summary.json"} <= set(os.listdir(bare))
    assert _columns(bare) == _columns(kept)
    with pytest.raises(ConfigError, match="resume: checkpoint: no finished checkpoint"):
        run(tiny(steps=300, out=bare, keep=0), resume=True, progress=False)
    assert json.load(open(os.path.join(bare, "summary.json")))["env_steps"] == 200  # nothing overwritten
    cfg = tiny(keep=0)
    assert config_difference(tiny().to_dict(), cfg, ignore=SAME_TRAINING_IGNORES) is None  # the same training
    with pytest.raises(ConfigError, match="keep: must be an integer >= 0, got -1"):
        validate(dataclasses.replace(cfg, keep=-1))


def test_runner_matches_pure_train():
    cfg = tiny()
    result = run(cfg, progress=False)
    _, m = jax.jit(jax.vmap(make_train(cfg)))(seed_keys(cfg))
    last = [r["eval_return"] for r in result.rows if r["env_steps"] == cfg.steps]
    np.testing.assert_allclose(last, m["eval_return"][:, -1], rtol=1e-5, atol=1e-5)
    assert all(r["v_loss"] == "" for r in result.rows)  # twin Q critics: no V network, no V loss


def test_load_agent_acts(tmp_path):
    import nfsac_jax

    out = str(tmp_path / "run")
    nfsac_jax.train("four_goals-sacnf", **{**TINY, "out": out})
    agent = nfsac_jax.load(out, seed=1)
    obs = jnp.zeros((3, 2))
    a = agent.act(obs, jax.random.PRNGKey(0))
    assert a.shape == (3, 2) and bool(jnp.all(jnp.abs(a) <= 1))
    d1 = agent.act(obs, deterministic=True)
    np.testing.assert_array_equal(d1, agent.act(obs, jax.random.PRNGKey(5), deterministic=True))
    obs_t, alive, rewards = agent.rollout(jax.random.PRNGKey(1), 4)
    assert obs_t.shape == (4, envs.make("four_goals").episode_length + 1, 2)
    with pytest.raises(ValueError, match="seed"):
        nfsac_jax.load(out, seed=2)


def test_program_size_does_not_grow_with_updates_or_iterations():
    # Loops are lax.scan, never unrolled: the traced program is the same size for 1 or 16 updates
    # per iteration and for 10 or 100 iterations per segment (so compile time does not grow).
    def size(**kw):
        p = build(tiny(seeds=1, **kw))
        state = jax.eval_shape(p.init, jax.random.PRNGKey(0))
        return len(str(jax.make_jaxpr(p.segment)(state)))

    # (only literal numbers such as scan lengths and key counts differ)
    a, b = size(updates_per_iter=1), size(updates_per_iter=16)
    assert abs(a - b) < 0.001 * a, (a, b)
    a, b = size(eval_every=100, steps=200), size(eval_every=1000, steps=1000)
    assert abs(a - b) < 0.001 * a, (a, b)


def test_train_return_is_empty_where_no_training_episode_ended():
    # four_goals episodes last 20 steps; with one env and 10-step segments, every other segment
    # ends none: its train_return must be empty, not a mean of 0 (seen on walker2d's 1000-step episodes).
    # The paper's V critic (critic v) here, so its V loss is written (test_runner_matches_pure_train: empty without).
    # Batch 16: the first segment (10 steps) has no update, so it has no training metrics either.
    result = run(tiny(seeds=1, steps=40, eval_every=10, start_steps=10, batch_size=16, critic="v"), progress=False)
    got = [(r["env_steps"], r["train_return"] == "") for r in result.rows]
    assert got == [(10, True), (20, False), (30, True), (40, False)]
    assert all(np.isfinite(r["train_return"]) for r in result.rows if r["train_return"] != "")
    first, *later = result.rows
    assert first["updates"] == 0 and all(first[k] == "" for k in ("q_loss", "pi_loss", "v_loss", "alpha", "entropy"))
    assert all(np.isfinite(r["v_loss"]) and r["v_loss"] > 0 and r["alpha"] > 0 for r in later)
