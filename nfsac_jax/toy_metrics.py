"""Per-seed measures of the toy tasks: what one trained policy does, seed by seed.

Pooling the seeds of a run hides whether one policy is multimodal: five seeds that each settled on
one goal look, pooled, like an agent that visits all four (docs/TOY.md). Everything here is per seed.

four_goals: a goal is *reached* by a seed when at least `GOAL_MIN_SHARE` (5%) of its sampled
    episodes (100 by default) end within `GOAL_RADIUS` (0.25) of it; `goals_reached` counts them
    (0 to 4). The goals are 1 apart on the axes, so the 0.25 discs never overlap.
pitfall: each sampled episode gets exactly one outcome, in this order of precedence:
    "pit"       it entered the pit (the pit terminates the episode; without termination, any visit),
    "goal"      it entered the goal region (x <= goal_x_max) and never the pit,
    "strip"     neither, and its last position is in the local strip (x >= strip_x_min),
    "elsewhere" the rest (e.g. stopped in a corridor).
modes: the gap statistic's best k (k = 1..10, `analysis.gap_statistic`) over `MODE_SAMPLES` (1,000)
    actions sampled from pi(.|s) before tanh (the distribution the flows shape; a Gaussian policy is
    exactly Gaussian there, best k 1 up to the statistic's noise), at the start state and at the
    states the seed's deterministic policy visits after `WAY_STEPS[task]` steps ("on the way").

Reads trained parameters only; never trains. All seeds roll out in one vmapped, compiled call.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from nfsac_jax import analysis

GOAL_RADIUS = 0.25
GOAL_MIN_SHARE = 0.05
EPISODES = 100
MODE_SAMPLES = 1000
MODE_KS = tuple(range(1, 11))
# steps after the start at which the deterministic episode's state is probed: four_goals' goals are
# 5 steps away, so 1-3 are on the way; pitfall's safe path goes ~9 steps to a wall, then ~17 along it
WAY_STEPS = {"four_goals": (1, 2, 3), "pitfall": (3, 9, 17)}
PITFALL_OUTCOMES = ("goal", "pit", "strip", "elsewhere")
TASKS = ("four_goals", "pitfall")


# ---------------------------------------------------------------- pure counters (numpy, no policy)
def episode_ends(obs, alive) -> np.ndarray:
    """Last alive position of every episode: obs [..., T+1, >=2], alive [..., T+1] -> [..., 2]."""
    obs, alive = np.asarray(obs), np.asarray(alive, bool)
    last = np.maximum(alive.sum(-1) - 1, 0)
    return np.take_along_axis(obs[..., :2], last[..., None, None], axis=-2)[..., 0, :]


def goal_counts(ends, goals, radius: float = GOAL_RADIUS) -> np.ndarray:
    """Episodes ending within `radius` of each goal: ends [n, 2], goals [G, 2] -> int [G]."""
    ends, goals = np.asarray(ends, np.float64).reshape(-1, 2), np.asarray(goals, np.float64)
    near = np.linalg.norm(ends[:, None, :] - goals[None], axis=-1) <= radius
    return near.sum(0).astype(int)


def goals_reached(ends, goals, radius: float = GOAL_RADIUS, min_share: float = GOAL_MIN_SHARE) -> int:
    """Number of goals at which at least `min_share` of the episodes (ends [n, 2]) end."""
    n = len(np.asarray(ends).reshape(-1, 2))
    if n == 0:
        return 0
    return int((goal_counts(ends, goals, radius) >= min_share * n - 1e-9).sum())


def pitfall_outcome(positions, env) -> str:
    """The outcome of one episode, positions [T, 2] up to its last alive state (see module doc)."""
    pos = np.asarray(positions, np.float32).reshape(-1, 2)
    if len(pos) == 0:
        return "elsewhere"
    if np.asarray(env.in_pit(pos)).any():
        return "pit"
    if np.asarray(env.in_goal(pos)).any():
        return "goal"
    if bool(env.in_strip(pos[-1])):
        return "strip"
    return "elsewhere"


def pitfall_shares(episodes, env) -> dict:
    """Share of episodes (a list of [T_i, 2] arrays) with each outcome; the shares sum to 1."""
    outcomes = [pitfall_outcome(e, env) for e in episodes]
    n = max(len(outcomes), 1)
    return {o: outcomes.count(o) / n for o in PITFALL_OUTCOMES}


# ---------------------------------------------------------------- from trained parameters
def _n_seeds(params) -> int:
    return int(jax.tree_util.tree_leaves(params)[0].shape[0])


def _jitted(program, name: str, make):
    """The compiled function `name` of `program`, built once by make() and kept on the program (a
    program measured several times, e.g. a test's comparisons, compiles its rollouts once)."""
    own = program.__dict__.setdefault("_toy_metrics_jits", {})
    if name not in own:
        own[name] = make()
    return own[name]


def _seed_keys(params, key: int, seed_ids=None):
    """One key per agent: fold_in(PRNGKey(key), seed id); seed_ids default to 0..S-1. In a sweep the
    agent a = setting * seeds + seed gets its seed's id, i.e. the key of the plain run's seed."""
    ids = jnp.arange(_n_seeds(params)) if seed_ids is None else jnp.asarray(seed_ids)
    if ids.shape != (_n_seeds(params),):
        raise ValueError(f"seed_ids: expected one id per agent ({_n_seeds(params)}), got shape {list(ids.shape)}")
    return jax.vmap(lambda s: jax.random.fold_in(jax.random.PRNGKey(key), s))(ids)


def sample_episodes(program, params, n: int = EPISODES, key: int = 0, deterministic: bool = False, seed_ids=None):
    """n episodes of every seed: positions [S, n, T+1, 2] and alive [S, n, T+1] (numpy)."""
    task = program.eval_env.unwrapped
    if getattr(task, "normalize_obs", False):
        raise ValueError("toy metrics: positions are read from observations; this run used normalize_obs=True")
    keys = _seed_keys(params, key, seed_ids)
    roll = _jitted(program, f"rollout-{n}-{bool(deterministic)}",
                   lambda: jax.jit(jax.vmap(lambda p, k: program.rollout(p, k, n, deterministic))))
    obs, alive, _ = jax.device_get(roll(params, keys))
    return np.asarray(obs)[..., :2], np.asarray(alive, bool)


def cut(positions, alive) -> list:
    """Episodes [n, T+1, 2] with alive [n, T+1] -> a list of [T_i, 2] arrays up to the last alive state."""
    return [np.asarray(p[: int(a.sum())]) for p, a in zip(positions, alive)]


def probe_states(program, params, task_name: str, key: int = 0, seed_ids=None) -> np.ndarray:
    """Observations [S, 1 + len(WAY_STEPS), obs] per seed: the start, then the deterministic episode's
    state after each of WAY_STEPS[task] steps (its last alive state if it ended before)."""
    keys = _seed_keys(params, key, seed_ids)
    roll = _jitted(program, "rollout-1-True", lambda: jax.jit(jax.vmap(lambda p, k: program.rollout(p, k, 1, True))))
    obs, alive, _ = jax.device_get(roll(params, keys))
    obs, alive = np.asarray(obs)[:, 0], np.asarray(alive, bool)[:, 0]  # [S, T+1, o], [S, T+1]
    steps = (0,) + tuple(WAY_STEPS.get(task_name, (1, 2, 3)))
    last = alive.sum(-1) - 1
    idx = np.minimum(np.asarray(steps)[None, :], last[:, None])  # [S, M]
    return np.take_along_axis(obs, idx[..., None], axis=1)


def action_samples(program, params, states, n: int = MODE_SAMPLES, key: int = 0, seed_ids=None) -> np.ndarray:
    """n actions before tanh per seed and state: states [S, M, o] -> [S, M, n, A] (numpy)."""
    policy = program.policy
    keys = _seed_keys(params, key, seed_ids)

    def one_seed(p, obs, k):
        return policy.sample_n(p, obs, k, n, squash=False)[0]

    sample = _jitted(program, f"actions-{n}", lambda: jax.jit(jax.vmap(one_seed)))
    return np.asarray(jax.device_get(sample(params, jnp.asarray(states, jnp.float32), keys)))


def best_k(samples, key: int = 0) -> np.ndarray:
    """The gap statistic's best k (k = 1..10, 10 uniform reference sets) of samples [..., n, A]."""
    result = analysis.gap_statistic(jnp.asarray(samples, jnp.float32), ks=MODE_KS, key=jax.random.PRNGKey(key))
    return np.asarray(result["best_k"]).astype(int)


def seed_report(program, params, task_name: str, episodes: int = EPISODES, key: int = 0,
                modes: bool = True, arrays: bool = False, seed_ids=None, group: int | None = None) -> dict:
    """Every per-seed measure of a trained run (params with a leading seed axis), as plain lists.

    four_goals: goal_counts [S][4], goals_reached_per_seed [S]; pitfall: {outcome}_share_per_seed [S];
    both (modes=True): probe_positions [S][M][2], best_k_per_seed [S][M] (column 0: the start state).
    arrays=True adds the numpy arrays behind them, for figures: positions [S, n, T+1, 2], alive
    [S, n, T+1] and (modes) action_samples [S, M, MODE_SAMPLES, A].
    seed_ids (default 0..S-1) pick each agent's keys and `group` (default S) the agents per gap
    statistic call, whose reference keys depend on the call's size: `sweep_reports` uses both so a
    sweep setting's measures are those of the plain run.
    """
    positions, alive = sample_episodes(program, params, episodes, key, seed_ids=seed_ids)
    task = program.eval_env.unwrapped
    out: dict = {"episodes_per_seed": int(episodes)}
    if arrays:
        out.update(positions=positions, alive=alive)
    if task_name == "four_goals":
        ends = episode_ends(positions, alive)
        out["goal_counts"] = [goal_counts(e, task.goals).tolist() for e in ends]
        out["goals_reached_per_seed"] = [goals_reached(e, task.goals) for e in ends]
    elif task_name == "pitfall":
        shares = [pitfall_shares(cut(p, a), task) for p, a in zip(positions, alive)]
        for o in PITFALL_OUTCOMES:
            out[f"{o}_share_per_seed"] = [s[o] for s in shares]
    else:
        raise ValueError(f"task: toy metrics exist for four_goals and pitfall, got {task_name!r}")
    if modes:
        states = probe_states(program, params, task_name, key, seed_ids=seed_ids)
        out["probe_positions"] = np.asarray(states)[..., :2].round(4).tolist()
        samples = action_samples(program, params, states, key=key, seed_ids=seed_ids)
        size = len(samples) if group is None else int(group)
        if size < 1 or len(samples) % size:
            raise ValueError(f"group: must divide the {len(samples)} agents, got {group!r}")
        out["best_k_per_seed"] = np.concatenate(
            [best_k(samples[i:i + size], key) for i in range(0, len(samples), size)]).tolist()
        if arrays:
            out["action_samples"] = samples
    return out


def sweep_reports(program, params, task_name: str, seeds: int, episodes: int = EPISODES, key: int = 0,
                  modes: bool = True, first_seed: int = 0) -> list:
    """`seed_report` of every setting of a sweep run (params with a leading agent axis, agent
    a = setting * seeds + seed): one dict per setting, in agent order, each what `seed_report` gives
    for that setting's `seeds` agents alone (the same keys per seed), from one rollout of all agents.
    first_seed: the run's (config.first_seed): seed s is measured as seed first_seed + s."""
    agents = _n_seeds(params)
    if seeds < 1 or agents % seeds:
        raise ValueError(f"seeds: must divide the {agents} agents, got {seeds!r}")
    ids = np.arange(agents) % seeds + first_seed
    rep = seed_report(program, params, task_name, episodes, key, modes, seed_ids=ids, group=seeds)
    out = []
    for i in range(agents // seeds):
        part = {}
        for name, value in rep.items():
            part[name] = value[i * seeds:(i + 1) * seeds] if isinstance(value, list) else value
        out.append(part)
    return out


def summary_fields(program, params, task_name: str, episodes: int = EPISODES, key: int = 0,
                   seeds: int | None = None, first_seed: int = 0):
    """The per-seed measures runner.py adds to summary.json of a toy run (no gap statistic: it would
    add its compile to every run); {} for other tasks. four_goals adds goals_reached_mean too.
    `seeds` given (a sweep run): a list, one dict per setting (`sweep_reports`), for its summary.
    first_seed (config.first_seed): seed s is measured with seed first_seed + s's keys, so a run of
    seeds k.. reports what those seeds report in a larger run."""
    if task_name not in TASKS:
        return {} if seeds is None else []
    if seeds is None:
        ids = first_seed + np.arange(_n_seeds(params))
        parts = [seed_report(program, params, task_name, episodes, key, modes=False, seed_ids=ids)]
    else:
        parts = sweep_reports(program, params, task_name, seeds, episodes, key, modes=False, first_seed=first_seed)
    if task_name == "four_goals":
        for out in parts:
            out["goals_reached_mean"] = float(np.mean(out["goals_reached_per_seed"]))
    return parts[0] if seeds is None else parts


def run_report(run_dir: str, episodes: int = EPISODES, key: int = 0, modes: bool = True, loaded=None) -> dict:
    """`seed_report` of a run folder (config.json + policy.msgpack)."""
    from nfsac_jax.runner import load_all

    program, params = loaded if loaded is not None else load_all(run_dir)
    return seed_report(program, params, program.cfg.env, episodes, key, modes)
