"""Host-stepped gymnasium tasks (envs/host.py, nfsac_jax/host_runner.py), on the CPU with tiny
networks and a few hundred steps: a short gym:Hopper-v5 run through the CLI, the stored next
observation at a time limit, terminal vs truncation in the replay, bad names, resume."""
import csv
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium", reason="host tasks need gymnasium: pip install 'nfsac-jax[host]'")

import jax  # noqa: E402

from envs import host as host_envs  # noqa: E402
from nfsac_jax.config import ConfigError, resolve, validate  # noqa: E402

from nfsac_jax.cli import main  # noqa: E402

from _helpers import assert_refused, exit_code, subprocess_env  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
pytestmark = pytest.mark.skipif(host_envs.available("gym:Hopper-v5") is not None,
                                reason=f"{host_envs.available('gym:Hopper-v5')}")

TINY = dict(env="gym:Hopper-v5", policy="gaussian", flows=0, hidden=(16,), critic_hidden=(16, 16), seeds=2,
            steps=200, eval_every=100, start_steps=50, batch_size=32, buffer_size=1000, eval_episodes=2,
            episode_length=50, analysis_every=0, checkpoint_every=0)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "nfsac_jax", *args], capture_output=True, text=True, env=subprocess_env(),
                          cwd=ROOT, timeout=600)


