"""The host runner: host-stepped gymnasium tasks (`gym:Hopper-v5`, `pybullet:HopperBulletEnv-v0`)
with the agent, networks, losses, replay and config of the compiled trainer.

The paper's setting: MuJoCo tasks stepped on the CPU, 1 environment and 1 update per step. Per
iteration the host steps seeds x num_envs environments (envs/host.py, a plain list) and makes ONE
jitted call (`HostProgram.step`, vmapped over seeds) that
    1. inserts the new transitions into the device-side replay (replay.py),
    2. runs `updates_per_iter` gradient updates (`trainer.Program.update`, the compiled path's),
    3. returns the next actions (uniform for the first `start_steps` env steps, then pi(.|s')),
so an environment step costs one device round trip. Every `eval_every` steps: `eval_episodes`
deterministic episodes per seed on separate host environments, the metrics row, a checkpoint.

`host_schedule` "overlap" splits that call in two, `HostProgram.insert_act` (1, then 3 with the
policy from before this step's updates) and `HostProgram.update` (2): the host fetches the actions
as soon as the first is done and steps the environments while the device runs the updates (JAX
dispatches them without waiting). The actions are one update late; everything else (the
transitions, the updates, their random keys) is the serial schedule's, so the two schedules give the
same parameters while the actions are uniform (tests/test_host_envs.py).

Transitions: `terminated` (the task ended) is stored as terminal; `truncated` (gymnasium's
TimeLimit) is not, so the critic bootstraps there. The stored next observation is the one the step
returned, read before the env is reset (the reset observation only starts the next episode).

Run folder and exit codes as runner.py (same config.json, metrics.csv columns, summary.json,
policy.msgpack, checkpoints/). Resume restores agent, replay, keys and counters exactly; the host
environments cannot be checkpointed, so the episodes in flight restart (docs/RELIABILITY.md).
"""
from __future__ import annotations

import functools
import json
import os
import shutil
import time
from typing import Any, Optional

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs import host as host_envs
from nfsac_jax import checkpoint as ckpt
from nfsac_jax import host_workers
from nfsac_jax import replay as replay_lib
from nfsac_jax.analysis import count_params
from nfsac_jax.config import Config, ConfigError, validate
from nfsac_jax.runner import (NonFiniteError, Progress, Result, atomic_write, check_memory, csv_text, first_nonfinite,
                              prepare_out, rows_from_metrics, save_policy, summarize)
from nfsac_jax.tensorboard import write_run as write_tensorboard
from nfsac_jax.trainer import METRICS, WATCHED, Program, seed_keys


@struct.dataclass
class HostState:
    params: dict
    target: dict
    opt_state: Any
    replay: replay_lib.Replay
    key: jax.Array
    env_steps: jax.Array    # int32 []
    updates: jax.Array      # int32 []
    nonfinite: jax.Array    # int32 [len(WATCHED)], env step of the first non-finite value, -1 never
    sums: jax.Array         # float32 [len(METRICS)]: this segment's metrics summed over ready iterations
    ready_iters: jax.Array  # float32 []: iterations of this segment that updated


