"""Run configuration: one typed dataclass, presets, and validation with one-line errors.

Resolution order: `Config` defaults < the preset (the task's default preset when none is named)
< explicit overrides (CLI flags or keyword arguments). `validate` checks everything that can be
checked without compiling anything and raises `ConfigError(field, message)`.
"""
from __future__ import annotations

import dataclasses
import importlib
import math
import pkgutil
from dataclasses import dataclass, fields
from typing import Any, Optional

POLICIES = ("gaussian", "radial", "planar", "iaf")
BASES = ("conditional", "average")
CRITICS = ("q", "v")
ALGOS = ("sac", "td3")
PRECISIONS = ("default", "high", "highest")
EVAL_MODES = ("end", "overlap")
OPTIMIZER_LAYOUTS = ("per_leaf", "flat")
TRAIN_RESETS = ("fresh", "segment")
HOST_SCHEDULES = ("serial", "overlap")


class ConfigError(ValueError):
    """A bad configuration value. `str(err)` is the one-line message: 'field: what is allowed'."""

    def __init__(self, field_name: str, message: str):
        self.field = field_name
        super().__init__(f"{field_name}: {message}")


@dataclass(frozen=True)
class Config:
    # what to train
    env: str = "four_goals"
    preset: Optional[str] = None
    algo: str = "sac"                    # sac | td3
    policy: str = "radial"               # gaussian (flows = 0) | radial | planar | iaf
    flows: int = 4                       # number of flow layers (ignored, resolved to 0, for gaussian)
    base: str = "conditional"            # conditional: sigma(s) from the network; average: free vector
    hidden: tuple = (256,)               # policy state-embedding MLP
    critic_hidden: tuple = (256, 256)    # Q and V networks
    critic: str = "q"                    # q: twin Q + target Q (public SAC-NF code); v: paper's V + target V
    # how much
    seeds: int = 5
    seed: int = 0
    first_seed: int = 0                  # seed i trains as seed first_seed + i of a larger run (nfsac merge)
    steps: int = 1_000_000               # environment steps per seed
    num_envs: int = 1                    # environments stepped per iteration, per seed
    updates_per_iter: int = 1            # gradient updates per iteration (UTD = this / num_envs)
    batch_size: int = 256
    buffer_size: int = 1_000_000         # replay capacity per seed (transitions)
    start_steps: int = 10_000            # uniform random actions for the first env steps
    episode_length: Optional[int] = None # None: the task's own
    # optimisation
    lr: float = 3e-4                     # default for every group below left as None
    lr_q: Optional[float] = None
    lr_v: Optional[float] = None
    lr_theta: Optional[float] = None     # base policy (embedding, mean, scale)
    lr_phi: Optional[float] = None       # flow layers
    lr_alpha: Optional[float] = None     # temperature (autotune only; 0 holds alpha at its initial value)
    flow_weight_decay: float = 0.0       # L2 on flow parameters only ("reg_nf" in the public code)
    alpha: float = 0.05                  # fixed temperature (initial value when autotune)
    autotune: bool = False               # learn alpha towards target entropy
    target_entropy: Optional[float] = None  # None: -|A|
    gamma: float = 0.99
    tau: float = 0.005
    reward_scale: float = 1.0
    # TD3 (algo = td3)
    td3_policy_delay: int = 2
    td3_target_noise: float = 0.2
    td3_noise_clip: float = 0.5
    td3_explore_noise: float = 0.1
    # evaluation, outputs
    eval_every: int = 10_000             # environment steps between evaluations (one compiled segment)
    eval_episodes: int = 10
    # end: evaluate the policy after each segment, stepping only the evaluation episodes (up to
    # episode_length sequential steps). overlap: the evaluation episodes of the policy at each
    # segment's end step together with the next segments' training environments, in the same
    # batched environment step, and report when they finish (a few segments later; the rest at the
    # end of the run). Same episodes and policies, reported later; on a GPU, where one batched MJX
    # step costs the same for 128 or 256 environments, the evaluation then costs almost nothing.
    eval_mode: str = "end"
    checkpoint_every: int = 0            # environment steps; 0: at every evaluation
    analysis_every: int = 100_000        # KL-to-Gaussian metric at the evaluation crossing each multiple; 0: off; SAC only (TD3's column stays empty)
    analysis_states: int = 1000          # states (from the replay) for that KL
    analysis_samples: int = 500          # Monte Carlo samples per state
    keep: int = 2                        # checkpoints kept; 0: none written (the run cannot resume)
    matmul_precision: str = "highest"    # TF32 can hurt RL stability; the gpu protocol sets "default"
    # per_leaf: Adam leaf by leaf. flat: each group's Adam on one vector of its leaves (optax.flatten):
    # the same updates (up to float rounding) in fewer compiled kernels, for the latency-bound GPU update; on the 2-core CPU
    # no faster (docs/BENCHMARKS.md) and not measured on a GPU yet, so not the default.
    optimizer_layout: str = "per_leaf"
    # fresh: a training env that finishes restarts from a new reset, which under vmap means one reset
    # of every env at every step (an MJX forward pass: +20% per hopper step, 128 envs, 2-core CPU,
    # 2026-12-14; README). segment: each env restarts from a start cached per env and redrawn once at
    # the start of each segment (envs.AutoReset starts="cached"): no reset per step, but the episodes
    # an env finishes within one segment all restart from the same start. Evaluation is unchanged.
    train_resets: str = "fresh"
    # host tasks only (nfsac_jax/host_runner.py). serial: each step's updates run before the next
    # actions are drawn (the paper's order; a step is one device round trip after the host's work).
    # overlap: the next actions come from the policy before the step's updates, which then run on
    # the device while the host steps the environments (acting one update late).
    host_schedule: str = "serial"
    # host tasks only: 0 steps the training environments here, one after another; N > 0 splits them
    # in N + 1 shares, one stepped here and one in each of N worker processes, all at once
    # (nfsac_jax/host_workers.py; the same results; each process polls a core while it waits: for a
    # machine with cores to spare, e.g. a GPU's host)
    host_workers: int = 0
    # hyperparameter sweep in one program (nfsac_jax/sweep.py): ((field, (values...)), ...); the grid
    # of their product x seeds trains as one vmapped agent axis. (): a plain run.
    sweep: tuple = ()
    # devices the agent axis (seeds x settings) is sharded over (nfsac_jax/sharding.py); None: all
    devices: Optional[int] = None
    out: Optional[str] = None

    # ---- derived quantities (not fields) ----
    @property
    def num_flows(self) -> int:
        return 0 if self.policy == "gaussian" else self.flows

    @property
    def flow_kinds(self) -> tuple:
        return (self.policy,) * self.num_flows

    @property
    def iters_per_segment(self) -> int:
        return self.eval_every // self.num_envs

    @property
    def num_segments(self) -> int:
        return self.steps // self.eval_every

    def lr_of(self, group: str) -> float:
        value = getattr(self, f"lr_{group}")
        return self.lr if value is None else value

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["hidden"] = list(self.hidden)
        d["critic_hidden"] = list(self.critic_hidden)
        d["sweep"] = {name: list(values) for name, values in self.sweep}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Config":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(unknown[0], f"unknown config field; known fields: {', '.join(sorted(known))}")
        d = dict(d)
        for name in ("hidden", "critic_hidden"):
            if name in d and d[name] is not None:
                d[name] = tuple(int(v) for v in d[name])
        if "sweep" in d:
            from nfsac_jax.sweep import normalise

            d["sweep"] = normalise(d["sweep"])
        return cls(**d)


