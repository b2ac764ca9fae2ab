"""The host loop: call the compiled segment again and again; log, checkpoint, resume, guard.

It never steps an environment or an update itself: each call of `segment` runs
`eval_every / num_envs` iterations and an evaluation for every seed inside one compiled program.

Run folder (`--out`):
    config.json     the fully resolved config
    metrics.csv     one row per seed (per sweep setting) per evaluation; a sweep's fields are columns
    summary.json    best and final returns, wall time; a sweep's per setting under "settings"
    policy.msgpack  policy parameters of every seed (for `nfsac_jax.load`)
    checkpoints/    orbax checkpoints of the full training state (see checkpoint.py)
"""
from __future__ import annotations

import collections
import csv
import io
import json
import math
import os
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from typing import Any, Optional

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from envs import host as host_envs
from nfsac_jax import _checks
from nfsac_jax import checkpoint as ckpt
from nfsac_jax import sharding
from nfsac_jax import sweep as sweep_lib
from nfsac_jax import toy_metrics
from nfsac_jax.analysis import count_params
from nfsac_jax.tensorboard import write_run as write_tensorboard
from nfsac_jax.config import Config, ConfigError, config_difference, replay_bytes, validate
from nfsac_jax.trainer import METRICS, WATCHED, Program

# eval_env_steps: the env step of the evaluated policy (= env_steps with eval_mode "end"; earlier with
# "overlap", where an evaluation is reported when its episodes finish). Empty cells: not measured.
CSV_COLUMNS = ("seed", "env_steps", "eval_return", "eval_return_std", "eval_env_steps", "train_return", *METRICS,
               "kl_to_gaussian", "updates", "wall_s")


class NonFiniteError(RuntimeError):
    """A loss, parameter or return went NaN/inf. str() is the one-line report."""

    def __init__(self, quantity: str, seed: int, env_step: int, checkpoint: Optional[str], setting: str = ""):
        self.quantity, self.seed, self.env_step, self.setting = quantity, seed, env_step, setting
        kept = f"; last good checkpoint kept: {checkpoint}" if checkpoint else "; no checkpoint was written yet"
        where = f" ({setting})" if setting else ""
        super().__init__(f"non-finite {quantity} in seed {seed}{where} at environment step {env_step}{kept}")


@dataclass
class Result:
    config: Config
    rows: list            # metrics rows (dicts), one per seed (per sweep setting) per evaluation
    summary: dict
    state: Any            # final TrainState (leaves with a leading agent axis: setting * seeds + seed)
    program: Program
    out: Optional[str]


# ---------------------------------------------------------------- small file helpers
def atomic_write(path: str, data: bytes | str) -> None:
    """Write to a temporary file in the same folder, fsync, then rename over `path`."""
    mode = "wb" if isinstance(data, bytes) else "w"
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, mode) as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def csv_text(rows, swept=()) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=(*swept, *CSV_COLUMNS), extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def _check_writable(folder: str) -> None:
    """Prove the output can be created: make (and remove) a probe folder in the deepest existing
    ancestor. os.access alone is not enough (root passes it on read-only or virtual filesystems)."""
    probe = os.path.abspath(folder)
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    if not os.path.isdir(probe):
        raise ConfigError("out", f"cannot write to {folder!r} ({probe!r} is not a folder)")
    try:
        os.rmdir(tempfile.mkdtemp(dir=probe, prefix=".nfsac-probe-"))
    except OSError as err:
        raise ConfigError("out", f"cannot write to {folder!r} ({probe!r}: {err.strerror or err})") from None


def _device_memory_bytes() -> Optional[int]:
    dev = jax.local_devices()[0]  # one of this process's own (the first global one may be another's)
    try:
        stats = dev.memory_stats()
        if stats and "bytes_limit" in stats:
            return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    except Exception:  # CPU devices may not report memory
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        return None


def check_memory(cfg: Config, obs_size: int, act_size: int, devices: int = 1) -> None:
    need = replay_bytes(cfg, obs_size, act_size) // devices  # each device holds its agents' replays
    have = _device_memory_bytes()
    # The donated training state is held once, but XLA may keep one more copy around an update.
    if have is not None and 2 * need > have:
        raise ConfigError("buffer_size", f"replay of {sweep_lib.num_agents(cfg) // devices} agents x {cfg.buffer_size} "
                          f"transitions per device needs "
                          f"~{need / 2**30:.2f} GiB (x2 with the working copy) but the device has "
                          f"{have / 2**30:.2f} GiB free; lower --buffer-size or --seeds")