class HostProgram:
    """The jitted pieces of a host run for one config (per seed; vmap them)."""

    def __init__(self, cfg: Config, observation_size: int, action_size: int, episode_length: int):
        self.cfg = validate(cfg)
        spec = host_envs.Spec(observation_size, action_size, episode_length)
        self.program = Program(self.cfg, env=spec)  # policy, critics, optimiser, update: the compiled path's
        self.obs_size, self.act_size = observation_size, action_size
        self.policy = self.program.policy

    def init(self, key) -> HostState:
        cfg, p = self.cfg, self.program
        # the same splits as Program.init: a seed starts from the compiled program's parameters
        k_pi, k_q, k_v, _k_env, key = jax.random.split(key, 5)
        params = {
            "policy": p.policy.init(k_pi, self.obs_size),
            "q": p.critics.init_q(k_q, self.obs_size, self.act_size),
            "log_alpha": jnp.log(jnp.asarray(max(cfg.alpha, 1e-8), jnp.float32)),
        }
        if cfg.algo == "td3":
            target = {"q": params["q"], "policy": params["policy"]}
        elif cfg.critic == "v":
            params["v"] = p.critics.init_v(k_v, self.obs_size)
            target = {"v": params["v"]}
        else:
            target = {"q": params["q"]}
        return HostState(
            params=params, target=target, opt_state=p.tx.init(params),
            replay=replay_lib.init(cfg.buffer_size, self.obs_size, self.act_size), key=key,
            env_steps=jnp.zeros((), jnp.int32), updates=jnp.zeros((), jnp.int32),
            nonfinite=jnp.full((len(WATCHED),), -1, jnp.int32),
            sums=jnp.zeros((len(METRICS),), jnp.float32), ready_iters=jnp.zeros((), jnp.float32))

    def _act(self, params, env_steps, obs, key):
        k_act, k_rand = jax.random.split(key)
        return jnp.where(
            env_steps < self.cfg.start_steps,
            jax.random.uniform(k_rand, (obs.shape[0], self.act_size), minval=-1.0, maxval=1.0),
            self.program.explore(params, obs, k_act))

    def first_action(self, state: HostState, obs):
        """Actions for the first observations of a run (or of a resumed run)."""
        key, k = jax.random.split(state.key)
        return state.replace(key=key), self._act(state.params, state.env_steps, obs, k)

    def unpack(self, packed):
        """(transition, next obs after resets) from one seed's `pack`ed step [num_envs, width]."""
        o, a = self.obs_size, self.act_size
        trans = replay_lib.Transition(obs=packed[:, :o], action=packed[:, o:o + a], reward=packed[:, o + a],
                                      next_obs=packed[:, o + a + 1:2 * o + a + 1], terminal=packed[:, 2 * o + a + 1])
        return trans, packed[:, 2 * o + a + 2:]

    def _insert(self, state: HostState, packed):
        """(state with the step's transitions stored and counted, next obs after resets)."""
        trans, next_obs = self.unpack(packed)
        return state.replace(replay=replay_lib.insert(state.replay, trans),
                             env_steps=state.env_steps + self.cfg.num_envs), next_obs

    def _update(self, state: HostState, key) -> HostState:
        """`updates_per_iter` updates (none before the replay holds a batch) and the metric sums."""
        ready = state.replay.size >= self.cfg.batch_size
        (params, target, opt_state, updates, nonfinite), m = self.program.updates(  # the compiled path's
            (state.params, state.target, state.opt_state, state.updates, state.nonfinite),
            state.replay, ready, state.env_steps, key)
        metrics = jnp.stack([jnp.mean(m[name]) for name in METRICS])
        return state.replace(params=params, target=target, opt_state=opt_state, updates=updates, nonfinite=nonfinite,
                             sums=state.sums + jnp.where(ready, metrics, 0.0),
                             ready_iters=state.ready_iters + ready.astype(jnp.float32))

    def step(self, state: HostState, packed):
        """Insert the step's transitions, update, and act on the next observations (after resets);
        `packed` [num_envs, width] is one seed's slice of `pack`."""
        key, k_upd, k_act = jax.random.split(state.key, 3)
        state, next_obs = self._insert(state, packed)
        state = self._update(state, k_upd)
        return state.replace(key=key), self._act(state.params, state.env_steps, next_obs, k_act)

    def insert_act(self, state: HostState, packed):
        """The overlap schedule's first call: insert, then act with the parameters before this
        step's updates (`update` runs them). Uses the step's action key; the key advances in `update`."""
        _, _, k_act = jax.random.split(state.key, 3)
        state, next_obs = self._insert(state, packed)
        return state, self._act(state.params, state.env_steps, next_obs, k_act)

    def update(self, state: HostState) -> HostState:
        """The overlap schedule's second call: the step's updates, with `step`'s update key."""
        key, k_upd, _ = jax.random.split(state.key, 3)
        return self._update(state, k_upd).replace(key=key)

    def segment_end(self, state: HostState, analyse: bool):
        """The segment's training metrics (and, when `analyse`, the shape KL); clears the sums."""
        key, k_kl = jax.random.split(state.key)
        denom = jnp.maximum(state.ready_iters, 1.0)
        out = {name: state.sums[i] / denom for i, name in enumerate(METRICS)}
        kl = (self.program.shape_kl(state.params["policy"], state.replay, k_kl) if analyse
              else jnp.asarray(jnp.nan, jnp.float32))
        out.update(env_steps=state.env_steps, updates=state.updates, nonfinite=state.nonfinite, kl_to_gaussian=kl,
                   update_iters=state.ready_iters,
                   params_finite=jnp.all(jnp.stack([jnp.all(jnp.isfinite(x))
                                                    for x in jax.tree_util.tree_leaves(state.params)])))
        state = state.replace(key=key, sums=jnp.zeros_like(state.sums), ready_iters=jnp.zeros_like(state.ready_iters))
        return state, out