# Fields that may differ between a checkpoint and a resumed run (devices and host_workers change
# where the work runs, checkpoint_every and keep how often it is saved, not its results).
RESUMABLE_FIELDS = ("steps", "out", "devices", "host_workers", "checkpoint_every", "keep")
# Fields that may differ between two runs of the same training (the run's name and folder, and where
# the work ran: a sharded run equals the one-device run up to float reduction order; how often it
# was checkpointed).
SAME_TRAINING_IGNORES = ("preset", "out", "devices", "host_workers", "checkpoint_every", "keep")


def config_difference(saved: dict, cfg: Config, ignore=RESUMABLE_FIELDS,
                      labels=("checkpoint", "this run")) -> Optional[str]:
    """None if the config dict `saved` (a run's config.json, a checkpoint's) is `cfg` in every field
    but those of `ignore`; else the first field that differs, as 'name: checkpoint has X, this run has Y'
    (`labels` name the two).
    A field newer than `saved` counts as its default (a new field's default keeps the old behaviour)."""
    current = cfg.to_dict()
    defaults = Config().to_dict()
    for name, value in current.items():
        if name in ignore:
            continue
        old = saved.get(name, defaults[name])
        if isinstance(old, list):
            old = list(old)
        if isinstance(value, tuple):
            value = list(value)
        if old != value:
            return f"{name}: {labels[0]} has {old!r}, {labels[1]} has {value!r}"
    return None


# ---------------------------------------------------------------- presets
def _preset_modules():
    import experiments

    for info in pkgutil.iter_modules(experiments.__path__):
        yield importlib.import_module(f"experiments.{info.name}")