def resume_config(out: str, overrides: dict) -> Optional[tuple[Config, tuple]]:
    """The config a run folder was trained with, with `overrides` (None values ignored) on top, and
    its structural grid: from its config.json (grid ()), or a structural sweep's sweep.json (the
    shared config and the grid; () where `overrides` gives a sweep, which then replaces the saved
    one); None where the folder holds neither. What `--out DIR --resume` without a preset continues
    (prepare_out then compares it with the checkpoint's)."""
    from nfsac_jax import structural

    plan = structural.is_sweep(out)
    path = os.path.join(out, structural.PLAN if plan else "config.json")
    if not os.path.isfile(path):
        return None
    try:
        with open(path) as f:
            saved = json.load(f)
        config, grid = (saved["config"], structural.normalise(saved["structural"])) if plan else (saved, ())
        given = {k: v for k, v in overrides.items() if v is not None}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise ConfigError("resume", f"{path} is not a readable run config ({type(err).__name__}: {err}); "
                          f"give the run's preset and flags again") from None
    return Config.from_dict({**config, **given}), (() if "sweep" in given else grid)


def prepare_out(cfg: Config, resume: bool, overwrite: bool) -> Optional[dict]:
    """Check the output folder before anything compiles. Returns the checkpoint meta on resume."""
    out = cfg.out
    if out is None:
        if resume:
            raise ConfigError("resume", "needs --out (the run folder to continue)")
        return None
    _check_writable(out)
    exists = os.path.isdir(out) and bool(os.listdir(out))
    if os.path.exists(out) and not os.path.isdir(out):
        raise ConfigError("out", f"{out!r} exists and is not a folder")
    if resume:
        if not exists:
            raise ConfigError("resume", f"no run to resume in {out!r} (missing or empty)")
        try:
            _, meta = ckpt.restore_meta(os.path.join(out, "checkpoints"))
        except ckpt.CheckpointError as err:
            raise ConfigError("resume", str(err)) from None
        diff = config_difference(meta["config"], cfg)
        if diff:
            raise ConfigError("resume", f"config differs from the checkpoint's: {diff}")
        if cfg.steps < meta["env_steps"]:
            raise ConfigError("steps", f"must be >= the checkpoint's {meta['env_steps']} steps to resume, got {cfg.steps}")
        return meta
    if exists and not overwrite:
        raise ConfigError("out", f"{out!r} exists and is not empty; pass --resume to continue it or --overwrite to replace it")
    return None


# ---------------------------------------------------------------- progress
class Progress:
    def __init__(self, total: int, stream=None, enabled: bool = True):
        self.total, self.stream, self.enabled = total, stream or sys.stdout, enabled
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()

    def update(self, steps: int, ret_mean: float, ret_std: float, wall: float, extra: str = ""):
        if not self.enabled:
            return
        frac = steps / max(self.total, 1)
        text = f"{steps:>9d}/{self.total} steps  eval {ret_mean:9.2f} +- {ret_std:7.2f}  {wall:7.1f}s {extra}"
        if self.tty:
            bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
            self.stream.write(f"\r[{bar}] {100 * frac:5.1f}% {text}")
            if steps >= self.total:
                self.stream.write("\n")
        else:
            self.stream.write(text.rstrip() + "\n")
        self.stream.flush()


# ---------------------------------------------------------------- summary
def summarize(rows: list, seeds: int, wall_s: float) -> dict:
    """Best and final evaluation returns over the seeds of `rows` (one setting's rows)."""
    per_seed_max, per_seed_final = [], []
    for s in range(seeds):
        # in evaluation order (eval_mode overlap reports some evaluations late: the final ones last)
        returns = [r["eval_return"] for r in rows if int(r["seed"]) == s and r["eval_return"] != ""]
        per_seed_max.append(max(returns) if returns else float("nan"))
        per_seed_final.append(returns[-1] if returns else float("nan"))
    return {
        "per_seed_max_eval_return": per_seed_max,
        "max_eval_return_mean": float(np.mean(per_seed_max)),
        "max_eval_return_std": float(np.std(per_seed_max)),
        "per_seed_final_eval_return": per_seed_final,
        "final_eval_return_mean": float(np.mean(per_seed_final)),
        "final_eval_return_std": float(np.std(per_seed_final)),
        "env_steps": max((r["env_steps"] for r in rows), default=0),
        "wall_s": wall_s,
    }