def evaluate(eval_envs: host_envs.HostEnvs, det_action, policy_params, index: int):
    """eval_episodes deterministic episodes per seed, in parallel (the envs of one seed in one
    batch; envs/host.run_episodes steps them): (mean returns [S], stds [S]). Episode e of evaluation
    `index` starts from the same seed in every run."""
    obs = eval_envs.reset(index, stream=1)
    seeds, n, size = obs.shape
    flat = [env for row in eval_envs.envs for env in row]
    act = lambda o, t: np.asarray(det_action(policy_params, o.reshape(seeds, n, size))).reshape(seeds * n, -1)  # noqa: E731
    _, _, rewards = host_envs.run_episodes(flat, obs.reshape(seeds * n, size), act, eval_envs.episode_length,
                                           keep_obs=False)
    ret = rewards.cumsum(1)[:, -1].reshape(seeds, n)  # summed step by step, as a running return
    return ret.mean(1), ret.std(1)


class Compiled:
    """The jitted, seed-vmapped functions of one HostProgram."""

    def __init__(self, hp: HostProgram):
        self.hp = hp
        self.init = jax.jit(jax.vmap(hp.init))
        self.first_action = jax.jit(jax.vmap(hp.first_action), donate_argnums=0)
        self.step = jax.jit(jax.vmap(hp.step), donate_argnums=0)
        insert_act = jax.jit(jax.vmap(hp.insert_act), donate_argnums=0)
        update = jax.jit(jax.vmap(hp.update), donate_argnums=0)

        def overlapped(state, packed):  # two dispatches: the actions are fetched without waiting for the updates
            state, action = insert_act(state, packed)
            return update(state), action

        # a training step's call(s): (state, packed) -> (state, next actions)
        self.call = overlapped if hp.cfg.host_schedule == "overlap" else self.step
        ends = {a: jax.jit(jax.vmap(functools.partial(hp.segment_end, analyse=a)), donate_argnums=0) for a in (False, True)}
        self.segment_end = lambda state, analyse: ends[bool(analyse)](state)
        self.det_action = jax.jit(jax.vmap(hp.policy.deterministic_action))


def _check_available(cfg: Config) -> None:
    why = host_envs.available(cfg.env)
    if why is not None:
        raise ConfigError("env", why)


def build(cfg: Config):
    """(HostProgram, Compiled, training envs, evaluation envs) of a host config."""
    cfg = validate(cfg)
    _check_available(cfg)
    # host_workers: the same environments stepped in worker processes (nfsac_jax/host_workers.py);
    # evaluation stays here (its episodes run in lockstep, envs/host.run_episodes)
    train_envs = (host_workers.WorkerEnvs if cfg.host_workers else host_envs.HostEnvs)(cfg, cfg.num_envs)
    eval_envs = host_envs.HostEnvs(cfg, cfg.eval_episodes)
    hp = HostProgram(cfg, train_envs.obs_size, train_envs.act_size, train_envs.episode_length)
    return hp, Compiled(hp), train_envs, eval_envs