def presets() -> dict[str, dict]:
    """All presets, by name, from the modules of `experiments/`."""
    out: dict[str, dict] = {}
    for module in _preset_modules():
        for name, values in getattr(module, "PRESETS", {}).items():
            if name in out:
                raise RuntimeError(f"preset {name!r} defined twice (in {module.__name__})")
            out[name] = dict(values)
    return out


def default_presets() -> dict[str, str]:
    """Task name -> the preset used when `--preset` is not given."""
    out: dict[str, str] = {}
    for module in _preset_modules():
        out.update(getattr(module, "DEFAULT_PRESETS", {}))
    return out


def resolve(preset: Optional[str] = None, **overrides: Any) -> Config:
    """Config defaults < preset (or the env's default preset) < overrides (None values ignored)."""
    overrides = {k: v for k, v in overrides.items() if v is not None}
    all_presets = presets()
    values: dict[str, Any] = {}
    if preset is None:
        env = overrides.get("env", Config.env)
        preset = default_presets().get(env)
    if preset is not None:
        if preset not in all_presets:
            raise ConfigError("preset", f"unknown preset {preset!r}; known presets: {', '.join(sorted(all_presets))}")
        values.update(all_presets[preset])
        values["preset"] = preset
    values.update(overrides)
    cfg = Config.from_dict(values)  # (a sweep given as a dict becomes (field, values) pairs)
    if cfg.policy == "gaussian" and cfg.flows != 0:
        cfg = dataclasses.replace(cfg, flows=0)
    return cfg


# ---------------------------------------------------------------- validation
def _choice(name, value, allowed):
    if value not in allowed:
        raise ConfigError(name, f"got {value!r}; allowed: {', '.join(allowed)}")


def _int_at_least(name, value, low):
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ConfigError(name, f"must be an integer >= {low}, got {value!r}")


def _positive_float(name, value, allow_zero=False):
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value >= 0 if allow_zero else value > 0)
    if not ok:
        what = "a finite number >= 0" if allow_zero else "a finite number > 0"
        raise ConfigError(name, f"must be {what}, got {value!r}")


