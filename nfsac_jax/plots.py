"""The paper's figures from run folders (matplotlib, Agg): toy trajectories and learning curves.

Reads run folders only (config.json, policy.msgpack, metrics.csv); never trains. Learning curves
need only config.json and metrics.csv, so they draw a run that is still training.
"""
from __future__ import annotations

import csv
import json
import os
from collections import defaultdict

import jax
import numpy as np

from envs import render
from nfsac_jax import toy_metrics


def _label(run_dir: str) -> str:
    with open(os.path.join(run_dir, "config.json")) as f:
        cfg = json.load(f)
    kind = "SAC" if cfg["policy"] == "gaussian" else f"SAC-NF ({cfg['flows']} {cfg['policy']})"
    if cfg.get("algo") == "td3":
        kind = "TD3"
    if cfg.get("trainer") == "brax":  # nfsac brax-sac: Brax's own SAC trainer
        kind = "Brax SAC"
    return kind


def sampled_trajectories(run_dir: str, per_seed: int = 20, key: int = 0, loaded=None):
    """Positions of sampled (not deterministic) episodes of every seed: list of [T_i, 2] arrays,
    each cut where its episode ended. All seeds roll out in one vmapped, compiled call.
    `loaded`: the (program, params) of `runner.load_all(run_dir)` if the caller has them."""
    from nfsac_jax.runner import load_all

    program, params = loaded if loaded is not None else load_all(run_dir)
    task = program.eval_env.unwrapped
    if getattr(task, "normalize_obs", False):
        raise ValueError("figure: trajectories need raw positions; this run used normalize_obs=True")
    seeds = jax.tree_util.tree_leaves(params)[0].shape[0]
    keys = jax.vmap(lambda s: jax.random.fold_in(jax.random.PRNGKey(key), s))(np.arange(seeds))
    roll = jax.jit(jax.vmap(lambda p, k: program.rollout(p, k, per_seed, False)))
    obs, alive, _ = jax.device_get(roll(params, keys))
    trajs = []
    for s in range(seeds):
        for i in range(per_seed):
            trajs.append(np.asarray(obs[s, i, : int(alive[s, i].sum()), :2]))  # up to the last state
    return trajs


def _chosen_seeds(seed, n_seeds: int) -> list[int]:
    if seed is None:
        return list(range(n_seeds))
    if not 0 <= seed < n_seeds:  # the CLI checks this before anything loads; the API raises
        raise ValueError(f"seed: must be in [0, {n_seeds - 1}] (the run's seeds), got {seed}")
    return [seed]


def _modes_title(ks) -> str:
    way = "/".join(str(k) for k in ks[1:])
    return f"pi(.|s) before tanh: best k start {ks[0]}, on the way {way}"


def _probe_labels(probes) -> list[str]:
    return ["start"] + [f"({p[0]:.2f}, {p[1]:.2f})" for p in probes[1:]]


def _per_seed_figure(run: str, task_name: str, seed=None, episodes: int = toy_metrics.EPISODES, lines: int = 20):
    """(figure, report): row 1 one panel per seed (the task's picture of its sampled episodes), row 2
    the same seed's 1,000 actions before tanh at the start and on the way, with the best k."""
    import matplotlib.pyplot as plt

    from nfsac_jax.runner import load_all

    program, params = load_all(run)
    env = program.eval_env.unwrapped
    rep = toy_metrics.seed_report(program, params, task_name, episodes, arrays=True)
    seeds = _chosen_seeds(seed, len(rep["best_k_per_seed"]))
    fig, axes = plt.subplots(2, len(seeds), figsize=(4.6 * len(seeds), 9.2), squeeze=False)
    for col, s in enumerate(seeds):
        trajs = toy_metrics.cut(rep["positions"][s], rep["alive"][s])
        top = axes[0, col]
        if task_name == "four_goals":
            render.draw_terminal_kde(top, env, toy_metrics.episode_ends(rep["positions"][s], rep["alive"][s]))
            render._draw_trajectories(top, trajs[:lines], None)
            counts = "/".join(str(c) for c in rep["goal_counts"][s])
            top.set_title(f"seed {s}: {rep['goals_reached_per_seed'][s]} goals reached\n"
                          f"(episodes ending at each goal: {counts} of {episodes})", fontsize=9)
        else:
            shares = ", ".join(f"{o} {rep[f'{o}_share_per_seed'][s]:.0%}" for o in toy_metrics.PITFALL_OUTCOMES)
            render.render_reward_map(env, trajs[:lines], path=None, title=f"seed {s}: {shares}", ax=top)
            top.title.set_fontsize(9)
        render.draw_action_samples(axes[1, col], rep["action_samples"][s], _probe_labels(rep["probe_positions"][s]),
                                   _modes_title(rep["best_k_per_seed"][s]))
    return fig, rep, seeds