def pack(obs, action, reward, final, terminal, nxt) -> np.ndarray:
    """A step's host data as one float32 array [seeds, n, 3 * obs + act + 2] (obs, action, reward,
    final obs, terminal, next obs after resets): one host-to-device transfer per step instead of six
    (on a GPU each transfer is a round trip of its own)."""
    return np.concatenate([obs, action, reward[..., None], final, terminal[..., None], nxt], axis=-1, dtype=np.float32)


PARTS = ("fetch", "host_env", "transfer", "call")  # a training step's parts, in order (benchmark's parts_ms)


def advance(fns: Compiled, envs: host_envs.HostEnvs, state: HostState, obs, action, clock: Optional[dict] = None,
            wait: bool = False):
    """One training step of every seed: the host environments step on `action`, then the jitted
    call (insert, update, next actions), or under the overlap schedule its two calls (insert and
    act, then update). -> (state, next actions, next obs, finished returns per seed). `clock` (if
    given) accumulates the seconds of each of PARTS; only `fetch` and `host_env` end where they are
    counted unless `wait` (then the transfer and the calls are waited for too: benchmark's probe;
    training never waits)."""
    t0 = time.perf_counter()
    a = np.asarray(action)  # the step's one device-to-host transfer (waits for the previous call)
    t1 = time.perf_counter()
    final, reward, terminal, nxt, finished = envs.step(a)
    t2 = time.perf_counter()
    packed = jax.device_put(pack(obs, a, reward, final, terminal, nxt))
    if wait:
        packed.block_until_ready()
    t3 = time.perf_counter()
    state, action = fns.call(state, packed)
    if wait:
        jax.block_until_ready((state, action))
    if clock is not None:
        for name, dt in zip(PARTS, (t1 - t0, t2 - t1, t3 - t2, time.perf_counter() - t3)):
            clock[name] += dt
    return state, action, nxt, finished


def run(cfg: Config, resume: bool = False, overwrite: bool = False, progress: bool = True, stream=None,
        tensorboard: bool = False) -> Result:
    """As runner.run, for a host task."""
    cfg = validate(cfg)
    if not host_envs.is_host(cfg.env):
        raise ConfigError("env", f"the host runner trains host tasks ({', '.join(host_envs.PREFIXES)}), got {cfg.env!r}")
    _check_available(cfg)
    meta = prepare_out(cfg, resume, overwrite)
    hp, fns, train_envs, eval_envs = build(cfg)
    try:  # the environments (worker processes with host_workers) close however the run ends
        return _train(cfg, meta, resume, overwrite, hp, fns, train_envs, eval_envs, progress, stream, tensorboard)
    finally:
        train_envs.close()
        eval_envs.close()