def validate(cfg: Config) -> Config:
    """Check every field; raise ConfigError naming the first bad one. Cheap: compiles nothing."""
    import envs

    if envs.host.is_host(cfg.env):  # host-stepped gymnasium tasks (nfsac_jax/host_runner.py)
        try:
            envs.host.check_name(cfg.env)
        except ValueError as err:
            raise ConfigError("env", str(err)) from None
        if cfg.eval_mode != "end" or cfg.train_resets != "fresh":
            raise ConfigError("eval_mode" if cfg.eval_mode != "end" else "train_resets",
                              "host tasks (gym:, pybullet:) support eval_mode end and train_resets fresh only")
        if cfg.sweep:  # the host runner steps one list of environments per seed, no setting axis
            raise ConfigError("sweep", "host tasks (gym:, pybullet:) train one setting per run; allowed: no sweep")
        if cfg.devices not in (None, 1):
            raise ConfigError("devices", f"host tasks (gym:, pybullet:) run on one device; allowed: 1, got {cfg.devices!r}")
    elif cfg.env not in envs.names():
        raise ConfigError("env", f"unknown task {cfg.env!r}; allowed: {', '.join(envs.names())}, "
                          f"or a host task with a prefix {', '.join(envs.host.PREFIXES)} (e.g. gym:Hopper-v5)")
    _choice("algo", cfg.algo, ALGOS)
    _choice("policy", cfg.policy, POLICIES)
    _choice("base", cfg.base, BASES)
    _choice("critic", cfg.critic, CRITICS)
    _choice("matmul_precision", cfg.matmul_precision, PRECISIONS)
    _choice("eval_mode", cfg.eval_mode, EVAL_MODES)
    _choice("optimizer_layout", cfg.optimizer_layout, OPTIMIZER_LAYOUTS)
    _choice("train_resets", cfg.train_resets, TRAIN_RESETS)
    _choice("host_schedule", cfg.host_schedule, HOST_SCHEDULES)
    if cfg.host_schedule != "serial" and not envs.host.is_host(cfg.env):
        raise ConfigError("host_schedule", f"only host tasks (gym:, pybullet:) schedule their updates; allowed for "
                          f"{cfg.env!r}: serial, got {cfg.host_schedule!r}")
    _int_at_least("flows", cfg.flows, 0)
    if cfg.policy != "gaussian" and cfg.flows < 1:
        raise ConfigError("flows", f"policy {cfg.policy} needs flows >= 1 (use --policy gaussian for none)")
    if cfg.algo == "td3" and cfg.policy != "gaussian":
        raise ConfigError("policy", "td3 uses a deterministic policy: allowed with td3: gaussian")
    if cfg.algo == "td3" and cfg.critic != "q":
        raise ConfigError("critic", "td3 uses twin Q critics: allowed with td3: q")
    for name in ("hidden", "critic_hidden"):
        value = getattr(cfg, name)
        if not isinstance(value, tuple) or not all(isinstance(v, int) and v >= 1 for v in value):
            raise ConfigError(name, f"must be a list of layer widths >= 1, got {value!r}")
    if len(cfg.critic_hidden) < 1:
        raise ConfigError("critic_hidden", "needs at least one hidden layer")
    for name in ("seeds", "steps", "num_envs", "updates_per_iter", "batch_size", "buffer_size",
                 "eval_every", "eval_episodes", "td3_policy_delay"):
        _int_at_least(name, getattr(cfg, name), 1)
    _int_at_least("host_workers", cfg.host_workers, 0)
    if cfg.host_workers and not envs.host.is_host(cfg.env):
        raise ConfigError("host_workers", f"only host tasks (gym:, pybullet:) step their environments in workers; "
                          f"allowed for {cfg.env!r}: 0, got {cfg.host_workers!r}")
    if cfg.host_workers >= cfg.seeds * cfg.num_envs:
        raise ConfigError("host_workers", f"expected at most seeds x num_envs - 1 = {cfg.seeds * cfg.num_envs - 1} "
                          f"(this process steps a share too, each share one environment at least), got {cfg.host_workers}")
    _int_at_least("keep", cfg.keep, 0)  # 0: no checkpoints (a machine whose disk does not outlive the run)
    _int_at_least("analysis_states", cfg.analysis_states, 1)
    _int_at_least("analysis_samples", cfg.analysis_samples, 2)  # the KL standardises by each state's variance
    for name in ("seed", "first_seed", "start_steps", "checkpoint_every", "analysis_every"):
        _int_at_least(name, getattr(cfg, name), 0)
    if cfg.episode_length is not None:
        _int_at_least("episode_length", cfg.episode_length, 1)
    if cfg.batch_size > cfg.buffer_size:
        raise ConfigError("batch_size", f"must be <= buffer_size ({cfg.buffer_size}), got {cfg.batch_size}")
    if cfg.eval_every % cfg.num_envs:
        raise ConfigError("eval_every", f"must be a multiple of num_envs ({cfg.num_envs}), got {cfg.eval_every}")
    if cfg.steps % cfg.eval_every:
        raise ConfigError("steps", f"must be a multiple of eval_every ({cfg.eval_every}), got {cfg.steps}")
    if cfg.checkpoint_every % cfg.eval_every:
        raise ConfigError("checkpoint_every", f"must be 0 or a multiple of eval_every ({cfg.eval_every}), got {cfg.checkpoint_every}")
    for name in ("lr", "lr_q", "lr_v", "lr_theta", "lr_phi", "lr_alpha"):
        value = getattr(cfg, name)
        if value is not None:
            # lr_alpha 0 holds an autotuned alpha at its initial value: the fixed-temperature control
            # of an autotune sweep (`--autotune --sweep lr_alpha=0,3e-4`), in the same program
            _positive_float(name, value, allow_zero=name == "lr_alpha")
    _positive_float("alpha", cfg.alpha, allow_zero=not cfg.autotune)
    _positive_float("flow_weight_decay", cfg.flow_weight_decay, allow_zero=True)
    _positive_float("reward_scale", cfg.reward_scale)
    for name in ("td3_target_noise", "td3_noise_clip", "td3_explore_noise"):
        _positive_float(name, getattr(cfg, name), allow_zero=True)
    if not (0.0 <= cfg.gamma < 1.0):
        raise ConfigError("gamma", f"must be in [0, 1), got {cfg.gamma!r}")
    if not (0.0 < cfg.tau <= 1.0):
        raise ConfigError("tau", f"must be in (0, 1], got {cfg.tau!r}")
    if cfg.target_entropy is not None and not math.isfinite(cfg.target_entropy):
        raise ConfigError("target_entropy", f"must be finite, got {cfg.target_entropy!r}")
    if cfg.devices is not None:
        _int_at_least("devices", cfg.devices, 1)
    if not isinstance(cfg.sweep, tuple):
        raise ConfigError("sweep", f"expected (field, values) pairs, got {cfg.sweep!r}")
    if cfg.sweep:
        from nfsac_jax import sweep

        sweep.check(cfg)
    return cfg


def replay_bytes(cfg: Config, obs_size: int, act_size: int) -> int:
    """Bytes the replay buffers of all agents (seeds x sweep settings) take (float32 fields)."""
    per_transition = 4 * (2 * obs_size + act_size + 2)
    settings = math.prod(len(values) for _, values in cfg.sweep)
    return cfg.seeds * settings * cfg.buffer_size * per_transition