def _summary_line(run: str, task_name: str, rep: dict, seeds) -> str:
    label = f"{_label(run)} ({os.path.basename(os.path.normpath(run))})"
    start_k = [rep["best_k_per_seed"][s][0] for s in seeds]
    if task_name == "four_goals":
        goals = [rep["goals_reached_per_seed"][s] for s in seeds]
        text = f"goals reached per seed {goals}, mean {np.mean(goals):.1f} over {len(goals)} seed(s)"
    else:
        text = "; ".join(f"{o} share per seed {[round(rep[f'{o}_share_per_seed'][s], 2) for s in seeds]}"
                         for o in toy_metrics.PITFALL_OUTCOMES[:3])
    return f"{label}: {text}; best k at the start per seed {start_k}"


def _toy_figures(task_name: str, run_dirs, out_dir: str, seed=None) -> list[str]:
    import matplotlib.pyplot as plt

    paths = []
    for run in run_dirs:
        name = os.path.basename(os.path.normpath(run))
        fig, rep, seeds = _per_seed_figure(run, task_name, seed)
        line = _summary_line(run, task_name, rep, seeds)
        fig.text(0.5, 0.0, line, ha="center", va="top", fontsize=10, wrap=True)
        fig.suptitle(f"{_label(run)}: {name}, {rep['episodes_per_seed']} sampled episodes per seed")
        suffix = "" if seed is None else f"_seed{seed}"
        path = os.path.join(out_dir, f"{task_name}_{name}{suffix}.png")
        os.makedirs(out_dir, exist_ok=True)
        fig.savefig(path, dpi=100, bbox_inches="tight")
        plt.close(fig)
        print(line)
        paths.append(path)
    return paths


def four_goals(run_dirs, out_dir: str, seed=None) -> list[str]:
    """One PNG per run, one column per seed (or only `seed`): the KDE of its 100 sampled episodes'
    terminal states with the goals it reaches in the title, and its actions before tanh at the start
    and on the way with the gap statistic's best k; under the figure the goals reached per seed."""
    return _toy_figures("four_goals", run_dirs, out_dir, seed)


def pitfall(run_dirs, out_dir: str, seed=None) -> list[str]:
    """One PNG per run, one column per seed (or only `seed`): its sampled trajectories over the reward
    map with the goal / pit / strip shares of its 100 sampled episodes, and its actions before tanh."""
    return _toy_figures("pitfall", run_dirs, out_dir, seed)


def swept_fields(run_dir: str) -> list:
    """The swept fields of a run folder's config.json ([] for a plain run); their metrics.csv
    columns are `sweep.column(field)`."""
    with open(os.path.join(run_dir, "config.json")) as f:
        return list(json.load(f).get("sweep") or {})


def read_metrics_by_setting(run_dir: str) -> dict[str, dict[int, list[dict]]]:
    """{setting label ('alpha=0.05, lr_phi=0.0003'; '' for a plain run): {seed: rows}}, settings in
    the order they first appear (the agent order of the run)."""
    names = swept_fields(run_dir)
    if not names:
        return {"": read_metrics(run_dir)}
    from nfsac_jax.sweep import column, label

    out: dict = {}
    for seed, rows in read_metrics(run_dir, by_agent=True).items():
        for r in rows:
            point = {n: r[column(n)] for n in names}
            out.setdefault(label(point), defaultdict(list))[int(r["seed"])].append(r)
    return {k: dict(v) for k, v in out.items()}


def read_metrics(run_dir: str, by_agent: bool = False) -> dict[int, list[dict]]:
    """{seed: rows} of metrics.csv (floats; NaN for empty cells). A sweep's seeds repeat over its
    settings: read it with `read_metrics_by_setting` (by_agent: keyed by (setting values, seed))."""
    from nfsac_jax.sweep import column

    names = [column(n) for n in swept_fields(run_dir)] if by_agent else []
    by_seed = defaultdict(list)
    with open(os.path.join(run_dir, "metrics.csv")) as f:
        for row in csv.DictReader(f):
            try:
                # empty cells (e.g. kl_to_gaussian where it was not computed) read as NaN
                values = {k: float(v) if v != "" else float("nan") for k, v in row.items()}
                seed = int(row["seed"])
                if names:
                    seed = (tuple(float(row[n]) for n in names), seed)
            except (TypeError, ValueError):  # a line cut short by a killed process: skip it
                continue
            by_seed[seed].append(values)
    return by_seed