def _train(cfg, meta, resume, overwrite, hp, fns, train_envs, eval_envs, progress, stream, tensorboard) -> Result:
    """run's training, on environments already built (run closes them)."""
    check_memory(cfg, hp.obs_size, hp.act_size)
    jax.config.update("jax_default_matmul_precision", cfg.matmul_precision)

    out, mngr = cfg.out, None
    if out is not None:
        if overwrite and not resume and os.path.isdir(out):
            shutil.rmtree(out)
        os.makedirs(out, exist_ok=True)
        atomic_write(os.path.join(out, "config.json"), json.dumps(cfg.to_dict(), indent=2))
        mngr = ckpt.manager(os.path.join(out, "checkpoints"), cfg.keep)  # None for keep 0

    keys = seed_keys(cfg)
    rows: list = []
    wall_before = 0.0
    if meta is not None:
        try:
            state, meta = ckpt.restore(os.path.join(out, "checkpoints"), jax.eval_shape(fns.init, keys))
        except ckpt.CheckpointError as err:
            raise ConfigError("resume", str(err)) from None
        rows, wall_before = meta["rows"], float(meta["wall_s"])
    else:
        state = fns.init(keys)

    t0 = time.perf_counter()
    wall = lambda: wall_before + time.perf_counter() - t0
    done_steps = int(np.asarray(state.env_steps)[0])
    bar = Progress(cfg.steps, stream, progress)
    last_ckpt = None
    if mngr is not None and mngr.latest_step() is not None:
        last_ckpt = os.path.join(out, "checkpoints", str(mngr.latest_step()))
    ckpt_every = cfg.checkpoint_every or cfg.eval_every
    timing = {"train_s": 0.0, "eval_s": 0.0}

    # The episodes in flight are not in the checkpoint: a (resumed) run starts new ones, seeded by
    # the step it starts at.
    obs = train_envs.reset(done_steps)
    state, action = fns.first_action(state, jnp.asarray(obs))
    while done_steps < cfg.steps:
        t_train = time.perf_counter()
        finished = [[] for _ in range(cfg.seeds)]
        for _ in range(cfg.iters_per_segment):
            state, action, obs, done_returns = advance(fns, train_envs, state, obs, action)
            for s, f in enumerate(done_returns):
                finished[s].extend(f)
        analyse = bool(fns.hp.program.analyse_now(done_steps + cfg.eval_every))  # the compiled runner's rule, on the host
        state, m = fns.segment_end(state, analyse)
        m = jax.device_get(m)
        timing["train_s"] += time.perf_counter() - t_train
        t_eval = time.perf_counter()
        ret, std = evaluate(eval_envs, fns.det_action, state.params["policy"], int(m["env_steps"][0]) // cfg.eval_every)
        timing["eval_s"] += time.perf_counter() - t_eval
        m = dict(m, eval_return=ret, eval_return_std=std, eval_env_steps=np.asarray(m["env_steps"]),
                 train_return=np.array([float(np.mean(f)) if f else 0.0 for f in finished]),
                 train_episodes=np.array([len(f) for f in finished]))
        bad = first_nonfinite(m)
        if bad is not None:
            raise NonFiniteError(bad[0], bad[1], bad[2], last_ckpt)
        done_steps = int(m["env_steps"][0])
        rows.extend(rows_from_metrics(m, cfg, wall()))
        bar.update(done_steps, float(ret.mean()), float(ret.std()), wall())
        if out is not None:
            atomic_write(os.path.join(out, "metrics.csv"), csv_text(rows))
            if tensorboard:  # from the CSV just written, as runner.run
                write_tensorboard(out)
            if done_steps % ckpt_every == 0 or done_steps >= cfg.steps:
                save_policy(out, state.params["policy"])
                if ckpt.save(mngr, done_steps, state, {
                        "config": cfg.to_dict(), "env_steps": done_steps, "rows": rows, "wall_s": wall()}):
                    last_ckpt = os.path.join(out, "checkpoints", str(done_steps))

    summary = summarize(rows, cfg.seeds, wall())
    summary["policy_params"] = count_params(jax.tree_util.tree_map(lambda x: x[0], state.params["policy"]))
    summary["host_train_s"], summary["host_eval_s"] = round(timing["train_s"], 3), round(timing["eval_s"], 3)
    if out is not None:
        atomic_write(os.path.join(out, "summary.json"), json.dumps(summary, indent=2))
        ckpt.close(mngr)
    return Result(cfg, rows, summary, state, hp, out)


def restore(cfg: Config):
    """The latest checkpoint's HostState of the run folder cfg.out (leaves with a seed axis), and its meta."""
    cfg = validate(cfg)
    _check_available(cfg)
    sizes = host_envs.spec(cfg.env, cfg.episode_length)
    hp = HostProgram(cfg, sizes.observation_size, sizes.action_size, sizes.episode_length)
    template = jax.eval_shape(jax.vmap(hp.init), seed_keys(cfg))
    return ckpt.restore(os.path.join(cfg.out, "checkpoints"), template)


def benchmark(cfg: Config, steps: int, warmup: int = 300, probe: int = 200) -> dict:
    """Env steps per second of the training loop (host steps + the jitted call(s) per step), after
    `warmup` iterations (compile included there), over `steps` iterations; no evaluation.

    Then `probe` more iterations (at most `steps`) with a wait after each part, for where a step's
    time goes (`parts_ms`, milliseconds per iteration): `fetch` (the actions to the host), `host_env`
    (the environments), `transfer` (the packed step to the device), `call` (the jitted call until
    its actions are ready); and `empty_call`, a jitted call that takes and returns the same state
    (donated) and does nothing else: what passing the state costs without any work. Under the
    serial schedule the timed loop overlaps nothing either (each step waits for the previous call's
    actions), so its time per iteration is about the sum of the parts; under the overlap schedule
    the updates run during the next step's host work, so it can be less."""
    cfg = validate(cfg)
    for name, value, least in (("steps", steps, 1), ("warmup", warmup, 0), ("probe", probe, 0)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
            raise ConfigError(name, f"expected an integer >= {least}, got {value!r}")
    hp, fns, train_envs, eval_envs = build(cfg)
    eval_envs.close()
    jax.config.update("jax_default_matmul_precision", cfg.matmul_precision)
    clock = dict.fromkeys(PARTS, 0.0)
    try:
        state = fns.init(seed_keys(cfg))
        obs = train_envs.reset(0)
        state, action = fns.first_action(state, jnp.asarray(obs))
        for _ in range(warmup):
            state, action, obs, _ = advance(fns, train_envs, state, obs, action)
        np.asarray(action)
        t0 = time.perf_counter()
        for _ in range(steps):
            state, action, obs, _ = advance(fns, train_envs, state, obs, action, clock)
        np.asarray(action)
        wall = time.perf_counter() - t0
        host_s, updates = clock["host_env"], int(np.asarray(state.updates)[0])
        parts = _probe(fns, train_envs, state, obs, action, min(probe, steps))  # takes the state (donated)
    finally:
        train_envs.close()
    iters = steps
    return {"iterations": iters, "seeds": cfg.seeds, "num_envs": cfg.num_envs, "wall_s": round(wall, 3),
            "iterations_per_s": round(iters / wall, 1),
            "env_steps_per_s_per_seed": round(iters * cfg.num_envs / wall, 1),
            "env_steps_per_s_all_seeds": round(iters * cfg.num_envs * cfg.seeds / wall, 1),
            "host_env_step_share": round(host_s / wall, 3),
            "ms_per_iteration": round(1e3 * wall / iters, 3), "parts_ms": parts,
            "updates": updates, "host_schedule": cfg.host_schedule, "host_workers": cfg.host_workers}


def _probe(fns: Compiled, envs: host_envs.HostEnvs, state: HostState, obs, action, n: int) -> dict:
    """benchmark's parts: n training steps waiting after each part, then an empty call that passes
    the state; ms per iteration."""
    if n < 1:
        return {}
    clock = dict.fromkeys(PARTS + ("empty_call",), 0.0)
    touch = jax.jit(lambda st: st, donate_argnums=0)
    state = touch(state)
    jax.block_until_ready(state)  # compiled before timing
    for _ in range(n):
        state, action, obs, _ = advance(fns, envs, state, obs, action, clock, wait=True)
        t = time.perf_counter()
        state = touch(state)
        jax.block_until_ready(state.env_steps)
        clock["empty_call"] += time.perf_counter() - t
    return {name: round(1e3 * v / n, 4) for name, v in clock.items()}