def summarize_sweep(rows: list, cfg: Config, wall_s: float) -> dict:
    """summary.json of a sweep: no mean over settings; "settings": one summary per grid point
    (its swept values under "hparams"), in agent order; env_steps and wall_s of the whole run."""
    settings = []
    for point in sweep_lib.points(cfg):
        key = tuple(float(v) for v in point.values())
        own = [r for r in rows if sweep_lib.setting_of_row(r, cfg) == key]
        s = summarize(own, cfg.seeds, wall_s)
        settings.append({"hparams": point, **{k: v for k, v in s.items() if k != "wall_s"}})
    return {"swept": [name for name, _ in cfg.sweep], "seeds": cfg.seeds, "settings": settings,
            "env_steps": max((r["env_steps"] for r in rows), default=0), "wall_s": wall_s}


def _agent_fields(cfg: Config) -> list:
    """Per agent (setting * seeds + seed): (seed, {swept field: value}, label)."""
    out = []
    for point in sweep_lib.points(cfg):
        for s in range(cfg.seeds):
            out.append((s, point, sweep_lib.label(point)))
    return out


def rows_from_metrics(m: dict, cfg: Config, wall_s: float, agents=None) -> list:
    """One row per agent; `agents` (`_agent_fields`) adds the swept columns, None: a plain run.
    Cells with no value are empty: `v_loss` without a V critic, `alpha` and `entropy` of TD3 (a
    deterministic actor has neither; its program returns placeholder zeros), the training metrics of
    a segment without an update, `train_return` of a segment in which no training episode ended."""
    unused = () if cfg.critic == "v" else ("v_loss",)
    if cfg.algo == "td3":
        unused += ("alpha", "entropy")
    rows = []
    for a in range(len(agents) if agents else cfg.seeds):
        seed, point = (agents[a][0], sweep_lib.row_point(agents[a][1])) if agents else (a, {})
        s = a
        row = {**point, "seed": seed, "env_steps": int(m["env_steps"][s]), "updates": int(m["updates"][s]),
               "wall_s": round(wall_s, 3)}
        # training metrics are means over the segment's updates: none before the replay holds a batch
        idle = "update_iters" in m and float(m["update_iters"][s]) == 0
        for name in ("eval_return", "eval_return_std", "train_return", *METRICS):
            row[name] = "" if name in unused or (idle and name in METRICS) else float(m[name][s])
        if "train_episodes" in m and int(m["train_episodes"][s]) == 0:
            row["train_return"] = ""  # no training episode ended in this segment: no mean, not 0
        row["eval_env_steps"] = int(m["eval_env_steps"][s])
        if row["eval_env_steps"] < 0:  # eval_mode overlap: no evaluation finished in this segment
            row["eval_return"] = row["eval_return_std"] = row["eval_env_steps"] = ""
        kl = float(m["kl_to_gaussian"][s])
        row["kl_to_gaussian"] = kl if math.isfinite(kl) else ""  # empty where not computed
        rows.append(row)
    return rows


def _drained_rows(drain, state, agents: list, wall_s: float, last_ckpt: Optional[str]) -> list:
    """Rows of the evaluations in flight at the end of a run (eval_mode overlap), finished by
    `drain` (the jitted, agent-vmapped `Program.drain`); oldest first. Training metrics are empty
    in these rows."""
    means, stds, started = sharding.gather(drain(state))
    steps, updates = sharding.gather((state.env_steps, state.updates))
    rows = []
    for c in range(started.shape[1]):
        for s in range(len(agents)):
            seed, point, label = agents[s]
            if started[s, c] < 0:
                continue
            if not math.isfinite(float(means[s, c])):
                raise NonFiniteError("eval_return", seed, int(started[s, c]), last_ckpt, label)
            row = {name: "" for name in CSV_COLUMNS}
            row.update(sweep_lib.row_point(point))
            row.update(seed=seed, env_steps=int(steps[s]), updates=int(updates[s]), wall_s=round(wall_s, 3),
                       eval_return=float(means[s, c]), eval_return_std=float(stds[s, c]),
                       eval_env_steps=int(started[s, c]))
            rows.append(row)
    return rows