def smooth(y, window: int = 7):
    """Savitzky-Golay smoothing with window 7 (order 2), as in the paper's plots."""
    from scipy.signal import savgol_filter

    y = np.asarray(y, float)
    if len(y) < window:
        return y
    return savgol_filter(y, window, 2)


def curve_series(run_dirs, window: int = 7) -> list[tuple]:
    """(legend label, x, smoothed mean, smoothed std) per run, per setting of a sweep (settings are
    never averaged together); runs with no evaluation yet are left out."""
    series = []
    for run, setting, seeds in ((run, k, v) for run in run_dirs for k, v in read_metrics_by_setting(run).items()):
        by_seed = {}
        for seed, rows in seeds.items():
            # evaluations only (eval_mode overlap leaves some rows without one), at the step of the
            # evaluated policy (eval_env_steps; older runs lack the column: their env_steps)
            pts = sorted((r.get("eval_env_steps", r["env_steps"]), r["eval_return"]) for r in rows
                         if np.isfinite(r["eval_return"]))
            by_seed[seed] = pts
        n = min((len(v) for v in by_seed.values()), default=0)
        if n == 0:  # a run still compiling or before its first evaluation: nothing to draw yet
            continue
        x = np.array([p[0] for p in next(iter(by_seed.values()))[:n]])
        ys = np.array([[p[1] for p in v[:n]] for v in by_seed.values()])
        mean, std = smooth(ys.mean(0), window), smooth(ys.std(0), window)
        unfinished = "" if os.path.isfile(os.path.join(run, "summary.json")) else f", unfinished: to {x[-1] / 1000:.0f}k"
        what = f", {setting}" if setting else ""
        series.append((f"{_label(run)} ({os.path.basename(os.path.normpath(run))}{what}{unfinished})", x, mean, std))
    return series


def curves(run_dirs, out_dir: str, window: int = 7) -> list[str]:
    """Learning curves: mean eval return over seeds (smoothed) with a +-1 std band, one line per run
    (per setting of a sweep)."""
    import matplotlib.pyplot as plt

    series = curve_series(run_dirs, window)
    if not series:
        return []
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, x, mean, std in series:
        ax.plot(x, mean, label=label)
        ax.fill_between(x, mean - std, mean + std, alpha=0.2)
    ax.set_xlabel("environment steps")
    ax.set_ylabel("evaluation return")
    ax.legend(fontsize=8)
    path = os.path.join(out_dir, "curves.png")
    os.makedirs(out_dir, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return [path]


def all_figures(roots, out_dir=None, seed=None) -> list[str]:
    """Scan folders for run folders; per parent folder, draw each task's figures and the curves."""
    groups = defaultdict(lambda: defaultdict(list))
    for root in roots:
        for folder, _, files in sorted(os.walk(root)):
            # curves need only metrics.csv, so a run still training (no policy.msgpack yet) is drawn
            # to its last evaluation; the trajectory figures need the trained policy
            if "config.json" in files and "metrics.csv" in files:
                with open(os.path.join(folder, "config.json")) as f:
                    env = json.load(f)["env"]
                groups[os.path.dirname(folder)][env].append(folder)
    paths = []
    for parent, by_env in sorted(groups.items()):
        for env, runs in sorted(by_env.items()):
            dest = out_dir or parent
            if env in ("four_goals", "pitfall"):
                trained = [r for r in runs if os.path.isfile(os.path.join(r, NEEDS[env]))]
                paths += FIGURES[env](trained, dest, seed) if trained else []
            paths += curves(runs, os.path.join(dest, f"curves_{env}"))
    return paths


FIGURES = {"four_goals": four_goals, "pitfall": pitfall, "curves": curves, "all": all_figures}
# the file of a run folder each figure reads besides config.json: the curves draw from metrics.csv
# (a run still training has one), the trajectory figures sample the trained policy
NEEDS = {"four_goals": "policy.msgpack", "pitfall": "policy.msgpack", "curves": "metrics.csv"}