def test_short_run_cli_writes_the_run_folder(tmp_path):
    out = tmp_path / "run"
    proc = _cli("train", "--preset", "gym_hopper-sac-paper", "--hidden", "16", "--critic-hidden", "16,16",
                "--seeds", "2", "--steps", "200", "--eval-every", "100", "--checkpoint-every", "0",
                "--start-steps", "50", "--batch-size", "32", "--buffer-size", "1000", "--eval-episodes", "2",
                "--episode-length", "50", "--analysis-every", "0", "--quiet", "--tensorboard", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    for name in ("config.json", "metrics.csv", "summary.json", "policy.msgpack", "checkpoints"):
        assert (out / name).exists(), name
    with open(out / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    from nfsac_jax.runner import CSV_COLUMNS

    assert tuple(rows[0].keys()) == CSV_COLUMNS
    assert [(r["seed"], r["env_steps"]) for r in rows] == [("0", "100"), ("1", "100"), ("0", "200"), ("1", "200")]
    assert all(math.isfinite(float(r["eval_return"])) and math.isfinite(float(r["train_return"])) for r in rows)
    assert int(rows[-1]["updates"]) == 200 - 32 + 1  # one update per step once the replay holds a batch
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["env"] == "gym:Hopper-v5" and cfg["num_envs"] == 1 and cfg["updates_per_iter"] == 1
    assert json.loads((out / "summary.json").read_text())["env_steps"] == 200
    from nfsac_jax.tensorboard import read_scalars  # --tensorboard: the same scalars as metrics.csv

    assert [step for step, _ in read_scalars(str(out / "tensorboard" / "seed_1"))["eval_return"]] == [100, 200]


def test_bad_task_names_exit_2(capsys):
    # in-process through the CLI's main (test_cli checks the exit code of a real `python -m nfsac_jax`)
    assert exit_code(main, ["train", "--env", "gym:Nope-v5", "--steps", "10"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "gym:" in err and "Hopper-v5" in err
    assert exit_code(main, ["train", "--env", "Hopper-v5"]) == 2
    err = capsys.readouterr().err
    assert "gym:" in err and "pybullet:" in err
    with pytest.raises(ConfigError, match="eval_mode"):
        validate(resolve(None, **dict(TINY, eval_mode="overlap")))
    # the host runner has no setting axis and runs on one device: refused before anything is built
    for sweep in ("lr=1e-3,3e-4", "flows=1,2"):
        assert_refused(main, ["train", "--preset", "gym_hopper-sac-paper", "--sweep", sweep, "--out", "/nonexistent/x"],
                       capsys, "sweep")
    assert_refused(main, ["train", "--preset", "gym_hopper-sac-paper", "--coordinator", "localhost:1234",
                          "--num-processes", "2", "--process-id", "0"], capsys, "coordinator")
    with pytest.raises(ConfigError, match="devices.*allowed: 1"):
        validate(resolve(None, **dict(TINY, devices=2)))


class _Recorder:
    """Wraps a HostEnv and records what each step returned, before any reset."""

    def __init__(self, env):
        self.env, self.log = env, []
        self.observation_size, self.action_size, self.episode_length = env.observation_size, env.action_size, env.episode_length

    def reset(self, seed=None):
        return self.env.reset(seed)

    def step(self, action):
        result = self.env.step(action)
        self.log.append(result)
        return result

    def close(self):
        self.env.close()


def _stored(cfg):
    """Run the host loop by hand for cfg.steps steps with recording envs; (replay data of seed 0,
    the step results of seed 0's env 0)."""
    from nfsac_jax import host_runner

    hp, fns, train_envs, eval_envs = host_runner.build(validate(resolve(None, **cfg)))
    eval_envs.close()
    rec = train_envs.envs[0][0] = _Recorder(train_envs.envs[0][0])
    state = fns.init(host_runner.seed_keys(hp.cfg))
    obs = train_envs.reset(0)
    state, action = fns.first_action(state, jax.numpy.asarray(obs))
    for _ in range(hp.cfg.steps):  # the training loop's step (host_runner.run)
        state, action, obs, _ = host_runner.advance(fns, train_envs, state, obs, action)
    train_envs.close()
    data = jax.tree_util.tree_map(lambda x: np.asarray(x[0]), state.replay.data)
    return data, rec.log


@pytest.fixture(scope="module")
def stored():
    # 400 uniform random steps on Hopper with 20-step episodes: random actions make it fall
    # (terminated) in some episodes, the others end at the time limit (truncated). One compile.
    cfg = dict(TINY, seeds=1, steps=400, eval_every=400, start_steps=400, batch_size=32, episode_length=20)
    return _stored(cfg)


def test_time_limit_stores_the_final_observation_not_the_reset_one(stored):
    data, log = stored
    truncated = [t for t, (_, _, term, trunc) in enumerate(log) if trunc and not term]
    assert truncated, "no time-limit end in 400 steps of 20-step episodes"
    for t in truncated:
        final_obs = log[t][0]
        np.testing.assert_array_equal(data.next_obs[t], final_obs)  # the env's final observation
        assert data.terminal[t] == 0.0  # a truncation bootstraps
        # the next transition starts from the reset observation, which differs from the final one
        assert not np.allclose(data.obs[t + 1], final_obs)
    ended = {t for t, (_, _, term, trunc) in enumerate(log) if term or trunc}
    for t in range(len(log) - 1):
        if t not in ended:
            np.testing.assert_array_equal(data.obs[t + 1], data.next_obs[t])


def test_termination_is_stored_as_terminal(stored):
    data, log = stored
    terminated = [t for t, (_, _, term, _) in enumerate(log) if term]
    assert terminated, "no termination in 400 random steps"
    assert [t for t in range(len(log)) if data.terminal[t] == 1.0] == terminated
    for t in terminated:
        np.testing.assert_array_equal(data.next_obs[t], log[t][0])


def test_resume_restores_agent_replay_and_counters(tmp_path, capsys):
    from nfsac_jax import host_runner

    # the gym presets' optimizer layout (flat: one Adam vector per group) is what is checkpointed;
    # under the overlap schedule (the serial one trains in the CLI test: the state is the same)
    tiny = dict(TINY, seeds=1, optimizer_layout="flat", host_schedule="overlap")
    cfg = validate(resolve(None, **dict(tiny, out=str(tmp_path / "run"))))
    first = host_runner.run(cfg, progress=False)
    restored, meta = host_runner.restore(cfg)
    assert meta["env_steps"] == 200
    for a, b in zip(jax.tree_util.tree_leaves(first.state), jax.tree_util.tree_leaves(restored)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    longer = validate(resolve(None, **dict(tiny, out=str(tmp_path / "run"), steps=300)))
    second = host_runner.run(longer, resume=True, progress=False)
    assert [r["env_steps"] for r in second.rows] == [100, 200, 300]
    assert int(np.asarray(second.state.env_steps)[0]) == 300
    assert int(np.asarray(second.state.replay.size)[0]) == 300
    assert int(np.asarray(second.state.updates)[0]) == 300 - 32 + 1
    with open(tmp_path / "run" / "metrics.csv") as f:
        assert len(list(csv.DictReader(f))) == 3
    # the run folder loads as any run's: its policy acts as the trained one
    import nfsac_jax

    agent = nfsac_jax.load(str(tmp_path / "run"))
    obs = np.linspace(-1.0, 1.0, 11, dtype=np.float32)
    policy = jax.tree_util.tree_map(lambda x: x[0], second.state.params["policy"])
    want = second.program.policy.act(policy, obs, jax.random.PRNGKey(0), True)
    np.testing.assert_allclose(np.asarray(agent.act(obs, deterministic=True)), np.asarray(want), rtol=1e-6)
    # its episodes step host envs (envs/host.rollout), with the compiled rollout's layout: observations
    # up to and including each episode's last are alive, zeros after; the same key, the same episodes
    states, alive, rewards = agent.rollout(jax.random.PRNGKey(3), 3)
    assert states.shape == (3, 51, 11) and alive.shape == (3, 51) and rewards.shape == (3, 50)
    assert alive[:, 0].all() and np.isfinite(states).all()
    for i, last in enumerate(alive.sum(1) - 1):
        assert alive[i, :last + 1].all() and (states[i, last + 1:] == 0).all() and (rewards[i, last:] == 0).all()
        assert (states[i, last] != 0).any() and rewards[i, last - 1] != 0
    np.testing.assert_array_equal(agent.rollout(jax.random.PRNGKey(3), 3)[0], states)
    assert not np.array_equal(agent.rollout(jax.random.PRNGKey(4), 3)[0], states)
    # so `nfsac analyse` reads a host run folder as any other
    assert main(["analyse", str(tmp_path / "run"), "--gap-states", "20", "--gap-actions", "20", "--kl-states", "20",
                 "--kl-samples", "50"]) == 0
    with open(tmp_path / "run" / "analysis.json") as f:
        report = json.load(f)
    assert report["env"] == "gym:Hopper-v5" and len(report["per_seed"]) == 1 and math.isfinite(report["mean"]["kl_to_standard_normal"])
    # videos are not drawn for host tasks: refused in one line, nothing written
    capsys.readouterr()
    assert_refused(main, ["render", str(tmp_path / "run"), "--out", str(tmp_path / "v.gif")], capsys, "host task",
                   out=str(tmp_path / "v.gif"))


def test_overlap_schedule_acts_one_update_late_and_updates_as_serial():
    # HostProgram's two schedules on the same step data (synthetic packed steps, one seed, no env):
    # the updates are the serial schedule's, key for key (equal up to float rounding: the programs
    # differ, so XLA fuses them differently); only the actions differ, drawn before the step's
    # updates (with the serial run's parameters of the step before)
    from nfsac_jax import host_runner

    cfg = validate(resolve(None, **dict(TINY, seeds=1, start_steps=3, batch_size=4)))
    hp = host_runner.HostProgram(cfg, observation_size=5, action_size=2, episode_length=50)
    step, insert_act, update = jax.jit(hp.step), jax.jit(hp.insert_act), jax.jit(hp.update)
    rng = np.random.default_rng(0)
    serial = overlap = hp.init(jax.random.PRNGKey(1))
    for t in range(8):
        packed = rng.normal(size=(1, 3 * 5 + 2 + 2)).astype(np.float32)
        packed[:, 2 * 5 + 2 + 1] = float(t == 5)  # a terminal
        before = serial
        serial, a_serial = step(serial, packed)
        overlap, a_overlap = insert_act(overlap, packed)
        overlap = update(overlap)
        for x, y in zip(jax.tree_util.tree_leaves(serial), jax.tree_util.tree_leaves(overlap)):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-6)
        _, _, k_act = jax.random.split(before.key, 3)
        late = hp._act(before.params, serial.env_steps, jax.numpy.asarray(packed[:, 2 * 5 + 2 + 2:]), k_act)
        np.testing.assert_allclose(np.asarray(a_overlap), np.asarray(late), rtol=1e-5, atol=1e-6)
        if t < 2:  # uniform actions (env steps < start_steps): the same draw
            np.testing.assert_array_equal(np.asarray(a_overlap), np.asarray(a_serial))
    assert int(serial.updates) == 8 - 4 + 1
    assert not np.allclose(np.asarray(a_overlap), np.asarray(a_serial))  # the policy moved: one update late shows


def test_host_schedule_is_checked():
    with pytest.raises(ConfigError, match="host_schedule.*allowed: serial, overlap"):
        validate(resolve(None, **dict(TINY, host_schedule="async")))
    with pytest.raises(ConfigError, match="host_schedule.*allowed for 'hopper': serial"):
        validate(resolve(None, env="hopper", host_schedule="overlap"))


def test_actions_rescaled_to_the_task_box_and_names_checked_without_gymnasium():
    assert host_envs.is_host("gym:Anything") and not host_envs.is_host("hopper")
    with pytest.raises(ValueError, match="known ids"):
        host_envs.split("gym:Hopper-v9")
    env = host_envs.HostEnv("gym:Humanoid-v5", episode_length=5)
    assert (env.observation_size, env.action_size, env.episode_length) == (348, 17, 5)
    np.testing.assert_allclose(env.low + 0.5 * (np.ones(17) + 1.0) * (env.high - env.low), 0.4)
    env.reset(seed=0)
    obs, reward, terminated, truncated = env.step(np.ones(17))
    assert obs.dtype == np.float32 and obs.shape == (348,) and math.isfinite(reward)
    env.close()


def test_pybullet_task_steps():
    why = host_envs.available("pybullet:HopperBulletEnv-v0")
    if why is not None:
        pytest.skip(why)
    env = host_envs.HostEnv("pybullet:HopperBulletEnv-v0", episode_length=3)
    obs = env.reset(seed=0)
    assert obs.shape == (env.observation_size,) == (15,) and env.action_size == 3
    ends = [env.step(np.zeros(3)) for _ in range(3)]
    assert ends[-1][3] and not ends[0][3]  # truncated at the time limit
    env.close()
    # and a short training run through the host runner, as `nfsac train --env pybullet:...` makes it
    from nfsac_jax.host_runner import run

    result = run(validate(resolve(None, **dict(TINY, env="pybullet:HopperBulletEnv-v0", seeds=1, steps=100,
                                                   eval_every=50, eval_episodes=1, episode_length=20))),
                 progress=False)
    assert [r["env_steps"] for r in result.rows] == [50, 100]
    assert all(math.isfinite(r["eval_return"]) and math.isfinite(r["q_loss"]) for r in result.rows)
    assert result.rows[-1]["updates"] == 100 - 32 + 1


def test_bench_host_times_the_training_step_and_its_parts():
    from nfsac_jax import host_runner

    cfg = validate(resolve(None, **TINY))
    r = host_runner.benchmark(cfg, steps=12, warmup=cfg.batch_size, probe=5)
    assert r["iterations"] == 12 and r["seeds"] == 2
    assert r["updates"] == 12 + 1  # the warm-up's last step fills the batch: every timed step updates
    assert r["ms_per_iteration"] > 0 and 0 < r["host_env_step_share"] < 1
    assert set(r["parts_ms"]) == {"fetch", "host_env", "transfer", "call", "empty_call"}
    assert all(v > 0 for v in r["parts_ms"].values())
    for field, bad in (("steps", dict(steps=0)), ("warmup", dict(steps=2, warmup=-1)), ("probe", dict(steps=2, probe=1.5))):
        with pytest.raises(ConfigError, match=field):  # refused before anything is built
            host_runner.benchmark(cfg, **bad)


def test_bench_host_refuses_a_warmup_below_the_batch(capsys):
    assert exit_code(main, ["bench", "host", "--warmup", "10"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "warmup" in err and "256" in err
    assert exit_code(main, ["bench", "host", "--probe", "-1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "probe" in err and ">= 0" in err
    assert exit_code(main, ["bench", "host", "--optimizer-layouts", "flat,leafy"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "optimizer_layout" in err and "per_leaf" in err and "leafy" in err


def test_bench_host_rows_per_optimizer_layout(monkeypatch):
    # the expansion into rows (the timing itself: test_bench_host_times_the_training_step_and_its_parts)
    from nfsac_jax import host_runner
    from nfsac_jax.bench import host as bench_host

    timed = []
    monkeypatch.setattr(host_runner, "benchmark", lambda cfg, **kw: timed.append((cfg.preset, cfg.optimizer_layout, cfg.seeds))
                        or timed_schedules.append(cfg.host_schedule) or {"iterations_per_s": 100.0})
    timed_schedules = []
    out = bench_host.run(["--presets", "gym_hopper-sac-paper,gym_hopper-sacnf-paper", "--seeds", "3",
                          "--optimizer-layouts", "flat,per_leaf"])
    assert list(out["rows"]) == [f"gym_hopper-{a}-paper optimizer_layout={lay}" for a in ("sac", "sacnf")
                                 for lay in ("flat", "per_leaf")]
    assert timed == [(f"gym_hopper-{a}-paper", lay, 3) for a in ("sac", "sacnf") for lay in ("flat", "per_leaf")]
    assert out["rows"]["gym_hopper-sac-paper optimizer_layout=flat"]["hours_per_1m_steps"] == 2.78
    timed.clear()
    assert list(bench_host.run(["--presets", "gym_hopper-sac-paper"])["rows"]) == ["gym_hopper-sac-paper"]
    assert timed == [("gym_hopper-sac-paper", "flat", 5)]  # the preset's own layout
    timed.clear()  # several fields side by side: their product, each row named by its values
    out = bench_host.run(["--presets", "gym_hopper-sac-paper", "--optimizer-layouts", "per_leaf",
                          "--host-schedules", "serial,overlap"])
    assert list(out["rows"]) == [f"gym_hopper-sac-paper optimizer_layout=per_leaf host_schedule={s}"
                                 for s in ("serial", "overlap")]
    assert timed_schedules[-2:] == ["serial", "overlap"]
    timed.clear()
    out = bench_host.run(["--presets", "gym_hopper-sac-paper", "--host-workers", "0,2"])
    assert list(out["rows"]) == [f"gym_hopper-sac-paper host_workers={n}" for n in (0, 2)] and len(timed) == 2
    with pytest.raises(ConfigError, match=r"host_workers.*'0,two' is not a comma list of integers >= 0"):
        bench_host.run(["--presets", "gym_hopper-sac-paper", "--host-workers", "0,two"])


def test_first_seed_seeds_the_envs_of_that_seed():
    # a run of seeds 2.. (--first-seed 2, for nfsac merge) resets its envs as seeds 2.. of a larger run
    whole = host_envs.HostEnvs(validate(resolve(None, **dict(TINY, seeds=3))), 2)
    part = host_envs.HostEnvs(validate(resolve(None, **dict(TINY, seeds=1, first_seed=2))), 2)
    np.testing.assert_array_equal(part.reset(4)[0], whole.reset(4)[2])
    assert not np.array_equal(whole.reset(4)[0], whole.reset(4)[2])


def test_worker_envs_step_as_host_envs():
    # host_workers: the same environments, seeded, stepped and reset as HostEnvs does it, bit for bit
    # (7-step episodes: time limits and falls within the 40 steps); 3 envs in 2 shares (2 here, 1 in
    # the worker); a worker that dies is named, not waited for
    from nfsac_jax import host_workers

    cfg = validate(resolve(None, **dict(TINY, seeds=3, episode_length=7, host_workers=1)))
    serial, workers = host_envs.HostEnvs(cfg, 1), host_workers.WorkerEnvs(cfg, 1)
    try:
        assert [len(workers.local), len(workers.procs)] == [2, 1]
        np.testing.assert_array_equal(serial.reset(4), workers.reset(4))
        rng = np.random.default_rng(0)
        ended = 0
        for t in range(40):
            action = rng.uniform(-1, 1, size=(3, 1, 3)).astype(np.float32)
            want, got = serial.step(action), workers.step(action)
            for x, y in zip(want[:4], got[:4]):
                assert x.dtype == y.dtype
                np.testing.assert_array_equal(x, y)
            assert want[4] == got[4]
            ended += sum(map(len, want[4]))
        assert ended >= 15  # every env finished episodes (7-step limit or a fall)
        np.testing.assert_array_equal(serial.reset(5), workers.reset(5))  # a new epoch's seeds
        workers.procs[0].kill()
        workers.procs[0].join()
        with pytest.raises(RuntimeError, match=r"host worker 1 \(pid \d+\) exited with code -9"):
            workers.step(np.zeros((3, 1, 3), np.float32))
    finally:
        serial.close()
        workers.close()
    assert workers.procs == [] and workers.blocks == []
    # an error inside a worker comes back as its message, naming the worker and its environments
    workers = host_workers.WorkerEnvs(cfg, 1)
    try:
        workers.views[0]["seeds"][:] = -1  # gymnasium refuses a negative seed
        with pytest.raises(RuntimeError, match=r"host worker 1 \(environments 2-2\) failed: \w*Error: Seed must be"):
            workers._command(host_workers._RESET, lambda: None)
    finally:
        workers.close()


def test_a_run_with_host_workers_is_the_run_without(tmp_path):
    from nfsac_jax import host_runner

    out = str(tmp_path / "run")
    plain = host_runner.run(validate(resolve(None, **dict(TINY, steps=100, out=out))), progress=False)
    bare = str(tmp_path / "bare")  # keep 0: this folder gets no checkpoint, the same rows and the policy
    split = host_runner.run(validate(resolve(None, **dict(TINY, steps=100, host_workers=1, keep=0, out=bare))),
                            progress=False)
    untimed = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert untimed(split.rows) == untimed(plain.rows) and len(plain.rows) == 2
    assert os.path.isdir(os.path.join(out, "checkpoints")) and not os.path.exists(os.path.join(bare, "checkpoints"))
    assert os.path.exists(os.path.join(bare, "policy.msgpack")) and os.path.exists(os.path.join(bare, "summary.json"))
    assert all(math.isfinite(r["train_return"]) and r["train_return"] != 0 for r in plain.rows)
    for a, b in zip(jax.tree_util.tree_leaves(plain.state), jax.tree_util.tree_leaves(split.state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # the worker count is where the environments step, not part of the run: a run resumes with another
    more = host_runner.run(validate(resolve(None, **dict(TINY, steps=200, out=out, host_workers=1))), resume=True,
                           progress=False)
    assert [r["env_steps"] for r in more.rows] == [100, 100, 200, 200] and untimed(more.rows[:2]) == untimed(plain.rows)


def test_host_workers_is_checked():
    with pytest.raises(ConfigError, match="host_workers.*integer >= 0"):
        validate(resolve(None, **dict(TINY, host_workers=-1)))
    with pytest.raises(ConfigError, match="host_workers.*allowed for 'hopper': 0"):
        validate(resolve(None, env="hopper", host_workers=2))
    with pytest.raises(ConfigError, match=r"host_workers.*at most seeds x num_envs - 1 = 1.*got 2"):
        validate(resolve(None, **dict(TINY, host_workers=2)))
    assert exit_code(main, ["train", "--preset", "gym_hopper-sac-paper", "--host-workers", "x"]) == 2