def first_nonfinite(m: dict) -> Optional[tuple[str, int, int]]:
    """(quantity, agent, env_step) of the first non-finite quantity of this segment, if any."""
    nf = np.asarray(m["nonfinite"])  # [S, W]
    found = []
    for s in range(nf.shape[0]):
        for w, name in enumerate(WATCHED):
            if nf[s, w] >= 0:
                found.append((int(nf[s, w]), s, name))
    if found:
        step, seed, name = min(found)
        return name, seed, step
    for s in range(nf.shape[0]):
        if not bool(m["params_finite"][s]):
            return "parameters", s, int(m["env_steps"][s])
        if int(m["eval_env_steps"][s]) >= 0 and not math.isfinite(float(m["eval_return"][s])):
            return "eval_return", s, int(m["env_steps"][s])
    return None


# ---------------------------------------------------------------- the compiled programs
@dataclass
class Compiled:
    """One config's program and its jitted, agent-vmapped entry points (placed by `layout`)."""
    program: Program
    layout: sharding.Layout
    init: Any
    segment: Any
    drain: Any


# Fields only the host loop reads (how long, where to, how often to checkpoint, which seeds' keys it
# passes in): runs that differ in these alone trace and compile the same programs.
HOST_LOOP_FIELDS = ("steps", "out", "checkpoint_every", "keep", "devices", "first_seed")
_COMPILED: "collections.OrderedDict[tuple, Compiled]" = collections.OrderedDict()
_COMPILED_KEEP = 4  # programs kept (an MJX program holds its executables: tens of MB)


def compiled(cfg: Config, n_devices: int) -> Compiled:
    """The programs of `cfg` on `n_devices`, built once per process: a resumed or repeated run in
    the same process (a notebook, `run` then `run(..., resume=True)`, a test suite) reuses the
    jitted functions, so nothing is traced or compiled again (across processes, XLA's persistent
    cache saves the compile, not the trace). Keyed by every field but HOST_LOOP_FIELDS."""
    d = cfg.to_dict()
    key = (json.dumps({k: v for k, v in d.items() if k not in HOST_LOOP_FIELDS}, sort_keys=True),
           n_devices, jax.process_count())
    hit = _COMPILED.get(key)
    if hit is not None:
        _COMPILED.move_to_end(key)
        hit.program.cfg = cfg  # equal in every field the programs read
        return hit
    program = Program(cfg)  # builds the environment (cheap; MJX models compile later, in jit)
    layout = sharding.Layout(n_devices)
    c = Compiled(program, layout,
                 init=layout.jit(jax.vmap(program.init)),
                 segment=layout.jit(jax.vmap(program.segment, in_axes=(0, None, 0)), replicated=(1,), donate=(0,)),
                 drain=layout.jit(jax.vmap(program.drain)))
    _COMPILED[key] = c
    while len(_COMPILED) > _COMPILED_KEEP:
        _COMPILED.popitem(last=False)
    return c


def forget_compiled() -> None:
    """Drop the programs `compiled` keeps (their memory; the next run traces again)."""
    _COMPILED.clear()


# ---------------------------------------------------------------- the run
def run(cfg: Config, resume: bool = False, overwrite: bool = False, progress: bool = True, stream=None,
        tensorboard: bool = False) -> Result:
    sharding.barrier("run-start")  # several processes: the checks below read orbax, whose managers may run collectives
    cfg = validate(cfg)
    agents = _agent_fields(cfg)
    n_devices = sharding.resolve_devices(cfg.devices, len(agents))
    meta = prepare_out(cfg, resume, overwrite)
    c = compiled(cfg, n_devices)
    program, layout, init, segment = c.program, c.layout, c.init, c.segment
    check_memory(cfg, program.obs_size, program.act_size, n_devices)
    jax.config.update("jax_default_matmul_precision", cfg.matmul_precision)
    swept = sweep_lib.columns(cfg)

    out = cfg.out
    mngr = None
    # With several processes (jax.distributed) process 0 writes the files, all of them checkpoint.
    primary = sharding.is_primary()
    if out is not None:
        sharding.barrier("run-checked")  # every process has checked the folder before any writes
        if primary:
            if overwrite and not resume and os.path.isdir(out):
                shutil.rmtree(out)
            os.makedirs(out, exist_ok=True)
            atomic_write(os.path.join(out, "config.json"), json.dumps(cfg.to_dict(), indent=2))
        sharding.barrier("run-prepared")
        mngr = ckpt.manager(os.path.join(out, "checkpoints"), cfg.keep)  # None for keep 0

    # Every agent (setting x seed) gets its seed's key and, in a sweep, its setting's hyperparameters
    # as traced inputs, sharded over the devices. A plain run keeps them compile-time constants: the
    # program of before sweeps, bit for bit (traced values give the same training up to float
    # rounding in XLA's fusions: tests/test_sweep.py).
    keys = layout.put(sweep_lib.agent_keys(cfg))
    hparams = layout.put(sweep_lib.agent_hparams(program, cfg)) if swept else None

    rows: list = []
    wall_before = 0.0
    if meta is not None:
        template = layout.abstract(init.eval_shape(keys, hparams))  # jit's own: no new trace
        sharding.barrier("restore")
        try:
            state, meta = ckpt.restore(os.path.join(out, "checkpoints"), template)
        except ckpt.CheckpointError as err:
            raise ConfigError("resume", str(err)) from None
        state = layout.put(state)
        rows, wall_before = meta["rows"], float(meta["wall_s"])
    else:
        state = init(keys, hparams)

    t0 = time.perf_counter()
    wall = lambda: wall_before + time.perf_counter() - t0
    done_steps = rows[-1]["env_steps"] if rows else 0
    bar = Progress(cfg.steps, stream, progress and primary)
    last_ckpt = None
    if mngr is not None and mngr.latest_step() is not None:
        last_ckpt = os.path.join(out, "checkpoints", str(mngr.latest_step()))
    ckpt_every = cfg.checkpoint_every or cfg.eval_every

    while done_steps < cfg.steps:
        analyse = layout.put_replicated(program.analyse_now(done_steps + cfg.eval_every))
        state, m = segment(state, analyse, hparams)
        m = sharding.gather(m)  # the only host sync: once per segment
        bad = first_nonfinite(m)
        if bad is not None:
            seed, _, label = agents[bad[1]]
            raise NonFiniteError(bad[0], seed, bad[2], last_ckpt, label)
        done_steps = int(m["env_steps"][0])
        rows.extend(rows_from_metrics(m, cfg, wall(), agents if swept else None))
        returns = np.asarray(m["eval_return"])
        bar.update(done_steps, float(returns.mean()), float(returns.std()), wall())
        if out is not None:
            if primary:
                atomic_write(os.path.join(out, "metrics.csv"), csv_text(rows, swept))
                if tensorboard:  # host side, from the CSV just written (nfsac_jax/tensorboard.py)
                    write_tensorboard(out)
            if done_steps % ckpt_every == 0 or done_steps >= cfg.steps:
                save_policy(out, state.params["policy"])
                sharding.barrier("save")
                if ckpt.save(mngr, done_steps, state, {
                        "config": cfg.to_dict(), "env_steps": done_steps, "rows": rows, "wall_s": wall()}):
                    last_ckpt = os.path.join(out, "checkpoints", str(done_steps))

    if cfg.eval_mode == "overlap":  # the evaluations still in flight, finished here
        rows.extend(_drained_rows(c.drain, state, agents, wall(), last_ckpt))
        if out is not None and primary:
            atomic_write(os.path.join(out, "metrics.csv"), csv_text(rows, swept))
            if tensorboard:  # host side, from the CSV just written (nfsac_jax/tensorboard.py)
                write_tensorboard(out)
    summary = summarize_sweep(rows, cfg, wall()) if swept else summarize(rows, cfg.seeds, wall())
    # several processes: every agent's policy on the host (each process sees only its own devices')
    policy = state.params["policy"] if jax.process_count() == 1 else sharding.gather(state.params["policy"])
    summary["policy_params"] = count_params(jax.tree_util.tree_map(lambda x: x[0], policy))
    # toy tasks: the per-seed measures of the sampled policy (goals reached per seed, pitfall
    # outcome shares), so a sweep can be ranked by them (nfsac table toy)
    if swept:  # per setting, each measured with its seeds' plain-run keys
        for point, fields in zip(summary["settings"], toy_metrics.summary_fields(
                program, policy, cfg.env, seeds=cfg.seeds, first_seed=cfg.first_seed)):
            point.update(fields)
    else:
        summary.update(toy_metrics.summary_fields(program, policy, cfg.env, first_seed=cfg.first_seed))
    if out is not None:
        if primary:
            atomic_write(os.path.join(out, "summary.json"), json.dumps(summary, indent=2))
        sharding.barrier("close")
        ckpt.close(mngr)
    return Result(cfg, rows, summary, state, program, out)


def save_policy(out: str, policy_params) -> None:
    """policy.msgpack of every agent; with several processes every one gathers, process 0 writes."""
    host = sharding.gather(policy_params)
    if sharding.is_primary():
        atomic_write(os.path.join(out, "policy.msgpack"), serialization.to_bytes(host))


# ---------------------------------------------------------------- loading a trained agent
class Agent:
    """A trained policy of one seed. `act(obs, key, deterministic=False)` -> action in [-1, 1].

    Bad input (an observation of the wrong size or dtype, a batch of keys, a non-bool flag) raises
    a one-line ValueError naming the argument, before anything compiles."""

    def __init__(self, program: Program, params):
        self.program, self.params, self.policy = program, params, program.policy
        self.obs_size = int(program.obs_size)
        self._act = jax.jit(self.policy.act, static_argnums=3)
        # (params, key, n, deterministic) -> episodes: compiled once per (n, mode), or a host task's
        # on host envs
        self._rollout = (self._host_rollout if host_envs.is_host(program.cfg.env)
                         else jax.jit(program.rollout, static_argnums=(2, 3)))

    def act(self, obs, key=None, deterministic: bool = False):
        """obs [..., obs_size] (floats, or ints converted to float32) -> actions [..., act_size]."""
        deterministic = _checks.check_bool(deterministic, "deterministic")
        if key is None:
            if not deterministic:
                raise ValueError("key: a PRNG key is needed unless deterministic=True")
            key = jax.random.PRNGKey(0)
        else:
            _checks.check_key(key)
        _checks.check_numeric(obs, "obs")
        shape = tuple(np.shape(obs))
        if len(shape) < 1 or shape[-1] != self.obs_size:
            raise ValueError(f"obs: expected shape [..., {self.obs_size}] (this run's observation size), "
                             f"got {list(shape)}")
        return self._act(self.params, jnp.asarray(obs, jnp.float32), key, deterministic)

    def rollout(self, key, n: int, deterministic: bool = False):
        """n episodes: obs [n, T+1, o], alive [n, T+1], rewards [n, T] (numpy). A host task's
        episodes run on n fresh host environments, reset with seeds drawn from `key`."""
        _checks.check_key(key)
        n = _checks.check_int(n, "n", 1)
        deterministic = _checks.check_bool(deterministic, "deterministic")
        return jax.device_get(self._rollout(self.params, key, n, deterministic))

    def _host_rollout(self, params, key, n: int, deterministic: bool):
        """n episodes on fresh host envs (envs/host.rollout), reset with seeds drawn from `key`."""
        cfg = self.program.cfg
        k_reset, k_act = jax.random.split(key)
        seeds = np.asarray(jax.random.randint(k_reset, (n,), 0, 2**31 - 1))
        keys = jax.random.split(k_act, self.program.eval_env.episode_length)
        return host_envs.rollout(cfg.env, cfg.episode_length, lambda obs, k: self._act(params, obs, k, deterministic),
                                 seeds, keys)


_NOT_A_RUN = "not a run folder (nfsac_jax.train(..., out=...) writes config.json and policy.msgpack)"


def run_config(run_dir) -> Config:
    """The config of a run folder; FileNotFoundError / ValueError naming run_dir when it is not one."""
    if isinstance(run_dir, bool) or not isinstance(run_dir, (str, os.PathLike)):
        raise ValueError(f"run_dir: expected the path of a run folder (str or os.PathLike), got "
                         f"{_checks.describe(run_dir)}")
    run_dir = os.fspath(run_dir)
    if not os.path.exists(run_dir):
        raise FileNotFoundError(f"run_dir: {run_dir!r} does not exist")
    if not os.path.isdir(run_dir):
        raise FileNotFoundError(f"run_dir: {run_dir!r} is a file, {_NOT_A_RUN}")
    for name in ("config.json", "policy.msgpack"):
        if not os.path.isfile(os.path.join(run_dir, name)):
            from nfsac_jax.structural import hint

            raise FileNotFoundError(f"run_dir: {run_dir!r} has no {name}: {_NOT_A_RUN}{hint(run_dir)}")
    try:
        with open(os.path.join(run_dir, "config.json")) as f:
            saved = json.load(f)
        if not isinstance(saved, dict):
            raise ValueError(f"a JSON {type(saved).__name__}, not an object")
        cfg = validate(Config.from_dict(saved))
    except (ValueError, TypeError) as err:  # JSONDecodeError and ConfigError are ValueErrors
        raise ValueError(f"run_dir: {run_dir!r} has a config.json that is not a run config "
                         f"({str(err).splitlines()[0] if str(err) else type(err).__name__})") from None
    return cfg


def load_all(run_dir: str):
    """(Program, policy parameters of every seed, leaves with a leading seed axis) of a run folder."""
    cfg = run_config(run_dir)
    # a host task's policy is built from the task's sizes (Agent.rollout steps host envs, envs/host.py)
    program = Program(cfg, env=host_envs.spec(cfg.env, cfg.episode_length) if host_envs.is_host(cfg.env) else None)
    # shapes only (eval_shape: traced, never run): run eagerly under vmap the init took seconds
    template = jax.eval_shape(jax.vmap(lambda k: program.policy.init(k, program.obs_size)), sweep_lib.agent_keys(cfg))
    with open(os.path.join(os.fspath(run_dir), "policy.msgpack"), "rb") as f:
        data = f.read()
    mismatch = None
    try:
        params = serialization.from_bytes(template, data)
        t_leaves, t_def = jax.tree_util.tree_flatten(template)
        p_leaves, p_def = jax.tree_util.tree_flatten(params)
        if t_def != p_def:
            mismatch = "another parameter layout"
        else:
            mismatch = next((f"shape {list(np.shape(p))} where the config gives {list(np.shape(t))}"
                             for t, p in zip(t_leaves, p_leaves) if np.shape(t) != np.shape(p)), None)
    except Exception as err:  # msgpack raises several kinds for damaged or mismatched files
        mismatch = f"damaged or from another run: {type(err).__name__}"
    if mismatch:
        raise ValueError(f"run_dir: {os.fspath(run_dir)!r} has a policy.msgpack that does not match its "
                         f"config.json ({mismatch})")
    return program, jax.tree_util.tree_map(jnp.asarray, params)


def load(run_dir: str, seed: int = 0, setting: int = 0) -> Agent:
    """The policy of `seed` (of sweep setting number `setting`, in the order of summary.json's
    "settings"; 0 for a plain run)."""
    cfg = run_config(run_dir)  # cheap checks first: no policy is built for a bad run_dir or seed
    try:
        seed = _checks.check_int(seed, "seed", 0, cfg.seeds - 1)
    except ValueError as err:
        raise ValueError(f"{err} (this run trained {cfg.seeds} seed{'s' if cfg.seeds != 1 else ''})") from None
    settings = sweep_lib.num_settings(cfg)
    try:
        setting = _checks.check_int(setting, "setting", 0, settings - 1)
    except ValueError as err:
        raise ValueError(f"{err} (this run trained {settings} sweep setting{'s' if settings != 1 else ''})") from None
    program, params = load_all(run_dir)
    return Agent(program, jax.tree_util.tree_map(lambda x: x[setting * cfg.seeds + seed], params))
